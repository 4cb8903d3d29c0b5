#!/usr/bin/env bash
# Create .venv-detector with the real-photo hand detector (MediaPipe Hands) that
# benchmarks/bench_realism.py runs in a subprocess. Idempotent. Needs Python 3.9-3.12.
set -euo pipefail
cd "$(dirname "$0")/.."
req=benchmarks/realism/requirements-detector.txt
PY="${PYTHON:-python3.11}"
if [ ! -x .venv-detector/bin/python ]; then
  "$PY" -m venv .venv-detector
fi
want="$(sha256sum "$req" | cut -d' ' -f1)"
if [ "$(cat .venv-detector/.req.sha 2>/dev/null)" != "$want" ]; then
  .venv-detector/bin/python -m pip install --quiet --disable-pip-version-check -r "$req"
  echo "$want" > .venv-detector/.req.sha
fi
echo ".venv-detector ready"
