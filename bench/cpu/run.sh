#!/usr/bin/env bash
# The CPU benchmark of issue 6 in one command: ScanForge side by side with Open3D (legacy
# ScalableTSDFVolume and UniformTSDFVolume, tensor VoxelBlockGrid), vtkFlyingEdges3D and
# skimage.measure.marching_cubes, on the same frames / the same volume, in one run.
#
#   bench/cpu/run.sh [--build DIR] [--work DIR] [--quick] [--no-guard] [-- extra bench.py args]
#
# Installs the Debian packages it needs when missing (python3-open3d python3-vtk9
# python3-skimage python3-numpy time; apt-get, root), builds ScanForge (Release, CUDA off)
# into --build (default build-cpubench) when its CLI is missing or older than the sources,
# runs bench/cpu/bench.py, records the regression-guard reference
# (scripts/perf_guard.sh --record -> bench/cpu/perf_reference.json) and writes
# bench/cpu/RESULTS.md (machine, date, package versions, commands, tables). About 15-20
# minutes on a 2-core machine; --quick runs the object case only with fewer repeats.
set -euo pipefail
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
REPO="$(cd "$HERE/../.." && pwd)"
BUILD="$REPO/build-cpubench"
WORK=""
QUICK=0
GUARD=1
EXTRA=()
while [[ $# -gt 0 ]]; do
  case "$1" in
    --build) BUILD="$2"; shift 2 ;;
    --work) WORK="$2"; shift 2 ;;
    --quick) QUICK=1; shift ;;
    --no-guard) GUARD=0; shift ;;
    --) shift; EXTRA=("$@"); break ;;
    -h|--help) sed -n '2,16p' "$0"; exit 0 ;;
    *) echo "run.sh: unknown argument $1 (see --help)" >&2; exit 2 ;;
  esac
done
WORK="${WORK:-$BUILD/cpubench-work}"

# 1. Packages (Debian only).
need=()
for p in python3-open3d python3-vtk9 python3-skimage python3-numpy time; do
  [[ "$(dpkg-query -W -f='${Status}' "$p" 2>/dev/null || true)" == *"install ok installed"* ]] || need+=("$p")
done
if [[ ${#need[@]} -gt 0 ]]; then
  echo "run.sh: installing ${need[*]}"
  SUDO=""
  [[ $(id -u) -ne 0 ]] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need[@]}"
fi
/usr/bin/python3 -c "import open3d, vtkmodules.vtkFiltersCore, skimage.measure, numpy" \
  || { echo "run.sh: the Python packages do not import (see above)" >&2; exit 1; }

# 2. ScanForge (Release, CPU only).
if [[ ! -f "$BUILD/CMakeCache.txt" ]]; then
  cmake -S "$REPO" -B "$BUILD" -G Ninja -DCMAKE_BUILD_TYPE=Release -DSCANFORGE_CUDA=OFF
fi
cmake --build "$BUILD" -j"$(nproc)" --target scanforge
CLI="$BUILD/scanforge"
[[ -x "$CLI" ]] || { echo "run.sh: no CLI at $CLI after the build" >&2; exit 1; }
# The in-process extraction timer (bench/cpu/extract_micro.cpp, a CMake target of bench/).
# Optional: the benchmark runs without it.
cmake --build "$BUILD" -j"$(nproc)" --target extract_micro ||
  echo "run.sh: warning: could not build extract_micro; the in-process extraction row is left out" >&2

# 3. The benchmark.
DATA="$REPO/../shared/data"
[[ -d "$DATA/captures" ]] || { echo "run.sh: shared data not found at $DATA" >&2; exit 1; }
mkdir -p "$WORK"
ARGS=(--build "$BUILD" --work "$WORK" --data "$DATA" --results "$HERE/RESULTS.md")
if [[ $QUICK -eq 1 ]]; then
  ARGS+=(--only object --sf-runs 2 --o3d-repeats-small 1 --mesh-runs 3 --extract-repeats 3 --finish-repeats 2 --micro-repeats 7)
fi
if [[ $GUARD -eq 1 ]]; then
  # The regression-guard reference, recorded on this machine in this run (5 runs, ~1 min).
  "$REPO/scripts/perf_guard.sh" --build "$BUILD" --record --runs 5
  ARGS+=(--perf-reference "$HERE/perf_reference.json")
fi
/usr/bin/python3 "$HERE/bench.py" "${ARGS[@]}" "${EXTRA[@]}"
