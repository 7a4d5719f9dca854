#!/usr/bin/env bash
# Quick start 2: set everything up, then run the whole test suite on the CPU
# (rendering on lavapipe, windows under Xvfb).
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/setup.sh mesa-vulkan-drivers libvulkan1 xvfb xauth xdotool
exec .venv/bin/python -m pytest -q "$@"
