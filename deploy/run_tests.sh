#!/usr/bin/env bash
# The test suite: firmware host tests (C, sanitizers) and pytest. Non-zero on any failure.
set -uo pipefail
cd "$(dirname "$0")/.."
status=0
if [ -f firmware/Makefile ]; then
  echo "== firmware host tests"
  make -s -C firmware test || status=1
fi
echo "== python tests"
.venv/bin/python -m pytest -q -p no:cacheprovider "$@" || status=1
exit $status
