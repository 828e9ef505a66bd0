#!/usr/bin/env bash
# The README's test command: set everything up, lint, then run the test suite.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
echo "[test] ruff check"
.venv/bin/ruff check .
echo "[test] import order (lint-imports: scenes <- randomization <- twin <- policy <- real, the CLI on top)"
.venv/bin/lint-imports
if ! command -v chromium >/dev/null; then  # the report tests open the pages in a real headless browser
  echo "[test] installing chromium"
  as_root() { if [ "$(id -u)" = 0 ]; then "$@"; else sudo "$@"; fi; }
  as_root apt-get install -y -qq --no-install-recommends chromium >/dev/null ||
    { as_root apt-get update -qq && as_root apt-get install -y -qq --no-install-recommends chromium >/dev/null; }
fi
# Two workers, each test file on one (its module fixtures are built once); live tests draw disjoint DDS
# domains per worker (tests/live_helpers.domain). TEST_WORKERS=0 runs them in this process, one at a time.
workers="${TEST_WORKERS:-2}"
echo "[test] pytest ($workers workers)"
exec .venv/bin/python -m pytest -n "$workers" --dist loadfile --durations=25 "$@"
