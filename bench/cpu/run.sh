#!/usr/bin/env bash
# The CPU benchmark of issue 6 in one command: ScanForge side by side with Open3D (legacy
# ScalableTSDFVolume and UniformTSDFVolume, tensor VoxelBlockGrid), vtkFlyingEdges3D and
# skimage.measure.marching_cubes, on the same frames / the same volume, in one run.
#
#   bench/cpu/run.sh [--build DIR] [--work DIR] [--quick] [--no-guard] [-- extra bench.py args]
#   bench/cpu/run.sh --capture DIR [--voxel M] [--box X0,Y0,Z0,X1,Y1,Z1] [--build DIR] [--work DIR]
#
# With --capture (repeatable) it benchmarks your own captures instead (any layout ScanForge
# reads; Open3D's side reads the 7-Scenes / 3DMatch, Redwood and Stray layouts): a room scan at --voxel
# (default 0.02) inside ScanForge's observed bounds, or an object scan inside --box. The report
# then goes to WORK/RESULTS.md, and neither bench/cpu/RESULTS.md nor the regression-guard
# reference is touched.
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
CAPTURES=()
CAP_ARGS=()
while [[ $# -gt 0 ]]; do
  case "$1" in
    --build) BUILD="$2"; shift 2 ;;
    --work) WORK="$2"; shift 2 ;;
    --quick) QUICK=1; shift ;;
    --no-guard) GUARD=0; shift ;;
    --capture)
      [[ -d "${2:-}" ]] || { echo "run.sh: --capture ${2:-}: not a folder" >&2; exit 2; }
      CAPTURES+=(--capture "$(realpath "$2")"); shift 2 ;;
    --voxel) CAP_ARGS+=(--capture-voxel "$2"); shift 2 ;;
    --box) CAP_ARGS+=(--capture-box "$2"); shift 2 ;;
    --) shift; EXTRA=("$@"); break ;;
    -h|--help) sed -n '2,21p' "$0"; exit 0 ;;
    *) echo "run.sh: unknown argument $1 (see --help)" >&2; exit 2 ;;
  esac
done
WORK="${WORK:-$BUILD/cpubench-work}"
if [[ ${#CAP_ARGS[@]} -gt 0 && ${#CAPTURES[@]} -eq 0 ]]; then
  echo "run.sh: --voxel and --box go with --capture DIR (see --help)" >&2; exit 2
fi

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
if [[ ${#CAPTURES[@]} -eq 0 && ! -d "$DATA/captures" ]]; then
  echo "run.sh: shared data not found at $DATA (or benchmark your own: --capture DIR)" >&2; exit 1
fi
mkdir -p "$WORK"
RESULTS="$HERE/RESULTS.md"
if [[ ${#CAPTURES[@]} -gt 0 ]]; then
  RESULTS="$WORK/RESULTS.md"
  GUARD=0
fi
ARGS=(--build "$BUILD" --work "$WORK" --data "$DATA" --results "$RESULTS")
if [[ ${#CAPTURES[@]} -gt 0 ]]; then
  ARGS+=("${CAPTURES[@]}" "${CAP_ARGS[@]}" --only capture)
fi
if [[ $QUICK -eq 1 ]]; then
  [[ ${#CAPTURES[@]} -gt 0 ]] || ARGS+=(--only object)
  ARGS+=(--sf-runs 2 --o3d-repeats-small 1 --mesh-runs 3 --extract-repeats 3 --finish-repeats 2 --micro-repeats 7)
fi
if [[ $GUARD -eq 1 ]]; then
  # The regression-guard reference, recorded on this machine in this run (5 runs, ~1 min).
  "$REPO/scripts/perf_guard.sh" --build "$BUILD" --record --runs 5
  ARGS+=(--perf-reference "$HERE/perf_reference.json")
fi
/usr/bin/python3 "$HERE/bench.py" "${ARGS[@]}" "${EXTRA[@]}"
