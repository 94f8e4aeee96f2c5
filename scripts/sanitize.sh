#!/usr/bin/env bash
# Sanitizer runs of the test suite (CI calls this after scripts/test.sh).
#
#   scripts/sanitize.sh            ASan+UBSan (whole suite) and TSan (multi-threaded tests)
#   scripts/sanitize.sh asan       only ASan+UBSan, in build-asan
#   scripts/sanitize.sh tsan       only TSan, in build-tsan (builds build-tsan-tbb/ first if needed)
#   scripts/sanitize.sh tsan-tbb   only build (or confirm) the cached TSan oneTBB in build-tsan-tbb
#
# Every report is fatal (-fno-sanitize-recover=all, halt_on_error): findings are fixed, not
# suppressed; there is no suppression file. SANITIZE_PRINTCHECK=0 skips the tests labelled
# printcheck (external slicers on big meshes) for a quicker run; tests labelled gpu skip
# themselves without a GPU. Extra arguments after the mode go to ctest (e.g. -R Hostile).
# The TSan run covers the tests that run code on several threads (see TSAN_LABELS below), linked
# against a oneTBB built with -fsanitize=thread from Debian's own source package (onetbb, the same
# version as libtbb-dev), built once into build-tsan-tbb/ (git-ignored, reused while the Debian
# version and the flags are unchanged; scripts/setup.sh tbb-source adds the bookworm deb-src entry
# that `apt-get source onetbb` needs). Debian's binary libtbb is not instrumented: TSan cannot see
# its synchronisation and reports races inside TBB that are not ScanForge's.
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
      -DSCANFORGE_CUDA=OFF -DSCANFORGE_BENCH=OFF -DSCANFORGE_SANITIZE="$san" ${CMAKE_EXTRA:-} >/dev/null
  fi
  ninja -C "$dir" -j"$JOBS" "$@"
}

# oneTBB built with -fsanitize=thread from Debian's source package, once, into $TSAN_TBB:
# src/ (apt-get source onetbb), build/, install/ (only libtbb: no tests, examples, tbbmalloc or
# tbbbind, which ScanForge does not use). install/.stamp records the version and flags built.
TSAN_TBB=${TSAN_TBB:-$PWD/build-tsan-tbb}
build_tsan_tbb() {
  local version flags stamp src
  version=$(dpkg-query -W -f='${source:Version}' libtbb-dev 2>/dev/null || true)
  [[ -n $version ]] || { echo "sanitize.sh: libtbb-dev is not installed (scripts/setup.sh deps)" >&2; exit 1; }
  flags="-fsanitize=thread -O1 -g1 -fno-omit-frame-pointer"
  stamp="onetbb $version $flags $(g++ -dumpfullversion)"
  if [[ -f $TSAN_TBB/install/.stamp && $(cat "$TSAN_TBB/install/.stamp") == "$stamp" ]]; then
    echo "== TSan oneTBB $version: cached in $TSAN_TBB/install"
    return
  fi
  echo "== TSan oneTBB $version: building from Debian's source package into $TSAN_TBB"
  local start=$SECONDS
  rm -rf "$TSAN_TBB"
  mkdir -p "$TSAN_TBB/src"
  (cd "$TSAN_TBB/src" && apt-get source -qq --only-source "onetbb=$version" >/dev/null 2>"$TSAN_TBB/src/apt.log") || {
    cat "$TSAN_TBB/src/apt.log" >&2
    echo "sanitize.sh: 'apt-get source onetbb=$version' failed: the bookworm deb-src entry is missing" \
      "(scripts/setup.sh tbb-source adds it) or Debian's archive cannot be reached" >&2
    exit 1
  }
  src=$(find "$TSAN_TBB/src" -mindepth 1 -maxdepth 1 -type d -name 'onetbb-*' -print -quit)
  # Debian's patches are applied by dpkg-source; the flags are upstream's own TSan support
  # (TBB_SANITIZE, cmake/sanitize.cmake). IPO is off: GCC does not instrument LTO objects then.
  cmake -S "$src" -B "$TSAN_TBB/build" -G Ninja -DCMAKE_BUILD_TYPE=Release \
    -DCMAKE_CXX_FLAGS_RELEASE="-O1 -g1 -DNDEBUG" \
    -DCMAKE_CXX_FLAGS="-fno-omit-frame-pointer" -DTBB_SANITIZE=thread -DTBB_ENABLE_IPO=OFF \
    -DTBB_TEST=OFF -DTBB_EXAMPLES=OFF -DTBB_STRICT=OFF -DTBBMALLOC_BUILD=OFF -DTBB4PY_BUILD=OFF \
    -DTBB_DISABLE_HWLOC_AUTOMATIC_SEARCH=ON -DCMAKE_INSTALL_PREFIX="$TSAN_TBB/install" \
    -DCMAKE_INSTALL_LIBDIR=lib >/dev/null
  ninja -C "$TSAN_TBB/build" -j"$JOBS" install >/dev/null
  echo "$stamp" >"$TSAN_TBB/install/.stamp"
  echo "== TSan oneTBB $version: built in $((SECONDS - start)) s"
}

# Controls for the TSan oneTBB, so that a clean TSan run means something: a race-free
# tbb::parallel_for must run without a report (Debian's uninstrumented libtbb gives a dozen
# false reports here), and the same loop with a deliberate data race must be reported.
tsan_tbb_control() {
  local dir=$TSAN_TBB/control rc=0
  mkdir -p "$dir"
  cat >"$dir/control.cpp" <<'EOF_CONTROL'
#include <tbb/parallel_for.h>
#include <cstdio>
#include <vector>
int main(int argc, char**) {
  std::vector<long> v(1 << 16, 1);
  long racy_sum = 0;
  tbb::parallel_for(0, int(v.size()), [&](int i) {
    v[std::size_t(i)] *= 2;
    if (argc > 1) racy_sum += v[std::size_t(i)];  // the deliberate race
  });
  std::printf("%ld\n", racy_sum);
}
EOF_CONTROL
  g++ -std=c++20 -O1 -g -fsanitize=thread "$dir/control.cpp" -I"$TSAN_TBB/install/include" \
    -L"$TSAN_TBB/install/lib" -ltbb -Wl,-rpath,"$TSAN_TBB/install/lib" -o "$dir/control"
  "${RUN[@]}" env TSAN_OPTIONS=halt_on_error=1 "$dir/control" >/dev/null 2>"$dir/clean.log" ||
    { cat "$dir/clean.log" >&2; echo "sanitize.sh: TSan reports a race-free tbb::parallel_for (oneTBB not instrumented?)" >&2; exit 1; }
  "${RUN[@]}" env TSAN_OPTIONS=halt_on_error=1 "$dir/control" racy >/dev/null 2>"$dir/racy.log" || rc=$?
  grep -q "WARNING: ThreadSanitizer: data race" "$dir/racy.log" ||
    { cat "$dir/racy.log" >&2; echo "sanitize.sh: TSan missed the control's deliberate race (rc $rc)" >&2; exit 1; }
  echo "== TSan oneTBB control: race-free loop clean, deliberate race reported"
}

status=0
if [[ $MODE == tsan-tbb ]]; then RUN=(); build_tsan_tbb; tsan_tbb_control; exit 0; fi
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
  build_tsan_tbb
  tsan_tbb_control
  TBB_CMAKE_DIR=$(dirname "$(find "$TSAN_TBB/install" -name TBBConfig.cmake -print -quit)")
  # A build-tsan/ configured against another oneTBB (Debian's, or an older cache) starts afresh.
  if [[ -f build-tsan/CMakeCache.txt && $(sed -n 's/^TBB_DIR:[A-Z]*=//p' build-tsan/CMakeCache.txt) != "$TBB_CMAKE_DIR" ]]; then
    rm -rf build-tsan
  fi
  # Only what the multi-threaded tests need: the CLI (the tests run it) and their test programs.
  # CMAKE_PREFIX_PATH / TBB_DIR select the TSan oneTBB; CMake puts its lib folder into the build
  # tree's RPATH, and LD_LIBRARY_PATH below makes sure of it for every process the tests start.
  CMAKE_EXTRA="-DCMAKE_PREFIX_PATH=$TSAN_TBB/install -DTBB_DIR=$TBB_CMAKE_DIR"
  "${RUN[@]}" bash -c "$(declare -f configure); JOBS=$JOBS; CMAKE_EXTRA='$CMAKE_EXTRA'; configure build-tsan thread scanforge ${TSAN_TESTS//|/ }"
  "${RUN[@]}" build-tsan/scanforge --version >/dev/null || { echo "TSan binaries cannot run here" >&2; exit 1; }
  TBB_LIB=$(dirname "$(find "$TSAN_TBB/install" -name 'libtbb.so.*' -print -quit)")
  export LD_LIBRARY_PATH="$TBB_LIB${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
  # Refuse to run against an uninstrumented libtbb: its reports would be noise, not findings.
  # ldd's output is captured first: under pipefail, `ldd | grep -q` fails at random when grep
  # exits at the first match and ldd dies of SIGPIPE (a CI run failed so, on a correct binary).
  LDD_OUT=$(ldd build-tsan/scanforge)
  grep -q "libtbb.so.* => $TBB_LIB/" <<<"$LDD_OUT" ||
    { echo "sanitize.sh: build-tsan/scanforge does not load the TSan libtbb of $TBB_LIB:" >&2; echo "$LDD_OUT" >&2; exit 1; }
  # Real thread counts: TBB's default arena (one thread per core) plus the explicit 1, 2 and 16
  # threads of the determinism tests and the scan session's worker threads.
  # Nothing is left out (TSAN_SKIP, a ctest -E regex, can leave tests out by hand).
  SKIP=()
  [[ -n "${TSAN_SKIP:-}" ]] && SKIP=(-E "$TSAN_SKIP")
  TSAN_OPTIONS=${TSAN_OPTIONS:-halt_on_error=1:second_deadlock_stack=1:history_size=4} \
    "${RUN[@]}" ctest --test-dir build-tsan --output-on-failure -j"$JOBS" \
    -L "^(${TSAN_LABELS})\$" -LE "$EXCLUDE" "${SKIP[@]}" "$@" || status=1
fi
exit $status
