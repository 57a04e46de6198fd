#!/bin/sh
# Install the controller service on a board (Debian-like, systemd), as root:
#   deploy/install.sh [UNIT ...]        (default: unit 1)
# Creates user 'pss', a venv in /opt/pss/venv with this checkout installed, /etc/pss with
# one config per unit (from deploy/unit-1.yaml as a template), and enables the services.
set -eu
here=$(cd "$(dirname "$0")/.." && pwd)
units=${*:-1}
id pss >/dev/null 2>&1 || useradd --system --home-dir /var/lib/pss --shell /usr/sbin/nologin pss
mkdir -p /opt/pss /etc/pss /var/lib/pss
chown pss:pss /var/lib/pss
python3 -m venv /opt/pss/venv
/opt/pss/venv/bin/pip install --quiet --upgrade pip
/opt/pss/venv/bin/pip install --quiet "$here"
cp -r "$here/deploy" /opt/pss/deploy
cp "$here/README.md" /opt/pss/README.md
chmod 755 /opt/pss/deploy/can-setup.sh
for u in $units; do
    cfg=/etc/pss/unit-$u.yaml
    if [ ! -e "$cfg" ]; then
        sed -e "s/^unit: 1$/unit: $u/" -e "s/identifier-unit-1/identifier-unit-$u/" \
            "$here/deploy/unit-1.yaml" > "$cfg"
    fi
    /opt/pss/venv/bin/pss controller --config "$cfg" --check
done
install -m 644 "$here/deploy/pss-controller@.service" /etc/systemd/system/
install -m 644 "$here/deploy/pss-can-setup.service" /etc/systemd/system/
install -m 644 "$here/deploy/pss-cpu-idle.service" /etc/systemd/system/
systemctl daemon-reload
systemctl enable --now pss-can-setup.service
for u in $units; do systemctl enable --now "pss-controller@$u.service"; done
echo "installed; status: systemctl status 'pss-controller@*'"
