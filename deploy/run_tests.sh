#!/usr/bin/env bash
# The test suite: lint (deploy/lint.sh), firmware host tests (C, sanitizers) and pytest. Every
# step runs whatever the earlier ones gave, so one run shows all; non-zero on any failure.
set -uo pipefail
cd "$(dirname "$0")/.."
failed=()
echo "== lint"
./deploy/lint.sh || failed+=(lint)
if [ -f firmware/Makefile ]; then
  echo "== firmware host tests"
  make -s -C firmware test || failed+=(firmware)
fi
echo "== python tests"
.venv/bin/python -m pytest -q -p no:cacheprovider "$@" || failed+=(pytest)
if [ ${#failed[@]} -gt 0 ]; then
  echo "== failed: ${failed[*]}"
  exit 1
fi
