#!/usr/bin/env bash
# Run the test suite on other Blender versions, each from its own `bpy` wheel in its own venv
# (Python 3.11). CI runs 5.0 (scripts/test.sh); run this by hand:
#
#   bash scripts/test_compat.sh                 # the supported versions besides 5.0 (4.5)
#   bash scripts/test_compat.sh 4.5 5.0         # both supported versions
#   bash scripts/test_compat.sh 4.5 4.2         # also 4.2 (not supported: see the README)
#   bash scripts/test_compat.sh 4.5 -- tests/test_engine_export.py   # one version, some tests
#
# Venvs: $NIMBLE_COMPAT_VENVS/bpy45 etc. (default .venv-compat/ in the repository, gitignored
# and left out of the extension zip), created on first use; the pinned requirements
# (requirements.txt without its bpy, requirements-build.txt) go in too. Prints one line per
# version: PASS/FAIL, the passed/failed/skipped/error counts and the time, read from pytest's
# summary line (logs in output/compat_<version>.log); exits non-zero if any version fails.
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

# The count of outcome $2 (a regex: passed, failed, skipped, errors?) in pytest summary $1
# (0 when pytest does not name it).
count() {
    local c
    c=$(grep -oE "(^|[ ,])[0-9]+ $2([ ,]|$)" <<<"$1" | grep -oE '[0-9]+' | head -1)
    echo "${c:-0}"
}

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
    echo "Blender $v (bpy $wheel): running ${tests[*]} (log $log)" >&2
    "$venv/bin/python" -m pytest -q -p no:cacheprovider "${tests[@]}" >"$log" 2>&1
    rc=$?
    # pytest's last line: "1 failed, 552 passed, 18 skipped in 661.53s (0:11:01)"
    line=$(grep -E '[0-9]+ (passed|failed|skipped|errors?|deselected)|no tests ran' "$log" \
           | grep -E ' in [0-9.]+s' | tail -1)
    if [[ -z "$line" ]]; then
        result="no pytest summary line"
    else
        took=$(grep -oE 'in [0-9.]+s( \([0-9:]+\))?' <<<"$line")
        result="passed $(count "$line" passed), failed $(count "$line" failed), skipped"
        result+=" $(count "$line" skipped), errors $(count "$line" 'errors?') $took"
    fi
    if [[ $rc -eq 0 ]]; then verdict=PASS; else verdict=FAIL; status=1; fi
    summary+=("Blender $v (bpy $wheel): $verdict: $result (pytest exit $rc; log $log)")
done
printf '%s\n' "${summary[@]}"
exit $status
