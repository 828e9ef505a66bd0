#!/usr/bin/env bash
# The README's test command: set everything up, lint, then run the test suite.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
echo "[test] ruff check"
.venv/bin/ruff check .
echo "[test] import order (lint-imports: scenes <- randomization <- twin <- policy <- real, the CLI on top)"
.venv/bin/lint-imports
echo "[test] pytest"
exec .venv/bin/python -m pytest "$@"
