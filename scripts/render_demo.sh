#!/usr/bin/env bash
# The README's main command: set up .venv (Python 3.11 + the pinned bpy wheel), build a NIMBLE
# hand with the packaged model and render it headless with Cycles to a PNG.
#   bash scripts/render_demo.sh [--out PATH] [--preset preview|final|dataset] [--size 512]
#                               [--hdri studio|outdoor|interior] [--samples N] [--forearm-mm 240]
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup_venv.sh
exec .venv/bin/python scripts/render_demo.py "$@"
