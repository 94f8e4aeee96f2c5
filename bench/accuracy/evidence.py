#!/usr/bin/env python3
"""How far each kind of vertex of `--evidence-colors` lies from the ground truth.

For each object and seed: `scanforge simulate` (the measured noise, 150 frames, one turn),
`scanforge reconstruct --evidence-colors --world-frame` with the simulator's suggested box at
2 mm voxels, then every vertex's distance to the ground-truth surface (Open3D's
RaycastingScene.compute_distance, an exact point-to-triangle distance independent of
`scanforge compare`), grouped by the colour the reconstruction gave the vertex. Vertices
within 3 mm of the table are left out, as in bench/accuracy/run.py. Prints a Markdown table
(also written to OUT/EVIDENCE.md).

    /usr/bin/python3 bench/accuracy/evidence.py --build build [--seeds 1,2,3,4] [--out DIR]
"""
import argparse
import json
import os
import subprocess
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from run import OBJECTS  # noqa: E402  (the accuracy benchmark's objects and sizes)

# The palette of scanforge::evidence_color (src/extract/extract_plan.cpp).
KINDS = {(190, 190, 190): "measured", (240, 200, 40): "inferred", (235, 120, 30): "unobserved",
         (60, 120, 220): "box"}
ORDER = ["measured", "inferred", "unobserved", "box"]


def run(cmd):
    p = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    if p.returncode != 0:
        sys.exit(f"command failed ({p.returncode}): {' '.join(cmd)}\n{p.stdout[-2000:]}")
    return p.stdout


def distances(mesh_path, truth_path, y_min):
    import open3d as o3d
    m = o3d.io.read_triangle_mesh(mesh_path)
    v = np.asarray(m.vertices).astype(np.float32)
    c = np.rint(np.asarray(m.vertex_colors) * 255).astype(int)
    gt = o3d.io.read_triangle_mesh(truth_path)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(gt))
    d = scene.compute_distance(o3d.core.Tensor(v)).numpy() * 1000.0
    keep = v[:, 1] >= y_min
    kinds = np.array([KINDS.get(tuple(x), "?") for x in c])
    return d[keep], kinds[keep]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--build", default="build")
    ap.add_argument("--seeds", default="1,2,3,4")
    ap.add_argument("--out", default=os.path.join(ROOT, "out", "bench-evidence"))
    ap.add_argument("--objects", default="bunny,spot,fertility")
    a = ap.parse_args()
    cli = os.path.join(ROOT, a.build, "scanforge")
    if not os.path.exists(cli):
        sys.exit(f"{cli}: not built")
    os.makedirs(a.out, exist_ok=True)
    wanted = a.objects.split(",")
    rows = []
    for name, mesh, size in OBJECTS:
        if name not in wanted:
            continue
        if not os.path.exists(mesh):
            print(f"{name}: {mesh} is absent: skipped")
            continue
        per = {k: [] for k in ORDER}
        for seed in a.seeds.split(","):
            cap = os.path.join(a.out, f"cap-{name}-s{seed}")
            if not os.path.exists(os.path.join(cap, "scanforge_sim.json")):
                run([cli, "simulate", mesh, "-o", cap, "--size", str(size), "--frames", "150", "--seed", seed, "-q"])
            with open(os.path.join(cap, "scanforge_sim.json")) as f:
                meta = json.load(f)
            out = os.path.join(a.out, f"rec-{name}-s{seed}.ply")
            run([cli, "reconstruct", cap, "-o", out, "--box", meta["suggested_box"], "--world-frame", "--voxel",
                 "0.002", "--evidence-colors", "-q"])
            y_min = float(meta["compare_clip_box"].split(",")[1])
            d, kinds = distances(out, os.path.join(cap, "ground_truth.ply"), y_min)
            for k in ORDER:
                per[k].append(d[kinds == k])
            per.setdefault("all", []).append(d)
        for k in ORDER + ["all"]:
            d = np.concatenate(per[k]) if per[k] else np.zeros(0)
            total = sum(len(x) for x in per["all"])
            if len(d) == 0:
                rows.append((name, k, 0, 0.0, None, None, None))
                continue
            rows.append((name, k, len(d), 100.0 * len(d) / total, float(d.mean()), float(np.percentile(d, 95)),
                         100.0 * float((d > 3.0).mean())))
    lines = [f"Seeds {a.seeds}, 150 frames, one turn, 2 mm voxels, defaults plus `--evidence-colors`; "
             "vertex-to-truth distance (mm), vertices 3 mm or more above the table.", "",
             "| object | vertices | share | mean (mm) | p95 (mm) | over 3 mm |", "|---|---|---|---|---|---|"]
    for name, k, n, share, mean, p95, over in rows:
        if mean is None:
            lines.append(f"| {name} | {k}: 0 | 0 % | - | - | - |")
        else:
            lines.append(f"| {name} | {k}: {n} | {share:.1f} % | {mean:.2f} | {p95:.2f} | {over:.1f} % |")
    text = "\n".join(lines) + "\n"
    with open(os.path.join(a.out, "EVIDENCE.md"), "w") as f:
        f.write(text)
    print(text)


if __name__ == "__main__":
    main()
