#!/usr/bin/env bash
# Builds the libFuzzer targets (clang, -fsanitize=fuzzer,address,undefined) and runs each one.
#
#   scripts/fuzz.sh                  every target for 60 s
#   scripts/fuzz.sh -t 20            every target for 20 s (CI)
#   scripts/fuzz.sh -r 1000000       every target for 1 M executions (the campaign)
#   scripts/fuzz.sh -t 30 mesh_ply   some targets only
#   scripts/fuzz.sh --regressions    only replay fuzz/regressions/ and the seeds (no fuzzing)
#
# Options: -t SECONDS, -r RUNS, -j N (targets run side by side; default 1), -w N (libFuzzer
# -workers/-jobs per target; default 1), --build-dir DIR (default build-fuzz), --no-build.
#
# Per target: the kept crashing inputs (fuzz/regressions/<target>/) and the committed seeds
# (fuzz/corpus/<target>/) are replayed first, and must all pass; then libFuzzer runs on a
# working corpus in BUILD_DIR/fuzz-corpus/<target>/ seeded from fuzz/corpus, fuzz/regressions
# and, when ../shared/data exists, seeds made from the real captures and meshes there.
# A finding (crash, leak, sanitizer report, an input over 1 s (FUZZ_TIMEOUT=N to change: on a
# heavily shared machine wall-clock timeouts fire on CPU starvation), RSS over 2.5 GB, one malloc
# over 2 GB) is saved under BUILD_DIR/fuzz-artifacts/<target>/ and the script exits 1.
# Prints one line per target: executions, exec/s, libFuzzer's cov (edges) and ft (features),
# corpus size, and the outcome; the table also goes to BUILD_DIR/fuzz-summary.txt.
# FUZZ_MAX_LEN=N caps the input size (default 65536).
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$(pwd)

TIME=60
RUNS=""
PAR=1
WORKERS=1
BUILD_DIR=build-fuzz
BUILD=1
REPLAY_ONLY=0
TARGETS=()
while [[ $# -gt 0 ]]; do
  case "$1" in
    -t) TIME=$2; shift 2 ;;
    -r) RUNS=$2; shift 2 ;;
    -j) PAR=$2; shift 2 ;;
    -w) WORKERS=$2; shift 2 ;;
    --build-dir) BUILD_DIR=$2; shift 2 ;;
    --no-build) BUILD=0; shift ;;
    --regressions) REPLAY_ONLY=1; shift ;;
    -h|--help) sed -n '2,23p' "$0"; exit 0 ;;
    -*) echo "fuzz.sh: unknown option $1" >&2; exit 2 ;;
    *) TARGETS+=("$1"); shift ;;
  esac
done

ALL_TARGETS=(png_depth png_confidence exr_depth color_image stray_odometry stray_camera_matrix record3d_metadata
  seven_scenes_pose seven_scenes_intrinsics redwood_log redwood_intrinsics polycam_camera scanner3d_frame jpeg_size
  arkitscenes_pincam arkitscenes_traj mesh_stl mesh_obj mesh_ply mesh_off volume_npy)
[[ ${#TARGETS[@]} -eq 0 ]] && TARGETS=("${ALL_TARGETS[@]}")

if [[ $BUILD -eq 1 ]]; then
  if ! command -v clang++ >/dev/null; then
    echo "fuzz.sh: clang++ not found (apt-get install clang libclang-rt-14-dev)" >&2
    exit 2
  fi
  if [[ ! -f $BUILD_DIR/build.ninja ]]; then
    CC=clang CXX=clang++ cmake -S . -B "$BUILD_DIR" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo \
      -DSCANFORGE_FUZZ=ON -DSCANFORGE_SANITIZE=address,undefined -DSCANFORGE_CUDA=OFF \
      -DSCANFORGE_TESTS=OFF -DSCANFORGE_BENCH=OFF >/dev/null
  fi
  ninja -C "$BUILD_DIR" -j"${JOBS:-$(nproc)}" fuzz_all >/dev/null
fi
BUILD_DIR=$(cd "$BUILD_DIR" && pwd)

# Seeds from the real data, made fresh each run (the data is not ours to commit).
SHARED_SEEDS=""
if [[ -d "$ROOT/../shared/data" ]]; then
  SHARED_SEEDS="$BUILD_DIR/fuzz-shared-seeds"
  rm -rf "$SHARED_SEEDS"
  "$BUILD_DIR/fuzz_make_seeds" "$SHARED_SEEDS" --shared "$ROOT/../shared/data" >/dev/null
fi

export ASAN_OPTIONS=${ASAN_OPTIONS:-detect_leaks=1:allocator_may_return_null=0:abort_on_error=0}
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}
LIMITS=(-timeout="${FUZZ_TIMEOUT:-1}" -rss_limit_mb=2560 -malloc_limit_mb=2048 -max_len="${FUZZ_MAX_LEN:-65536}" -print_final_stats=1)
SUMMARY="$BUILD_DIR/fuzz-summary.txt"
LOGDIR="$BUILD_DIR/fuzz-logs"
mkdir -p "$LOGDIR"

run_one() {
  local t=$1 bin="$BUILD_DIR/fuzz_$1" log="$LOGDIR/$1.log"
  local work="$BUILD_DIR/fuzz-corpus/$t" art="$BUILD_DIR/fuzz-artifacts/$t/"
  mkdir -p "$work" "$art"
  local seeds=()  # a target may have no committed seeds yet (it then starts from an empty input)
  [[ -d "$ROOT/fuzz/corpus/$t" ]] && seeds+=("$ROOT/fuzz/corpus/$t")
  [[ -d "$ROOT/fuzz/regressions/$t" ]] && seeds+=("$ROOT/fuzz/regressions/$t")
  [[ -n $SHARED_SEEDS && -d "$SHARED_SEEDS/$t" ]] && seeds+=("$SHARED_SEEDS/$t")
  # 1. Replay: every kept regression and seed must run clean.
  local replay=()
  for d in "${seeds[@]}"; do
    while IFS= read -r -d '' f; do replay+=("$f"); done < <(find "$d" -type f -print0)
  done
  if ! "$bin" "${LIMITS[@]}" -runs=1 "${replay[@]}" >"$log.replay" 2>&1; then
    printf '%-24s REPLAY FAILED (see %s)\n' "$t" "$log.replay"
    return 1
  fi
  if [[ $REPLAY_ONLY -eq 1 ]]; then
    printf '%-24s replayed %d files: clean\n' "$t" "${#replay[@]}"
    return 0
  fi
  # 2. Fuzz.
  local budget=(-max_total_time="$TIME")
  [[ -n $RUNS ]] && budget=(-runs="$RUNS")
  local par=()
  [[ $WORKERS -gt 1 ]] && par=(-workers="$WORKERS" -jobs="$WORKERS")
  local rc=0
  local jobdir="$LOGDIR/$t.jobs"
  rm -rf "$jobdir" && mkdir -p "$jobdir"
  ( cd "$jobdir" && "$bin" "${LIMITS[@]}" "${budget[@]}" "${par[@]}" -artifact_prefix="$art" \
      "$work" "${seeds[@]}" ) >"$log" 2>&1 || rc=$?
  # With -jobs, each worker logs to fuzz-N.log in its folder.
  cat "$jobdir"/fuzz-*.log >>"$log" 2>/dev/null || true
  local runs cov ft corp rate
  runs=$(grep -ho 'stat::number_of_executed_units: *[0-9]*' "$log" | awk '{s+=$2} END {print s+0}')
  rate=$(grep -ho 'stat::average_exec_per_sec: *[0-9]*' "$log" | awk '{s+=$2} END {print s+0}')
  cov=$(grep -o 'cov: [0-9]*' "$log" | tail -1 | awk '{print $2}')
  ft=$(grep -o 'ft: [0-9]*' "$log" | tail -1 | awk '{print $2}')
  corp=$(find "$work" -type f | wc -l)
  local verdict="clean"
  [[ $rc -ne 0 ]] && verdict="FINDING rc=$rc: $(grep -m1 -E 'ERROR: |FUZZ FINDING|runtime error|SUMMARY' "$log" | cut -c1-120) (log $log, inputs $art)"
  printf '%-24s runs %10s  exec/s %6s  cov %5s  ft %6s  corpus %5s  %s\n' "$t" "$runs" "$rate" "${cov:-?}" "${ft:-?}" \
    "$corp" "$verdict"
  return $rc
}

echo "fuzz.sh: $([[ -n $RUNS ]] && echo "$RUNS runs" || echo "$TIME s") per target, ${#TARGETS[@]} target(s), build $BUILD_DIR"
: >"$SUMMARY"
status=0
pids=()
for t in "${TARGETS[@]}"; do
  if [[ ! -x "$BUILD_DIR/fuzz_$t" ]]; then
    echo "fuzz.sh: no target fuzz_$t in $BUILD_DIR" >&2
    exit 2
  fi
  if [[ $PAR -le 1 ]]; then
    run_one "$t" | tee -a "$SUMMARY" || status=1
  else
    (run_one "$t" >>"$SUMMARY") &
    pids+=($!)
    if [[ ${#pids[@]} -ge $PAR ]]; then
      wait "${pids[0]}" || status=1
      pids=("${pids[@]:1}")
    fi
  fi
done
for p in "${pids[@]}"; do wait "$p" || status=1; done
[[ $PAR -gt 1 ]] && cat "$SUMMARY"
exit $status
