#!/usr/bin/env bash
# Runs the whole test suite: installs what is missing (build dependencies and the independent
# mesh checkers PrusaSlicer, admesh, MeshLab), builds, and runs every test through CTest.
# Tests on real captures read ../shared/data and skip visibly when it is absent.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh deps checkers build
ctest --test-dir "${BUILD_DIR:-build}" --output-on-failure -j"$(nproc)" "$@"
