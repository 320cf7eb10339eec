#!/usr/bin/env bash
# Set up and run the whole test suite on a fresh Debian machine (README, second command).
# Installs what the tests need: Debian's Chromium (browser tests), OSMesa/EGL (offscreen
# MuJoCo rendering), a venv with the test extras from the lock (APPRENTICE_DEPS=newest: the
# newest releases instead); then ruff, mypy and pytest.
set -euo pipefail
cd "$(dirname "$0")/.."

if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
  missing=""
  for pkg in chromium libosmesa6 libegl1 libegl-mesa0 libgl1 libgl1-mesa-dri; do
    dpkg -s "$pkg" >/dev/null 2>&1 || missing="$missing $pkg"
  done
  # npm: Debian's package only where no npm is installed (a nodejs package from another
  # repository ships its own npm, and Debian's npm would conflict with it)
  command -v npm >/dev/null 2>&1 || missing="$missing npm"
  if [ -n "$missing" ]; then
    echo "installing Debian packages:$missing"
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $missing >/dev/null
  fi
fi

# npm packages the browser tests inject into the page (axe-core for the accessibility
# checks, iwer to emulate a WebXR headset), installed here into .cache/npm: the tests
# run without internet and find them there (tests/test_browser_station.py; with
# CI=true a missing one fails).
NPM_PACKAGES="axe-core@4.14.1 iwer@2.5.0"
if command -v npm >/dev/null 2>&1 && { [ ! -f .cache/npm/node_modules/axe-core/axe.min.js ] ||
  [ ! -f .cache/npm/node_modules/iwer/build/iwer.min.js ]; }; then
  echo "installing npm packages into .cache/npm: $NPM_PACKAGES"
  npm install --silent --no-audit --no-fund --no-save --prefix .cache/npm $NPM_PACKAGES
fi

python3 -m venv .venv
if [ "${APPRENTICE_DEPS:-lock}" = newest ]; then
  # The newest releases within pyproject.toml's bounds (what a fresh unpinned install gets).
  .venv/bin/python -m pip install -q --upgrade pip
  .venv/bin/python -m pip install -q --upgrade --upgrade-strategy eager -e '.[test,ros]'
else
  # The lock (requirements/lock.txt, hashes checked); refresh it with `bash scripts/lock.sh`.
  bash scripts/lock.sh --check
  .venv/bin/python -m pip install -q --require-hashes -r requirements/lock.txt
  .venv/bin/python -m pip install -q --no-deps -e .
fi

export MUJOCO_GL="${MUJOCO_GL:-egl}"
.venv/bin/ruff check src tests benchmarks scripts
.venv/bin/ruff format --check src tests benchmarks scripts
.venv/bin/mypy
if [ "$#" -gt 0 ]; then
  exec .venv/bin/python -m pytest "$@"
fi
# The ROS 2 tests run in a pytest process of their own. Run after the rest of the suite
# in one process, the frozen-cell watchdog test failed in 2 of 2 fresh-clone runs (it
# passes alone and with the other ROS 2 tests); the cause (threads or DDS participants
# left by earlier tests) is not found yet: see docs/architecture.md, "Known issues".
.venv/bin/python -m pytest -m "not ros2"
.venv/bin/python -m pytest -m ros2
