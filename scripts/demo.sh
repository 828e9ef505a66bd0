#!/usr/bin/env bash
# The README's main job: set everything up, then drive the robot through the default scene.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec .venv/bin/twin demo "$@"
