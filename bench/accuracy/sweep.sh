#!/usr/bin/env bash
# Lever sweep on captures with ground truth: reconstruct each object with the given extra
# `scanforge reconstruct` options, judge it with `scanforge compare` (40000 samples, the same
# clip box and visible-truth completeness as bench/accuracy/run.py) and `scanforge check`
# (genus), one line per object. The captures are those run.py writes (its --out folder holds
# cap-OBJECT-150/), or any made by `scanforge simulate` with the same sizes.
#
#   bench/accuracy/sweep.sh TAG [reconstruct options...]
#   env: SF (CLI, default build/scanforge), CAPS (folder of cap-OBJECT-150, default
#        out/bench-accuracy), OBJS (default "bunny spot fertility"), WORK (default /tmp/sf-sweep)
set -uo pipefail
ROOT=$(cd "$(dirname "$0")/../.." && pwd)
SF=${SF:-$ROOT/build/scanforge}
CAPS=${CAPS:-$ROOT/out/bench-accuracy}
WORK=${WORK:-/tmp/sf-sweep}
TAG=${1:?usage: sweep.sh TAG [reconstruct options...]}
shift
mkdir -p "$WORK"
# Boxes as run.py sets them: the simulated object box plus 2 cm on the sides and top, the table
# top + 1 mm at the bottom; the comparison clip starts 3 mm above the table.
declare -A BOX=([bunny]=-0.0950,0.7510,-0.0781,0.0950,0.9186,0.0781
                [spot]=-0.0749,0.7510,-0.1200,0.0749,0.9668,0.1200
                [fertility]=-0.1450,0.7510,-0.0660,0.1450,0.9511,0.0660)
for o in ${OBJS:-bunny spot fertility}; do
  cap=$CAPS/cap-$o-150
  b=${BOX[$o]}
  clip=$(echo "$b" | awk -F, '{printf "%s,%.4f,%s,%s,%s,%s", $1, $2 + 0.002, $3, $4, $5, $6}')
  out=$WORK/$TAG-$o.ply
  t0=$(date +%s.%N)
  if ! "$SF" reconstruct "$cap" -o "$out" --box "$b" --world-frame --voxel 0.002 "$@" > "$WORK/$TAG-$o.log" 2>&1; then
    echo "$TAG $o: reconstruct failed: $(tail -1 "$WORK/$TAG-$o.log")"
    continue
  fi
  t1=$(date +%s.%N)
  genus=$("$SF" check "$out" | grep -o "genus [0-9-]*" | head -1)
  "$SF" compare "$out" "$cap/ground_truth.ply" --json --samples 40000 --clip-box "$clip" \
    --visible-reference "$cap/ground_truth_visible.ply" > "$WORK/$TAG-$o.cmp.json"
  python3 - "$TAG" "$o" "$genus" "$t0" "$t1" "$WORK/$TAG-$o.cmp.json" <<'PY'
import json, sys
tag, o, genus, t0, t1, f = sys.argv[1:]
d = json.load(open(f))
a, v, ob = d["mesh_to_reference"], d["visible_reference_to_mesh"], d["observed_mesh_to_reference"]
print(f"{tag:14s} {o:10s} accuracy {a['mean_mm']:.2f}/{a['p95_mm']:.2f}  observed {ob['mean_mm']:.2f}/{ob['p95_mm']:.2f}"
      f"  completeness {v['mean_mm']:.2f}/{v['p95_mm']:.2f} @2mm {100 * d['completeness_visible']['2mm']:.1f}%"
      f"  {genus}  {float(t1) - float(t0):.0f} s")
PY
done
