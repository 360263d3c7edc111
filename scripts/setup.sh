#!/usr/bin/env bash
# Set up a fresh clone: a virtual environment, and the project with its dev tools (editable
# install). No system package is needed (Debian's chromium optionally, see below).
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
# Optional: Debian's headless chromium, for the test that opens the calibration report in a
# browser (tests/calib/test_report_browser.py; it skips without chromium). Opt in with
# CDPR_INSTALL_CHROMIUM=1 (as root, through apt).
if [ "${CDPR_INSTALL_CHROMIUM:-0}" = 1 ] && ! command -v chromium >/dev/null \
   && [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
  echo "setup: installing chromium (optional, for the report browser test)"
  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null
fi
echo "setup: ready ($VENV/bin/cdpr)"
