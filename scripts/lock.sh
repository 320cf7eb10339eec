#!/usr/bin/env bash
# The lock file of reproducible installs: requirements/lock.txt pins (with hashes) every
# package of the runtime dependencies and the test and ros extras for CPython 3.11 on
# Linux x86_64 (glibc 2.36, Debian 12). scripts/test.sh installs from it.
#
#   bash scripts/lock.sh            regenerate the lock from pyproject.toml (newest releases)
#   bash scripts/lock.sh --check    is the lock current for pyproject.toml? (offline, fast)
#   bash scripts/lock.sh --bounds   install the runtime bounds (lowest and newest direct
#                                   releases) in throw-away venvs and run a short smoke job
#
# Refresh the lock after changing dependencies in pyproject.toml: `bash scripts/lock.sh`.
set -euo pipefail
cd "$(dirname "$0")/.."

lock=requirements/lock.txt
python=.venv/bin/python
[ -x "$python" ] || python=python3

uv_bin() {
  if [ -x .venv/bin/uv ]; then echo .venv/bin/uv; return; fi
  if command -v uv >/dev/null 2>&1; then command -v uv; return; fi
  "$python" -m pip install -q uv >&2
  echo .venv/bin/uv
}

compile() {  # compile OUT [uv pip compile options...]
  local out="$1"; shift
  "$(uv_bin)" pip compile pyproject.toml --quiet \
    --python-version 3.11 --python-platform x86_64-manylinux_2_36 \
    --custom-compile-command "bash scripts/lock.sh" "$@" -o "$out"
}

case "${1:-}" in
  "")
    mkdir -p requirements
    compile "$lock" --extra test --extra ros --generate-hashes --upgrade
    "$python" scripts/lock_check.py "$lock" pyproject.toml
    ;;
  --check)
    exec "$python" scripts/lock_check.py "$lock" pyproject.toml
    ;;
  --bounds)
    work="$(mktemp -d)"
    trap 'rm -rf "$work"' EXIT
    for resolution in lowest-direct highest; do
      echo "bounds: runtime dependencies at their $resolution releases"
      compile "$work/$resolution.txt" --resolution "$resolution"
      grep -E '^[a-z0-9].*==' "$work/$resolution.txt" | sed 's/ .*//' | tr '\n' ' '; echo
      "$(uv_bin)" venv -q --python 3.11 "$work/venv-$resolution"
      VIRTUAL_ENV="$work/venv-$resolution" "$(uv_bin)" pip install -q \
        -r "$work/$resolution.txt"
      VIRTUAL_ENV="$work/venv-$resolution" "$(uv_bin)" pip install -q --no-deps .
      # The README's first command (runtime dependencies only): the paper's Table 10.
      (cd "$work" && "venv-$resolution/bin/apprentice" reproduce >"$resolution.out") || {
        echo "bounds: reproduce failed with the $resolution releases" >&2
        tail -5 "$work/$resolution.out" >&2
        exit 1
      }
      tail -1 "$work/$resolution.out"
    done
    echo "bounds: lowest and newest runtime releases reproduce the paper"
    ;;
  *)
    echo "usage: bash scripts/lock.sh [--check | --bounds]" >&2
    exit 2
    ;;
esac
