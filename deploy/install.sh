#!/bin/sh
# Install, update, roll back or remove the PSS controller service on a board (Debian-like,
# systemd), as root. Step by step: docs/install.md.
#
#   deploy/install.sh [OPTIONS] [UNIT ...]     install or update (default: unit 1)
#   deploy/install.sh --rollback               make the previous version current again
#   deploy/install.sh --uninstall [--purge]    remove it (--purge: configs and state too)
#
# Options:
#   --wheelhouse DIR   offline: install from the wheels in DIR only (pip wheel -w DIR .
#                      on a connected machine, see docs/install.md); default: this checkout
#                      and its dependencies from the package index
#   --tls DIR          a board's TLS material (DIR/board of deploy/zenoh/make-certs.sh): installs
#                      ca.pem and the controller's certificate and key (key readable by the
#                      service user only) and renders the zenoh configuration; refuses a
#                      DIR that holds the CA's private key (ca.key stays off the boards)
#   --listen HOST:PORT zenoh listen endpoint of the controllers (default 0.0.0.0:7447)
#   --can CHANNEL      CAN interface (default can0)      } written to /etc/pss/board.env
#   --bitrate BIT/S    CAN bit rate (default 500000)     } and to new unit configs on the
#   --rt-cpu N         real-time CPU (default 1)         } first install only
#   --enable           also enable and start the units (only for configs that pass --check)
#   --root DIR         install below DIR instead of / (packaging, tests): no user, no
#                      systemctl, no chown
#
# Layout: /opt/pss/<version>/{venv,deploy,docs}, /opt/pss/current and /opt/pss/previous
# (symlinks), /etc/pss/{board.env,unit-N.yaml,tls/,zenoh-controller.json5}, /var/lib/pss
# (state: identifier snapshots, the operator's mode files), units in /etc/systemd/system.
# Re-running the same version changes nothing (idempotent); a new version is installed
# beside the old one and becomes current; configs in /etc/pss are never overwritten.
# A fresh unit is installed disabled and starts in OFF when enabled (operating_mode): an
# unreviewed config never commands the AVR with APSS; see docs/install.md, "First boot".
set -eu
here=$(cd "$(dirname "$0")/.." && pwd)
root=
wheelhouse=
tls=
listen=0.0.0.0:7447
can=can0
bitrate=500000
rtcpu=1
action=install
enable=no
purge=no
units=
die() { echo "install.sh: $*" >&2; exit 2; }
while [ $# -gt 0 ]; do
    case $1 in
        --root) root=${2:?--root needs a directory}; shift 2 ;;
        --wheelhouse) wheelhouse=${2:?--wheelhouse needs a directory}; shift 2 ;;
        --tls) tls=${2:?--tls needs a directory}; shift 2 ;;
        --listen) listen=${2:?--listen needs HOST:PORT}; shift 2 ;;
        --can) can=${2:?--can needs an interface}; shift 2 ;;
        --bitrate) bitrate=${2:?--bitrate needs a number}; shift 2 ;;
        --rt-cpu) rtcpu=${2:?--rt-cpu needs a CPU number}; shift 2 ;;
        --enable) enable=yes; shift ;;
        --rollback) action=rollback; shift ;;
        --uninstall) action=uninstall; shift ;;
        --purge) purge=yes; shift ;;
        -h|--help) sed -n '2,32p' "$0"; exit 0 ;;
        -*) die "unknown option $1 (see --help)" ;;
        *) units="$units $1"; shift ;;
    esac
done
units=${units:-1}
case $bitrate in *[!0-9]*|'') die "--bitrate: a number of bit/s, got '$bitrate'" ;; esac
case $rtcpu in *[!0-9]*|'') die "--rt-cpu: a CPU number, got '$rtcpu'" ;; esac
for u in $units; do
    case $u in *[!0-9]*|'') die "unit: a number 1..15, got '$u'" ;; esac
done

opt=$root/opt/pss
etc=$root/etc/pss
state=$root/var/lib/pss
systemd_dir=$root/etc/systemd/system
live() { [ -z "$root" ]; }                      # acting on the running system
sysctl() {  # systemctl, or on a scratch root only what works offline (enable, disable)
    if live; then systemctl "$@"
    elif command -v systemctl >/dev/null && { [ "$1" = enable ] || [ "$1" = disable ]; }; then
        systemctl --root="$root" --quiet "$@"
    else echo "(root $root) skipped: systemctl $*"; fi
}
active_units() { live && systemctl list-units --plain --no-legend 'pss-controller@*' 2>/dev/null | awk '{print $1}' || true; }

switch_to() {  # switch_to VERSION: current -> VERSION, previous -> the old current
    old=$(readlink "$opt/current" 2>/dev/null || true)
    if [ "$old" = "$1" ]; then return 0; fi
    [ -n "$old" ] && ln -sfn "$old" "$opt/previous.new" && mv -T "$opt/previous.new" "$opt/previous"
    ln -sfn "$1" "$opt/current.new"
    mv -T "$opt/current.new" "$opt/current"
    echo "current version: $1 (previous: ${old:-none})"
}

install_units() {  # install_units DEPLOY_DIR: the unit files of that version, if changed
    changed=no
    for f in pss-controller@.service pss-can-setup@.service pss-cpu-idle.service; do
        if ! cmp -s "$1/$f" "$systemd_dir/$f"; then
            install -m 644 "$1/$f" "$systemd_dir/$f"
            changed=yes
        fi
    done
    if [ "$changed" = yes ]; then sysctl daemon-reload; fi
}

restart_active() {
    for svc in $(active_units); do systemctl restart "$svc"; done
}

if [ "$action" = rollback ]; then
    prev=$(readlink "$opt/previous" 2>/dev/null || true)
    [ -n "$prev" ] && [ -d "$opt/$prev" ] || die "no previous version to roll back to in $opt"
    switch_to "$prev"
    install_units "$opt/$prev/deploy"
    restart_active
    exit 0
fi

if [ "$action" = uninstall ]; then
    for svc in $(active_units); do systemctl disable --now "$svc" || true; done
    if live; then systemctl disable --now pss-cpu-idle.service "pss-can-setup@*.service" 2>/dev/null || true; fi
    rm -f "$systemd_dir/pss-controller@.service" "$systemd_dir/pss-can-setup@.service" \
        "$systemd_dir/pss-cpu-idle.service"
    rm -rf "$opt"
    if [ "$purge" = yes ]; then rm -rf "$etc" "$state"; fi
    if live; then systemctl daemon-reload; fi
    if [ "$purge" = yes ]; then echo "uninstalled (configs and state removed)"
    else echo "uninstalled (kept $etc and $state)"; fi
    exit 0
fi

# -- install or update ---------------------------------------------------------------------
version=$(python3 -c 'import sys, tomllib; print(tomllib.load(open(sys.argv[1], "rb"))["project"]["version"])' "$here/pyproject.toml")
if [ -n "$tls" ]; then
    if [ -e "$tls/ca.key" ] || [ -e "$tls/ca-private" ]; then
        die "--tls $tls holds the CA's private key (ca.key): use the board/ directory that make-certs.sh writes (ca.pem, controller.pem, controller.key); ca.key must stay off the boards"
    fi
    for f in ca.pem controller.pem controller.key; do
        [ -f "$tls/$f" ] || die "--tls $tls: $f missing (make it with deploy/zenoh/make-certs.sh)"
    done
fi
if live; then
    id pss >/dev/null 2>&1 || useradd --system --home-dir /var/lib/pss --shell /usr/sbin/nologin pss
fi
mkdir -p "$opt" "$etc" "$state" "$systemd_dir"
live && chown pss:pss "$state"
dest=$opt/$version
if [ -f "$dest/.complete" ]; then
    echo "version $version already installed in $dest"
else
    rm -rf "$dest"    # a run that stopped half-way: start this version again
    mkdir -p "$dest"
    python3 -m venv "$dest/venv"
    if [ -n "$wheelhouse" ]; then
        "$dest/venv/bin/pip" install --quiet --no-index --find-links "$wheelhouse" "fln-apss==$version"
    else
        "$dest/venv/bin/pip" install --quiet "$here"
    fi
    cp -R "$here/deploy" "$dest/deploy"
    if [ -d "$here/docs" ]; then cp -R "$here/docs" "$dest/docs"; fi
    cp "$here/README.md" "$dest/README.md"
    chmod 755 "$dest/deploy/can-setup.sh"
    touch "$dest/.complete"    # last: a version without it is not used
    echo "installed version $version in $dest"
fi
pss=$dest/venv/bin/pss

if [ ! -e "$etc/board.env" ]; then
    sed -e "s/^PSS_CAN_CHANNEL=.*/PSS_CAN_CHANNEL=$can/" -e "s/^PSS_CAN_BITRATE=.*/PSS_CAN_BITRATE=$bitrate/" \
        -e "s/^PSS_RT_CPU=.*/PSS_RT_CPU=$rtcpu/" "$here/deploy/board.env" > "$etc/board.env"
fi
# shellcheck disable=SC1091
. "$etc/board.env"

if [ -n "$tls" ]; then
    install -d -m 750 "$etc/tls"
    install -m 644 "$tls/ca.pem" "$tls/controller.pem" "$etc/tls/"
    install -m 400 "$tls/controller.key" "$etc/tls/controller.key"
    live && chown root:pss "$etc/tls" && chown pss:pss "$etc/tls/controller.key"
    sed -e "s#@TLS_DIR@#/etc/pss/tls#g" -e "s#@LISTEN@#$listen#g" \
        "$here/deploy/zenoh/site-controller.json5" > "$etc/zenoh-controller.json5"
    chmod 644 "$etc/zenoh-controller.json5"
fi

for u in $units; do
    cfg=$etc/unit-$u.yaml
    if [ ! -e "$cfg" ]; then
        sed -e "s/^unit: 1$/unit: $u/" -e "s/-unit-1\./-unit-$u./g" \
            -e "s/^  channel: can0$/  channel: $PSS_CAN_CHANNEL/" \
            -e "s/^  bitrate: 500000$/  bitrate: $PSS_CAN_BITRATE/" \
            -e "s/^  cpu_affinity: \[1\]$/  cpu_affinity: [$PSS_RT_CPU]/" \
            "$here/deploy/unit-1.yaml" > "$cfg"
        if [ -n "$tls" ]; then
            printf 'telemetry:\n  enabled: true\n  site: site\n  config_file: /etc/pss/zenoh-controller.json5\n' >> "$cfg"
        fi
        echo "new config $cfg: review it (site name, bus, limits), then enable the unit"
    fi
    # Paths in the config are the board's (/var/lib/pss); a scratch root checks its own copy.
    if live; then
        "$pss" controller --config "$cfg" --check >/dev/null
    else
        sed -e "s#/var/lib/pss/#$state/#g" -e "s#/etc/pss/#$etc/#g" "$cfg" > "$cfg.check"
        "$pss" controller --config "$cfg.check" --check >/dev/null
        rm -f "$cfg.check"
    fi
done

switch_to "$version"
install_units "$dest/deploy"
rm -f "$systemd_dir/pss-can-setup.service"    # before 0.2: one unit with can0 built in
sysctl enable "pss-can-setup@$PSS_CAN_CHANNEL.service"
if live && [ -e "/sys/class/net/$PSS_CAN_CHANNEL" ]; then
    systemctl start "pss-can-setup@$PSS_CAN_CHANNEL.service" || true
fi
restart_active
if [ "$enable" = yes ]; then
    for u in $units; do
        if live; then systemctl enable --now "pss-controller@$u.service"
        else sysctl enable "pss-controller@$u.service"; fi
    done
else
    echo "units not enabled; after review: systemctl enable --now$(for u in $units; do printf ' pss-controller@%s' "$u"; done)"
fi
echo "done; status: systemctl status 'pss-controller@*', pss status --site SITE --unit N"
