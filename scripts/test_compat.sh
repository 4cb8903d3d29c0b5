#!/usr/bin/env bash
# Run the test suite on other Blender versions, each from its own `bpy` wheel in a venv
# outside the repository (Python 3.11). CI runs 5.0 (scripts/test.sh); run this by hand:
#
#   bash scripts/test_compat.sh                 # the supported versions besides 5.0 (4.5)
#   bash scripts/test_compat.sh 4.5 4.2         # also 4.2 (not supported: see the README)
#   bash scripts/test_compat.sh 4.5 -- tests/test_engine_export.py   # one version, some tests
#
# Venvs: $NIMBLE_COMPAT_VENVS/bpy45 etc. (default .venv-compat/ in the repository), created on first use; the
# pinned requirements (requirements.txt without its bpy, requirements-build.txt) go in too. Prints one result line per version and exits
# non-zero if any version fails.
set -uo pipefail
cd "$(dirname "$0")/.."
VENVS="${NIMBLE_COMPAT_VENVS:-$PWD/.venv-compat}"
declare -A WHEEL=([4.5]=4.5.18 [4.2]=4.2.23 [5.0]=5.0.1)
versions=()
while [[ $# -gt 0 && "$1" != "--" ]]; do versions+=("$1"); shift; done
[[ "${1:-}" == "--" ]] && shift
[[ ${#versions[@]} -eq 0 ]] && versions=(4.5)
tests=("$@")
[[ ${#tests[@]} -eq 0 ]] && tests=(tests)
status=0
summary=()
for v in "${versions[@]}"; do
    wheel="${WHEEL[$v]:-}"
    if [[ -z "$wheel" ]]; then echo "unknown Blender version $v (known: ${!WHEEL[*]})" >&2; exit 2; fi
    venv="$VENVS/bpy${v/./}"
    if [[ ! -x "$venv/bin/python" ]]; then
        python3.11 -m venv "$venv" || exit 2
    fi
    # the pinned requirements with this version's bpy (the build tools have tests too);
    # quick when they are installed already
    grep -vE '^bpy==' requirements.txt > "$venv/requirements-compat.txt"
    "$venv/bin/pip" install -q "bpy==$wheel" -r "$venv/requirements-compat.txt" \
        -r requirements-build.txt || exit 2
    log="output/compat_${v}.log"
    mkdir -p output
    "$venv/bin/python" -m pytest -q -p no:cacheprovider "${tests[@]}" >"$log" 2>&1
    rc=$?
    line=$(grep -E '^[0-9]+ (passed|failed)|[0-9]+ passed|[0-9]+ failed|no tests ran' "$log" | tail -1)
    summary+=("Blender $v (bpy $wheel): ${line:-no result line} (exit $rc; log $log)")
    [[ $rc -ne 0 ]] && status=1
done
printf '%s\n' "${summary[@]}"
exit $status
