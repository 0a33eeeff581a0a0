#!/usr/bin/env bash
# The test suite: lint (deploy/lint.sh), firmware host tests (C, sanitizers) and pytest. Every
# step runs whatever the earlier ones gave, so one run shows all; non-zero on any failure.
set -uo pipefail
cd "$(dirname "$0")/.."
failed=()

# the console's browser test only: a machine without it still runs everything else
# (here, not in make setup: make demo and make up need no browser)
if ! command -v chromium >/dev/null; then
  echo "setup: installing Debian's chromium (the console's browser test)"
  SUDO=""; [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  { $SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq chromium; } \
    >/dev/null 2>&1 || echo "setup: chromium could not be installed; the console's browser test will be skipped" >&2
fi

echo "== lint"
./deploy/lint.sh || failed+=(lint)
if [ -f firmware/Makefile ]; then
  echo "== firmware host tests"
  make -s -C firmware test || failed+=(firmware)
fi
pytest=(.venv/bin/python -m pytest -q -p no:cacheprovider)
if [ $# -gt 0 ]; then
  echo "== python tests: $*"
  "${pytest[@]}" "$@" || failed+=(pytest)
else
  # two workers for the tests that only compute or wait for readiness; then the ones that run
  # in real time, in two lanes (tests/conftest.py): the stack tests (missions) one at a time,
  # and beside them the light plant tests (9600 baud) one at a time
  echo "== python tests (two at a time)"
  "${pytest[@]}" -n 2 -m "not slow and not alone and not plant" || failed+=(pytest)
  echo "== python tests (real time: one stack test and one plant test at a time)"
  "${pytest[@]}" -n 2 --dist loadgroup -m "slow or alone or plant" --durations=20 \
    || failed+=(pytest-real-time)
fi
if [ ${#failed[@]} -gt 0 ]; then
  echo "== failed: ${failed[*]}"
  exit 1
fi
