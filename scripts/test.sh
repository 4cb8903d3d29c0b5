#!/usr/bin/env bash
# The test command: set up .venv with the pinned requirements, lint, then run the whole suite.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup_venv.sh --build  # the build tools' tests need scipy, gpytoolbox, ...; ruff
# The Ray runner's test needs ray; without it (no wheel for this platform) that test skips.
bash scripts/setup_venv.sh --cluster || echo "note: ray could not be installed; the Ray test skips"
.venv/bin/ruff check .              # rules in pyproject.toml
exec .venv/bin/python -m pytest -q tests "$@"
