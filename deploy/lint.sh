#!/usr/bin/env bash
# Lint: ruff check, ruff format --check and mypy (its files are in pyproject.toml). All three
# run; non-zero if any fails. mypy reuses .mypy_cache: about 1 s warm, 35 s on a clean clone.
set -uo pipefail
cd "$(dirname "$0")/.."
paths=(common services evaluation tests)
status=0
.venv/bin/python -m ruff check "${paths[@]}" || status=1
.venv/bin/python -m ruff format --check "${paths[@]}" || status=1
.venv/bin/python -m mypy || status=1
# the formatter owns every line: no hand-formatted exceptions
if grep -rn --include='*.py' 'fmt: \(skip\|off\)' "${paths[@]}"; then
  echo "lint: remove the fmt: skip/off markers above" >&2
  status=1
fi
exit $status
