#!/usr/bin/env bash
# Set up and run the whole test suite on a fresh Debian machine (README, second command).
# Installs what the tests need: Debian's Chromium (browser tests), OSMesa/EGL (offscreen
# MuJoCo rendering), a venv with the test extras; then ruff, mypy and pytest.
set -euo pipefail
cd "$(dirname "$0")/.."

if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
  missing=""
  for pkg in chromium npm libosmesa6 libegl1 libegl-mesa0 libgl1 libgl1-mesa-dri; do
    dpkg -s "$pkg" >/dev/null 2>&1 || missing="$missing $pkg"
  done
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
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -e '.[test,ros]'

export MUJOCO_GL="${MUJOCO_GL:-egl}"
.venv/bin/ruff check src tests benchmarks scripts
.venv/bin/ruff format --check src tests benchmarks scripts
.venv/bin/mypy
.venv/bin/python -m pytest "$@"
