#!/usr/bin/env bash
# Set up a fresh clone: system libraries (Debian/Ubuntu, via apt when run as root), a
# virtual environment, and the project with its dev tools (editable install).
# Idempotent: a second run only checks.
#
#   ./scripts/setup.sh                  .venv with the tested versions (constraints.txt)
#   CDPR_DEPS=latest CDPR_VENV=.venv-latest ./scripts/setup.sh
#                                       a second environment with the newest releases that
#                                       pyproject.toml allows (see scripts/test_latest.sh)
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${CDPR_VENV:-.venv}
DEPS=${CDPR_DEPS:-locked}
case "$DEPS" in
  locked) pip_args=(-c constraints.txt) ;;
  latest) pip_args=(--upgrade --upgrade-strategy eager) ;;
  *) echo "setup: CDPR_DEPS must be 'locked' or 'latest', got '$DEPS'" >&2; exit 2 ;;
esac

need_apt=()
ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0' || need_apt+=(libusb-1.0-0)
ldconfig -p 2>/dev/null | grep -q 'libgomp.so.1' || need_apt+=(libgomp1)
if [ ${#need_apt[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    echo "setup: installing system packages: ${need_apt[*]}"
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${need_apt[@]}" >/dev/null
  else
    echo "setup: please install the system packages ${need_apt[*]} (needed by open3d)" >&2
  fi
fi

PY=${PYTHON:-python3}
if [ ! -x "$VENV/bin/python" ]; then
  echo "setup: creating $VENV with $($PY --version)"
  "$PY" -m venv "$VENV"
fi
stamp="$VENV/.installed-$DEPS"
if ! "$VENV/bin/python" -c "import cdpr_core, cdpr_servo, cdpr_calib, cdpr_perception, cdpr_datasets, gtsam, pycolmap, cv2" 2>/dev/null \
   || [ ! -e "$stamp" ] || [ pyproject.toml -nt "$stamp" ] || [ constraints.txt -nt "$stamp" ]; then
  echo "setup: installing cdpr-vision and its dependencies into $VENV ($DEPS versions)"
  "$VENV/bin/python" -m pip install -q --upgrade pip
  "$VENV/bin/python" -m pip install -q "${pip_args[@]}" -e ".[dev]"
  rm -f "$VENV"/.installed*
  touch "$stamp"
fi
if [ "$DEPS" = locked ]; then
  # a venv made by hand or by an older setup may hold other versions: say so, do not hide it
  drift=$("$VENV/bin/python" scripts/version_drift.py constraints.txt --quiet || true)
  [ -z "$drift" ] || printf 'setup: note: %s differs from constraints.txt:\n%s\n' "$VENV" "$drift"
fi
echo "setup: ready ($VENV/bin/cdpr)"
