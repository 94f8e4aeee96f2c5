#!/usr/bin/env bash
# Runs the whole test suite (CI runs exactly this, through .ci/run):
#
#   1. installs what is missing (build dependencies, the independent mesh checkers PrusaSlicer,
#      admesh, MeshLab, and clang / libclang-rt for the sanitizer and fuzz stages), builds into
#      build/ and runs every test through CTest;
#   2. asan:  the whole suite again, built with -fsanitize=address,undefined (build-asan/);
#   3. fuzz:  every libFuzzer target (clang, ASan + UBSan) for FUZZ_SECONDS (default 10) each,
#             after replaying its kept regressions (fuzz/regressions/) and seeds (build-fuzz/);
#   tsan (opt-in, SCANFORGE_STAGES="asan tsan fuzz"): the multi-threaded tests (integration,
#             extraction, mesh checks, scan sessions, determinism across thread counts) built
#             with -fsanitize=thread (build-tsan/), linked against a oneTBB built with
#             -fsanitize=thread from Debian's own source package (once, cached in
#             build-tsan-tbb/; see scripts/sanitize.sh). Not in the default: on the 2-core Zen 1
#             machine of 2026-12-21 the four stages together need about 100 min, over CI's 90
#             (docs/FUZZING.md, "CI time").
#
# Every sanitizer report is fatal and nothing is suppressed. Tests on real captures read
# ../shared/data and skip visibly when it is absent.
#
#   scripts/test.sh                      build, ctest, asan, fuzz (the default, and what CI runs)
#   SCANFORGE_QUICK=1 scripts/test.sh    only stage 1: a quick local run
#   SCANFORGE_STAGES="asan tsan fuzz" scripts/test.sh   stage 1 and the named extra stages
#   scripts/test.sh -R Cli               extra arguments go to stage 1's ctest
#
# Prints the wall and CPU time of each stage (docs/FUZZING.md has the measured figures).
set -euo pipefail
cd "$(dirname "$0")/.."

STAGES=${SCANFORGE_STAGES:-asan fuzz}
[[ ${SCANFORGE_QUICK:-0} == 1 ]] && STAGES=""

declare -a TIMES=()
CPU_FILE=$(mktemp)
trap 'rm -f "$CPU_FILE"' EXIT
child_cpu() {  # sets CPU: seconds (user + system) of all finished child processes so far
  times >"$CPU_FILE"  # in this shell, not a subshell: `times` counts this shell's children
  CPU=$(tail -n 1 "$CPU_FILE" | sed -E 's/([0-9]+)m([0-9.]+)s/\1 \2/g' | awk '{printf "%d", $1 * 60 + $2 + $3 * 60 + $4}')
}
stage() {  # NAME COMMAND...
  local name=$1 start=$SECONDS cpu0 rc=0
  shift
  echo "== test.sh: stage $name"
  child_cpu
  cpu0=$CPU
  "$@" || rc=$?
  child_cpu
  TIMES+=("$(printf '%-8s %5d s wall %6d s CPU  %s' "$name" $((SECONDS - start)) $((CPU - cpu0)) \
    "$([[ $rc -eq 0 ]] && echo ok || echo "FAILED (rc $rc)")")")
  return $rc
}

setup_steps=(deps checkers)
[[ -n $STAGES ]] && setup_steps+=(sanitizers)
[[ " $STAGES " == *" tsan "* ]] && setup_steps+=(tbb-source)  # apt-get source onetbb for the TSan oneTBB
scripts/setup.sh "${setup_steps[@]}"

status=0
stage build scripts/setup.sh build || status=1
if [[ $status -eq 0 ]]; then
  stage ctest ctest --test-dir "${BUILD_DIR:-build}" --output-on-failure -j"$(nproc)" "$@" || status=1
fi
for s in $STAGES; do
  case "$s" in
    asan) stage asan bash scripts/sanitize.sh asan || status=1 ;;
    tsan) stage tsan bash scripts/sanitize.sh tsan || status=1 ;;
    fuzz) stage fuzz bash scripts/fuzz.sh -t "${FUZZ_SECONDS:-10}" || status=1 ;;
    *) echo "test.sh: unknown stage '$s' (asan, tsan, fuzz)" >&2; status=1 ;;
  esac
done

echo "== test.sh: summary (total $SECONDS s)"
printf '   %s\n' "${TIMES[@]}"
exit $status
