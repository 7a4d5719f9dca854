#!/usr/bin/env bash
# Quick start 1: set everything up, then run the default preset headless on the
# embedded procedural mesh, writing frames, metrics and positions to runs/quick_start
# (replacing the outputs of the run before, --overwrite).
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/setup.sh mesa-vulkan-drivers libvulkan1
exec .venv/bin/taichi-diaphragm run --preset quiet_breathing --out "${OUT:-runs/quick_start}" --overwrite "$@"
