#!/usr/bin/env bash
# Sanitizer runs of the test suite (CI calls this after scripts/test.sh).
#
#   scripts/sanitize.sh            ASan+UBSan (whole suite) and TSan (multi-threaded tests)
#   scripts/sanitize.sh asan       only ASan+UBSan, in build-asan
#   scripts/sanitize.sh tsan       only TSan, in build-tsan
#
# Every report is fatal (-fno-sanitize-recover=all, halt_on_error): findings are fixed, not
# suppressed; there is no suppression file. SANITIZE_PRINTCHECK=0 skips the tests labelled
# printcheck (external slicers on big meshes) for a quicker run; tests labelled gpu skip
# themselves without a GPU. Extra arguments after the mode go to ctest (e.g. -R Hostile).
# The TSan run covers the tests that run code on several threads (see TSAN_LABELS below).
set -euo pipefail
cd "$(dirname "$0")/.."
MODE=${1:-all}
[[ $# -gt 0 ]] && shift
JOBS=${JOBS:-$(nproc)}
EXCLUDE="^$"
# The tests that run ScanForge's code on several threads (TBB integration and extraction, mesh
# welding and checking, scan sessions with their worker threads, determinism across 1, 2 and 16
# threads): test_<dir> for each tests/<dir>, and its ctest label <dir>.
TSAN_LABELS="integrate|extract|mesh|session|determinism"
TSAN_TESTS=$(sed -E 's/(^|\|)/\1test_/g' <<<"$TSAN_LABELS")
[[ ${SANITIZE_PRINTCHECK:-1} == 0 ]] && EXCLUDE="printcheck"

# -O1 -g1: line numbers in every report, and builds fast enough for CI on two cores.
configure() {  # DIR SANITIZERS [TARGETS...]
  local dir=$1 san=$2
  shift 2
  if [[ ! -f $dir/build.ninja ]]; then
    cmake -S . -B "$dir" -G Ninja -DCMAKE_BUILD_TYPE=Release -DCMAKE_CXX_FLAGS_RELEASE="-O1 -g1 -DNDEBUG" \
      -DSCANFORGE_CUDA=OFF -DSCANFORGE_BENCH=OFF -DSCANFORGE_SANITIZE="$san" >/dev/null
  fi
  ninja -C "$dir" -j"$JOBS" "$@"
}

status=0
if [[ $MODE == all || $MODE == asan ]]; then
  echo "== ASan + UBSan: whole test suite (build-asan)"
  configure build-asan address,undefined
  ASAN_OPTIONS=${ASAN_OPTIONS:-detect_leaks=1:abort_on_error=1:strict_string_checks=1:detect_stack_use_after_return=1} \
  UBSAN_OPTIONS=${UBSAN_OPTIONS:-halt_on_error=1:print_stacktrace=1} \
    ctest --test-dir build-asan --output-on-failure -j"$JOBS" -LE "$EXCLUDE" "$@" || status=1
fi
if [[ $MODE == all || $MODE == tsan ]]; then
  echo "== TSan: multi-threaded tests (build-tsan)"
  # Kernels with high mmap randomisation (vm.mmap_rnd_bits > 28) break TSan's fixed memory
  # layout ("unexpected memory mapping"), also in the test discovery that runs at build time;
  # running without address-space randomisation avoids it.
  RUN=()
  if [[ $(cat /proc/sys/vm/mmap_rnd_bits 2>/dev/null || echo 28) -gt 28 ]]; then RUN=(setarch "$(uname -m)" -R); fi
  # Only what the multi-threaded tests need: the CLI (the tests run it) and their test programs.
  "${RUN[@]}" bash -c "$(declare -f configure); JOBS=$JOBS; configure build-tsan thread scanforge ${TSAN_TESTS//|/ }"
  "${RUN[@]}" build-tsan/scanforge --version >/dev/null || { echo "TSan binaries cannot run here" >&2; exit 1; }
  TSAN_OPTIONS=${TSAN_OPTIONS:-halt_on_error=1:second_deadlock_stack=1} \
    "${RUN[@]}" ctest --test-dir build-tsan --output-on-failure -j"$JOBS" \
    -L "^(${TSAN_LABELS})\$" -LE "$EXCLUDE" "$@" || status=1
fi
exit $status
