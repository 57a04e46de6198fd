#!/usr/bin/env bash
# Run a command on real SocketCAN vcan0 inside a small qemu VM (virtme-ng + Debian's kernel).
#
# This machine's kernel has no CAN (AF_CAN fails), so the vcan tests run in a VM booted with
# Debian's stock kernel, which has vcan as a module; the guest sees the host's files at the same
# paths (read-only). See ../shared/notes/vcan-in-vm.md for the recipe this script follows.
#
#   scripts/vcan-vm.sh                 # the vcan tests (pytest -q -p no:cacheprovider -m vcan tests/vcan)
#   scripts/vcan-vm.sh -- CMD ARGS...  # any command, run from the checkout root with PSS_VCAN=1
#
# Options:
#   --no-install      never call apt-get or pip; fail if something is missing
#   --install-only    install what is missing, then exit 0 without booting
#   --timeout SECS    kill the VM after SECS seconds (default $VCAN_VM_TIMEOUT or 900)
#   --artifacts DIR   share host directory DIR read-write with the guest (created if missing)
#                     and export VCAN_VM_ARTIFACTS=DIR to the command, e.g. for --junitxml
#
# Environment: VENV (default <checkout>/.venv), VCAN_VM_KERNEL (a /boot/vmlinuz-* image),
# VCAN_VM_MEMORY (default 2G), VCAN_VM_CPUS (default: number of host CPUs), VCAN_VM_MODULE
# (default vcan; another name only to see the failure path), VCAN_VM_NICE (default -10 as
# root, 0 otherwise: the VM's scheduling priority on the host, for qemu and for the
# autogroup of the VM's own session; its HIL tests run a 10 Hz real-time loop, which other
# work on the host otherwise starves).
#
# Exit status: the command's own exit status; 2 on a usage error; 3 when vcan0 could not be
# created in the guest; 4 when the VM did not boot, crashed or timed out before the command
# finished; 5 when an install step failed. Works from any checkout path, as root, without stdin.
set -euo pipefail
export PATH="$PATH:/usr/local/sbin:/usr/sbin:/sbin"  # modprobe and ip, also from a bare PATH

# Everything runs inside main, which bash reads whole before it starts: editing this file
# while it runs cannot change a run in progress.
main() {
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd -P)
VENV=${VENV:-$ROOT/.venv}
TIMEOUT=${VCAN_VM_TIMEOUT:-900}
ARTIFACTS=
MEMORY=${VCAN_VM_MEMORY:-2G}
CPUS=${VCAN_VM_CPUS:-$(nproc)}
MODULE=${VCAN_VM_MODULE:-vcan}
if [ "$(id -u)" = 0 ]; then NICE=${VCAN_VM_NICE:--10}; else NICE=${VCAN_VM_NICE:-0}; fi
INSTALL=1
INSTALL_ONLY=0
# Drivers that hang or slow down a software-emulated boot, per the recipe.
BLACKLIST="kvm,kvm_amd,kvm_intel,ahci,ata_piix,sr_mod,iTCO_wdt,powernow_k8"

log() { printf '== vcan-vm: %s\n' "$*"; }
die() {
    local code=$1
    shift
    printf '== vcan-vm: FAILED: %s\n' "$*" >&2
    exit "$code"
}
now() { date +%s.%N; }
elapsed() { awk -v a="$1" -v b="$2" 'BEGIN { printf "%.1f", b - a }'; }

while [ $# -gt 0 ]; do
    case $1 in
        --no-install) INSTALL=0; shift ;;
        --install-only) INSTALL_ONLY=1; shift ;;
        --timeout)
            [ $# -ge 2 ] || die 2 "--timeout needs a number of seconds"
            TIMEOUT=$2; shift 2 ;;
        --artifacts)
            [ $# -ge 2 ] || die 2 "--artifacts needs a directory"
            ARTIFACTS=$2; shift 2 ;;
        -h | --help) sed -n '2,/^set -euo/p' "$0" | sed '$d; s/^# \{0,1\}//'; exit 0 ;;
        --) shift; break ;;
        -*) die 2 "unknown option $1 (see --help)" ;;
        *) break ;;
    esac
done
case $TIMEOUT in '' | *[!0-9]*) die 2 "--timeout must be a whole number of seconds" ;; esac
if [ $# -eq 0 ]; then
    set -- "$VENV/bin/python" -m pytest -q -p no:cacheprovider -m vcan tests/vcan
fi

T_START=$(now)

# ---------------------------------------------------------------- install what is missing
find_kernel() {
    local k
    if [ -n "${VCAN_VM_KERNEL:-}" ]; then
        printf '%s\n' "$VCAN_VM_KERNEL"
        return
    fi
    # Newest Debian amd64 kernel whose modules (with vcan) are installed.
    for k in $(printf '%s\n' /boot/vmlinuz-*-amd64 | sort -rV); do
        [ -e "$k" ] || continue
        if find "/lib/modules/${k#/boot/vmlinuz-}/kernel/drivers/net/can" -name 'vcan.ko*' \
            2>/dev/null | grep -q .; then
            printf '%s\n' "$k"
            return
        fi
    done
}

missing_apt() {
    command -v qemu-system-x86_64 >/dev/null || echo qemu-system-x86
    [ -x /bin/busybox ] || command -v busybox >/dev/null || echo busybox-static
    [ -n "$(find_kernel)" ] || echo linux-image-amd64
    command -v modprobe >/dev/null || echo kmod
    command -v ip >/dev/null || echo iproute2
}

[ -x "$VENV/bin/python" ] || die 5 "no Python venv at $VENV (run scripts/setup.sh first, or set VENV)"

need=$(missing_apt | xargs)
if [ -n "$need" ]; then
    [ "$INSTALL" = 1 ] || die 5 "missing: $need (run without --no-install, or apt-get install them)"
    log "installing apt packages: $need (this takes a few minutes the first time)"
    t=$(now)
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq </dev/null || die 5 "apt-get update failed"
    # shellcheck disable=SC2086  # word splitting of the package list is intended
    apt-get install -y -qq --no-install-recommends $need </dev/null >/dev/null \
        || die 5 "apt-get install $need failed"
    log "installed apt packages in $(elapsed "$t" "$(now)") s"
    need=$(missing_apt | xargs)
    [ -z "$need" ] || die 5 "still missing after apt-get install: $need"
fi
if [ ! -x "$VENV/bin/vng" ]; then
    [ "$INSTALL" = 1 ] || die 5 "virtme-ng is not installed in $VENV (pip install virtme-ng)"
    log "installing virtme-ng into $VENV"
    "$VENV/bin/python" -m pip install --quiet -c "$ROOT/constraints.txt" virtme-ng </dev/null \
        || die 5 "pip install virtme-ng failed"
fi
KERNEL=$(find_kernel)
[ -r "$KERNEL" ] || die 5 "kernel image ${KERNEL:-/boot/vmlinuz-*-amd64} not readable"
KVER=${KERNEL#/boot/vmlinuz-}
log "using kernel $KERNEL, $("$VENV/bin/vng" --version 2>/dev/null | head -n1), $(qemu-system-x86_64 --version | head -n1)"
if [ "$INSTALL_ONLY" = 1 ]; then
    log "install only: everything is in place"
    exit 0
fi

# ---------------------------------------------------------------- the guest side
# The guest writes its markers and the command's status into WORK, shared read-write.
WORK=$(mktemp -d "${TMPDIR:-/tmp}/vcan-vm.XXXXXX")
# shellcheck disable=SC2317  # called through trap
cleanup() { rm -rf "$WORK"; }
trap cleanup EXIT
RWDIRS=(--rwdir "$WORK")
if [ -n "$ARTIFACTS" ]; then
    mkdir -p "$ARTIFACTS"
    ARTIFACTS=$(cd "$ARTIFACTS" && pwd -P)
    RWDIRS+=(--rwdir "$ARTIFACTS")
fi

{
    echo '#!/bin/sh'
    echo "# generated by $0"
    printf 'WORK=%q\nROOT=%q\nVENV=%q\nARTIFACTS=%q\nMODULE=%q\n' \
        "$WORK" "$ROOT" "$VENV" "$ARTIFACTS" "$MODULE"
    cat <<'GUEST'
say() { echo "== vcan-vm guest: $*"; }
say "kernel $(uname -r), $(nproc) CPU(s)"
if ! modprobe "$MODULE"; then
    say "FAILED: modprobe $MODULE"; echo "modprobe $MODULE failed" >"$WORK/vcan-failed"; exit 97
fi
if ! ip link add dev vcan0 type vcan || ! ip link set up vcan0; then
    say "FAILED: could not create vcan0"; echo "ip link failed" >"$WORK/vcan-failed"; exit 97
fi
if ! ip link show vcan0 | grep -q '[<,]UP[,>]'; then
    say "FAILED: vcan0 is not up"; ip link show vcan0; echo "vcan0 not up" >"$WORK/vcan-failed"
    exit 97
fi
say "vcan0 up: $(ip -o link show vcan0 | cut -d' ' -f2-9)"
: >"$WORK/vcan-ok"
cd "$ROOT" || exit 96
export PSS_VCAN=1 PATH="$VENV/bin:$PATH" HOME="$WORK/home" PYTHONDONTWRITEBYTECODE=1
mkdir -p "$HOME"
if [ -n "$ARTIFACTS" ]; then export VCAN_VM_ARTIFACTS="$ARTIFACTS"; fi
GUEST
    echo 'say "@@command-start"'
    printf '%q ' "$@"
    echo
    cat <<'GUEST'
rc=$?
echo "$rc" >"$WORK/rc"
say "@@command-end exit status $rc"
exit "$rc"
GUEST
} >"$WORK/guest.sh"

# ---------------------------------------------------------------- boot and run
# vng finds virtme-run through PATH; it must not see KVM (nested KVM does not boot here).
export PATH="$VENV/bin:$PATH"
log "booting the VM (qemu without KVM, ~30-80 s), timeout ${TIMEOUT} s"
T_BOOT=$(now)
log "command: $*"
# The pipeline runs in the background so that INT/TERM/HUP reach our trap at once; the trap
# stops `timeout`, which passes the signal on to its own process group (vng and qemu).
# With the kernel's autogroup scheduling (sched_autogroup_enabled), CPU time is shared
# between sessions first and a task's nice value only counts inside its own session: the
# VM gets a session of its own (setsid) whose autogroup takes NICE, else a busy host's other
# session gets half the CPUs whatever qemu's nice.
(
    set +e
    setsid -w sh -c 'echo $$ >"$0/timeout.pid"
        if [ "$1" -lt 0 ] && [ -w /proc/self/autogroup ]; then
            echo "$1" >/proc/self/autogroup 2>/dev/null || echo "== vcan-vm: autogroup nice $1 refused" >&2
        fi
        shift; exec "$@"' "$WORK" "$NICE" \
        nice -n "$NICE" timeout --kill-after=30 "$TIMEOUT" \
        vng --disable-kvm --memory "$MEMORY" --cpus "$CPUS" \
            "${RWDIRS[@]}" \
            --append "modprobe.blacklist=$BLACKLIST" \
            --run "$KERNEL" \
            --exec "sh $WORK/guest.sh" </dev/null 2>&1 |
        while IFS= read -r line; do
            case $line in
                *'== vcan-vm guest: @@command-start'*)
                    now >"$WORK/t-command-start"
                    log "VM booted and vcan0 is up; running the command" ;;
                *'== vcan-vm guest: @@command-end'*) now >"$WORK/t-command-end" ;;
                *) printf '%s\n' "$line" ;;
            esac
        done
    echo "${PIPESTATUS[0]}" >"$WORK/vng-rc"
) &
RUNNER=$!
# shellcheck disable=SC2317  # called through trap
on_signal() {
    log "interrupted: stopping the VM"
    [ -f "$WORK/timeout.pid" ] && kill -TERM "$(cat "$WORK/timeout.pid")" 2>/dev/null
    wait "$RUNNER" 2>/dev/null
    exit 130
}
trap on_signal INT TERM HUP
wait "$RUNNER" || true
trap - INT TERM HUP
vng_rc=$(cat "$WORK/vng-rc" 2>/dev/null || echo 255)
T_END=$(now)

# ---------------------------------------------------------------- verdict and timings
total=$(elapsed "$T_START" "$T_END")
if [ -f "$WORK/t-command-start" ]; then
    t_cmd=$(cat "$WORK/t-command-start")
    t_cmd_end=$(cat "$WORK/t-command-end" 2>/dev/null || echo "$T_END")
    log "timings: boot to command $(elapsed "$T_BOOT" "$t_cmd") s, command $(elapsed "$t_cmd" "$t_cmd_end") s, VM stop $(elapsed "$t_cmd_end" "$T_END") s, total $total s"
else
    log "timings: total $total s (the command never started)"
fi
if [ "$vng_rc" = 124 ] || [ "$vng_rc" = 137 ]; then
    die 4 "the VM did not finish within ${TIMEOUT} s and was killed"
fi
if [ -f "$WORK/vcan-failed" ]; then
    die 3 "vcan0 could not be created in the guest ($(cat "$WORK/vcan-failed"); kernel $KVER)"
fi
if [ ! -f "$WORK/vcan-ok" ]; then
    die 4 "the VM did not reach the command (vng exit status $vng_rc); see the output above"
fi
if [ ! -f "$WORK/rc" ]; then
    die 4 "the command did not finish in the VM (vng exit status $vng_rc); see the output above"
fi
rc=$(cat "$WORK/rc")
if [ "$rc" != "$vng_rc" ]; then
    log "note: vng exited with $vng_rc, the command with $rc; using the command's"
fi
log "command exit status $rc"
exit "$rc"
}

main "$@"
