#!/usr/bin/python3
"""Box fitting and the finish gate of the scan session (docs/SESSION.md), measured against the
simulator's ground truth on ten simulated scans.

For each scene: `scanforge simulate MESH --size S --seed N [...]`, then `scanforge scan` on the
capture (the session fits the box from the first frames, tracks coverage, opens the gate,
meshes). From the scan report and the simulator's ground_truth.ply it measures:

  fitted box        the box the session fitted (metres, box frame: x, y centred, z up from the
                    bottom face)
  side/top slack    the smallest distance from the truth to the box's side and top faces
                    (positive = the truth is inside the box)
  bottom vs truth   the lowest truth vertex's height above the box's bottom face (negative =
                    the face is that far above the table)
  measured object   the reconstructed object's box (object_measured) against the truth's
                    extent in the box frame: the worst face, and which
  gate              the frame index at which the finish gate opened

  /usr/bin/python3 bench/session/boxfit.py --build build [--work DIR] [--out RESULTS.md]

Writes a Markdown table (default bench/session/RESULTS.md) and prints it. About 2-4 minutes on
the 2-core machine. Needs ../shared/data/meshes for the bunny and Fertility (Spot ships in data/).
"""
import argparse
import datetime
import json
import os
import shutil
import subprocess
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.abspath(os.path.join(HERE, "..", ".."))
SHARED = os.path.join(REPO, "..", "shared", "data", "meshes")

# (label, mesh, size m, seed, extra simulate flags)
SCENES = [
    ("spot 0.2 m, seed 1 (quickstart)", os.path.join(REPO, "data", "spot.obj"), 0.2, 1, []),
    ("spot 0.1 m, seed 2", os.path.join(REPO, "data", "spot.obj"), 0.1, 2, []),
    ("spot 0.5 m, seed 3", os.path.join(REPO, "data", "spot.obj"), 0.5, 3, []),
    ("bunny 0.25 m, seed 4", os.path.join(SHARED, "bunny.off"), 0.25, 4, []),
    ("bunny 0.15 m, seed 5, pitch 45", os.path.join(SHARED, "bunny.off"), 0.15, 5, ["--pitch", "45"]),
    ("fertility 0.3 m, seed 6", os.path.join(SHARED, "fertility.off"), 0.3, 6, []),
    ("fertility 0.12 m, seed 7, pitch 15", os.path.join(SHARED, "fertility.off"), 0.12, 7, ["--pitch", "15"]),
    ("raw open bunny 0.35 m, seed 8", os.path.join(SHARED, "stanford-bunny-raw-open.obj"), 0.35, 8, []),
    ("spot 0.3 m, seed 9, pitches 20 and 45", os.path.join(REPO, "data", "spot.obj"), 0.3, 9, ["--pitch", "20,45"]),
    ("bunny 0.4 m, seed 10, pose noise 1", os.path.join(SHARED, "bunny.off"), 0.4, 10, ["--pose-noise", "1"]),
]


def read_ply_vertices(path):
    """Vertex positions of a binary little-endian PLY (what `simulate` writes)."""
    with open(path, "rb") as f:
        n, props = 0, 0
        element = None
        while True:
            line = f.readline().decode("ascii").strip()
            if line.startswith("element"):
                element = line.split()[1]
                if element == "vertex":
                    n = int(line.split()[2])
            elif line.startswith("property") and element == "vertex":
                if line.split()[1] != "float":
                    sys.exit(f"{path}: expected float vertex properties, found: {line}")
                props += 1
            elif line == "end_header":
                break
        data = np.frombuffer(f.read(4 * props * n), dtype="<f4").reshape(n, props)
    return data[:, :3].astype(np.float64)


def to_box(T_world_box, pts):
    T = np.array(T_world_box, float)
    R, t = T[:3, :3], T[:3, 3]
    return (pts - t) @ R  # R^T (p - t), row by row


def measure(scan, truth_world):
    box = scan["box"]
    s = np.array(box["size_m"], float)
    p = to_box(box["T_world_box"], truth_world)
    lo, hi = p.min(0), p.max(0)
    slack_sides = [lo[0] + s[0] / 2, s[0] / 2 - hi[0], lo[1] + s[1] / 2, s[1] / 2 - hi[1]]
    slack_top = s[2] - hi[2]
    out = {"box": s, "slack": min(slack_sides + [slack_top]), "bottom": lo[2]}
    m = scan.get("object_measured")
    if m:
        ms = np.array(m["size_m"], float)
        pm = to_box(m["T_world_box"], truth_world)
        mlo, mhi = pm.min(0), pm.max(0)
        faces = {"-x": -ms[0] / 2 - mlo[0], "+x": mhi[0] - ms[0] / 2, "-y": -ms[1] / 2 - mlo[1],
                 "+y": mhi[1] - ms[1] / 2, "top": mhi[2] - ms[2]}
        # positive = the truth reaches past the measured object's face (the mesh sits inside)
        worst = max(faces, key=lambda k: abs(faces[k]))
        out["measured"] = (faces[worst], worst)
    g = scan.get("gate", {})
    out["gate"] = g.get("opened_at_frame_index")
    return out


def run(cmd, log):
    log.write("$ " + " ".join(cmd) + "\n")
    p = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    log.write(p.stdout)
    return p


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--build", required=True, help="build folder holding the scanforge CLI")
    ap.add_argument("--work", default="/tmp/scanforge-boxfit")
    ap.add_argument("--out", default=os.path.join(HERE, "RESULTS.md"))
    a = ap.parse_args()
    cli = os.path.join(os.path.abspath(a.build), "scanforge")
    if not os.access(cli, os.X_OK):
        sys.exit(f"boxfit.py: no CLI at {cli}")
    os.makedirs(a.work, exist_ok=True)
    log = open(os.path.join(a.work, "commands.log"), "w")
    rows, commands = [], []
    for label, mesh, size, seed, extra in SCENES:
        if not os.path.exists(mesh):
            rows.append((label, None, f"skipped: {mesh} not found"))
            continue
        cap = os.path.join(a.work, f"cap-{seed}")
        shutil.rmtree(cap, ignore_errors=True)
        sim = [cli, "simulate", mesh, "-o", cap, "--size", str(size), "--seed", str(seed), "-q"] + extra
        p = run(sim, log)
        if p.returncode != 0:
            rows.append((label, None, f"simulate failed ({p.returncode})"))
            continue
        out = os.path.join(a.work, f"mesh-{seed}.stl")
        scan = [cli, "scan", cap, "-o", out, "-q"]
        p = run(scan, log)
        commands += [" ".join(sim[1:]), " ".join(scan[1:])]
        rep = os.path.splitext(out)[0] + ".scan.json"
        if p.returncode != 0 or not os.path.exists(rep):
            rows.append((label, None, f"scan failed ({p.returncode}): {p.stdout.strip().splitlines()[-1:]}"))
            continue
        chk = run([cli, "check", out], log)
        r = measure(json.load(open(rep)), read_ply_vertices(os.path.join(cap, "ground_truth.ply")))
        r["check"] = "printable" if chk.returncode == 0 else "NOT printable"
        r["frames"] = json.load(open(os.path.join(cap, "scanforge_sim.json")))["frames"]
        rows.append((label, r, None))
        print(f"{label}: box {' x '.join(f'{x:.3f}' for x in r['box'])}, slack {1e3 * r['slack']:.1f} mm, "
              f"bottom {1e3 * r['bottom']:.1f} mm, gate at {r['gate']}", flush=True)

    date = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    commit = subprocess.run(["git", "-C", REPO, "rev-parse", "--short", "HEAD"], capture_output=True,
                            text=True).stdout.strip()
    L = ["# Scan session: box fit and gate on simulated scans", "",
         f"Written by `bench/session/boxfit.py` on {date}, commit {commit}. Default measured iPhone noise, "
         "150 frames, one turn unless stated; the box frame has x and y centred and z up from the bottom face.", "",
         "| scene | fitted box (m) | min side/top slack | bottom face vs truth | measured object, worst face | "
         "gate opened at frame | mesh |", "|---|---|---|---|---|---|---|"]
    for label, r, why in rows:
        if r is None:
            L.append(f"| {label} | {why} | | | | | |")
            continue
        meas = "-" if "measured" not in r else f"{1e3 * r['measured'][0]:.1f} mm ({r['measured'][1]})"
        if "measured" in r and r["measured"][0] < -0.02:
            meas += ": the mesh reaches past the object"
        L.append(f"| {label} | {' x '.join(f'{x:.3f}' for x in r['box'])} | {1e3 * r['slack']:.1f} mm | "
                 f"{1e3 * r['bottom']:.1f} mm | {meas} | {r['gate']} of {r['frames']} | {r['check']} |")
    L += ["", "Slack: the smallest distance from the truth to a side or the top face of the fitted box "
          "(positive = inside). Bottom: the lowest truth vertex above the box's bottom face (negative = "
          "the face is that far above the table). Measured object: how far the truth reaches past the "
          "reconstructed object's box on its worst face (positive = the mesh sits inside the truth).", "",
          "Commands (each scene):", "", "```"] + [f"scanforge {c}" for c in commands] + ["```", ""]
    text = "\n".join(L)
    with open(a.out + ".tmp", "w") as fh:
        fh.write(text)
    os.replace(a.out + ".tmp", a.out)
    print(text)


if __name__ == "__main__":
    main()
