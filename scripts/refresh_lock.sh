#!/usr/bin/env bash
# Refresh requirements.lock, the pinned versions that `make demo`, `make test` and CI install (`make lock`).
#
# 1. builds a throw-away venv (.venv-lock) with the NEWEST versions pyproject.toml's ranges admit, for every
#    extra `make test` installs (torch/torchvision stay at TORCH_PINS: other releases are CUDA downloads here);
# 2. runs the whole suite in it; if a test fails, prints which and leaves requirements.lock unchanged (exit 1);
# 3. writes requirements.lock from that venv's `pip freeze` (this project itself excluded).
# Upgrading is this one deliberate step; review `git diff requirements.lock` before committing it.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3}
TORCH_PINS=${TORCH_PINS:-torch==2.14.1 torchvision==0.29.1}
EXTRAS=${EXTRAS:-reid,dev,bag,viz,ros,study,openvino,lidar}
VENV=.venv-lock
rm -rf "$VENV"
"$PYTHON" -m venv "$VENV"
"$VENV/bin/pip" install -q --upgrade pip
# shellcheck disable=SC2086
"$VENV/bin/pip" install -q $TORCH_PINS
# shellcheck disable=SC2086
"$VENV/bin/pip" install -q --upgrade --upgrade-strategy eager -e ".[$EXTRAS]" $TORCH_PINS
# the candidate lock, frozen from the newest versions, is what the suite checks (tests/test_lock.py: REIDMOT_LOCK)
candidate=requirements.lock.candidate
{
    echo "# requirements.lock: every dependency of reidmot[$EXTRAS], pinned to the versions the suite passed with."
    echo "# Written by scripts/refresh_lock.sh (make lock) on $(date -u +%Y-%m-%d), $("$VENV/bin/python" -c 'import platform; print(platform.python_implementation(), platform.python_version(), platform.system(), platform.machine())')."
    echo "# Used as pip constraints (-c) by make demo / make test / CI; pyproject.toml keeps the open ranges for library users."
    echo "pip==$("$VENV/bin/python" -c 'import pip; print(pip.__version__)')"
    "$VENV/bin/pip" freeze --exclude-editable | grep -v -i -E '^(reidmot|pip)([ =@]|$)'
} > "$candidate"
log=$(mktemp)
if ! REIDMOT_LOCK="$PWD/$candidate" "$VENV/bin/python" -m pytest -n 2 --dist loadgroup -p no:cacheprovider tests -rf 2>&1 | tee "$log"; then
    echo
    echo "make lock: the suite fails with the newest versions; requirements.lock is unchanged. Failing tests:"
    grep -E '^(FAILED|ERROR) ' "$log" || tail -20 "$log"
    echo "newest versions tried: $candidate (and the venv $VENV)"
    exit 1
fi
mv "$candidate" requirements.lock
rm -rf "$VENV" "$log"
echo "requirements.lock written ($(grep -c '==' requirements.lock) pins); review with: git diff requirements.lock"
