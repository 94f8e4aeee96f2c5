#!/usr/bin/env bash
# Quick start: installs what is missing, builds build/scanforge, then runs the main job on the
# embedded default: a simulated iPhone LiDAR orbit of a 20 cm Spot (data/spot.obj, CC0) on a
# table, reconstructed into out/spot.stl (millimetres, printer frame) with out/spot-report.json.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh deps build
mkdir -p out
rm -rf out/spot-capture
build/scanforge simulate data/spot.obj -o out/spot-capture --size 0.2 --frames 150 --seed 1
# The volume box: the object with a margin, its bottom face just above the table top (a flat
# base), as simulate writes it beside the capture (scanforge_sim.json).
BOX=$(sed -n 's/.*"suggested_box": "\([^"]*\)".*/\1/p' out/spot-capture/scanforge_sim.json)
build/scanforge reconstruct out/spot-capture -o out/spot.stl --box "$BOX" --report out/spot-report.json
build/scanforge check out/spot.stl | tail -n 1
echo "quickstart: wrote out/spot.stl and out/spot-report.json"
