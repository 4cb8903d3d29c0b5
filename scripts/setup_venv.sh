#!/usr/bin/env bash
# Create .venv (Python 3.11, which the bpy 5.0.1 wheel needs) and install the pinned
# requirements. Idempotent: re-running only installs what changed.
#   bash scripts/setup_venv.sh           # the add-on's requirements (requirements.txt)
#   bash scripts/setup_venv.sh --build   # + the model-building tools (requirements-build.txt),
#                                        #   which the tests of those tools need
#   bash scripts/setup_venv.sh --cluster # + ray (requirements-cluster.txt), for the Ray runner
set -euo pipefail
cd "$(dirname "$0")/.."
reqs=(requirements.txt)
for arg in "$@"; do
  case "$arg" in
    --build) reqs+=(requirements-build.txt) ;;
    --cluster) reqs+=(requirements-cluster.txt) ;;  # ray, for scripts/ray_batch.py
    *) echo "error: unknown option $arg (--build, --cluster)" >&2; exit 2 ;;
  esac
done
PY="${PYTHON:-}"
if [ -z "$PY" ]; then
  for cand in python3.11 python3; do
    if command -v "$cand" >/dev/null && "$cand" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))'; then
      PY="$cand"; break
    fi
  done
fi
if [ -z "$PY" ]; then
  echo "error: Python 3.11 is needed (the bpy 5.0.1 wheel supports only 3.11); set PYTHON=" >&2
  exit 2
fi
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
for req in "${reqs[@]}"; do
  stamp=".venv/.${req%.txt}.sha"
  want="$(cat requirements.txt "$req" | sha256sum | cut -d' ' -f1)"
  if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
    # installed together with requirements.txt so pip keeps its pins (numpy 1.26.4 for bpy)
    .venv/bin/python -m pip install --quiet --disable-pip-version-check -r requirements.txt -r "$req"
    echo "$want" > "$stamp"
  fi
done
