#!/bin/sh
# Usage: can-setup.sh IFACE BITRATE RESTART_MS
# Configure a SocketCAN interface: bit rate, automatic restart after bus-off, queue length.
# For a virtual bus on a desk: can-setup.sh vcan0 (needs the vcan module).
set -eu
iface=${1:-can0}
bitrate=${2:-500000}
restart_ms=${3:-100}
if [ "${iface#vcan}" != "$iface" ]; then
    modprobe vcan 2>/dev/null || true
    ip link show "$iface" >/dev/null 2>&1 || ip link add dev "$iface" type vcan
    ip link set up "$iface"
    exit 0
fi
ip link set "$iface" down 2>/dev/null || true
ip link set "$iface" type can bitrate "$bitrate" restart-ms "$restart_ms"
ip link set "$iface" txqueuelen 128
ip link set up "$iface"
ip -details link show "$iface"
