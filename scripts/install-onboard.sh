#!/usr/bin/env bash
# Install the onboard service on a companion computer (Raspberry Pi, Jetson, any Linux with
# systemd): an onboard-only virtual environment (requirements/onboard.lock: no planner,
# plotting, SITL or test packages), the service user, its directories and the systemd units.
#
#   sudo scripts/install-onboard.sh [--prefix /opt/logicflight] [--user logicflight]
#   scripts/install-onboard.sh --venv-only --prefix DIR      # the environment only, no root
#
# It copies this checkout to PREFIX (unless it is there), creates PREFIX/.venv, and as root:
# a system user with the serial port's and the cameras' groups (dialout, video), the
# configuration directory /etc/logicflight (root:USER, 0750; deploy/onboard.example.yaml as
# onboard.yaml if there is none), and the units logicflight-onboard.service and
# logicflight-camera.service in /etc/systemd/system (state and log directories are systemd's:
# /var/lib/logicflight, /var/log/logicflight). It enables nothing: docs/deploy.md goes on.
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
prefix=/opt/logicflight
user=logicflight
venv_only=0
PYTHON=${PYTHON:-python3}
while [ $# -gt 0 ]; do
  case "$1" in
    --prefix) prefix=${2:?--prefix needs a folder}; shift 2 ;;
    --user) user=${2:?--user needs a name}; shift 2 ;;
    --venv-only) venv_only=1; shift ;;
    -h|--help) sed -n '2,14p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    *) echo "install-onboard: unknown option '$1' (see --help)" >&2; exit 2 ;;
  esac
done
if [ "$venv_only" = 0 ] && [ "$(id -u)" != 0 ]; then
  echo "install-onboard: creating the user and the units needs root (sudo), or --venv-only" >&2
  exit 2
fi
if ! "$PYTHON" -c 'import sys; sys.exit(sys.version_info < (3, 10))' 2>/dev/null; then
  echo "install-onboard: need Python >= 3.10 as '$PYTHON' (set PYTHON=/path/to/python3)" >&2
  exit 2
fi

mkdir -p "$prefix"
prefix=$(cd "$prefix" && pwd)
if [ "$prefix" != "$here" ]; then
  echo "install-onboard: copying the checkout to $prefix" >&2
  tar -C "$here" --exclude=./.venv --exclude=./.git -cf - . | tar -C "$prefix" -xf -
fi
echo "install-onboard: the onboard environment in $prefix/.venv" >&2
[ -x "$prefix/.venv/bin/python" ] || "$PYTHON" -m venv "$prefix/.venv"
"$prefix/.venv/bin/python" -m pip install -q --disable-pip-version-check -r "$prefix/requirements/onboard.lock" >&2
"$prefix/.venv/bin/python" -m pip install -q --disable-pip-version-check --no-deps "$prefix" >&2
[ "$venv_only" = 1 ] && { echo "install-onboard: done ($prefix/.venv/bin/logicflight)" >&2; exit 0; }

if ! id "$user" >/dev/null 2>&1; then
  groups=$(for g in dialout video; do getent group "$g" >/dev/null && printf '%s,' "$g"; done)
  useradd --system --home-dir /var/lib/logicflight --shell /usr/sbin/nologin \
    ${groups:+--groups "${groups%,}"} "$user"
  echo "install-onboard: created the system user $user (groups: ${groups%,})" >&2
fi
install -d -m 0750 -o root -g "$user" /etc/logicflight
[ -e /etc/logicflight/onboard.yaml ] || install -m 0640 -o root -g "$user" \
  "$prefix/deploy/onboard.example.yaml" /etc/logicflight/onboard.yaml
[ -e /etc/logicflight/camera.env ] || install -m 0640 -o root -g "$user" \
  "$prefix/deploy/camera.example.env" /etc/logicflight/camera.env
for unit in logicflight-onboard.service logicflight-camera.service; do
  sed -e "s|/opt/logicflight|$prefix|g" -e "s|^User=logicflight|User=$user|" -e "s|^Group=logicflight|Group=$user|" \
    "$prefix/deploy/$unit" > "/etc/systemd/system/$unit"
done
command -v systemctl >/dev/null && systemctl daemon-reload || true
cat >&2 <<DONE
install-onboard: installed. Next (docs/deploy.md): put the keys in /etc/logicflight/keys,
edit /etc/logicflight/onboard.yaml (and camera.env for VO), check it with
  sudo -u $user $prefix/.venv/bin/logicflight onboard --config /etc/logicflight/onboard.yaml --check
then: sudo systemctl enable --now logicflight-camera logicflight-onboard
DONE
