#!/usr/bin/env python3
"""ScanForge accuracy benchmark: simulated iPhone LiDAR orbits with ground truth.

One command (run from the repository root, after building the CLI):

    /usr/bin/python3 bench/accuracy/run.py [--build build] [--quick]

For each object (bunny 15 cm, Spot 20 cm, Fertility 25 cm) it simulates a capture with the
measured noise model (`scanforge simulate`, the defaults), reconstructs it with the DEFAULT
settings (`scanforge reconstruct --box SUGGESTED_BOX --world-frame`), fuses the very same
capture with Open3D's TSDF (same voxel size and truncation, in the same run) and measures both
against the ground truth with `scanforge compare` (clip box: 3 mm above the table, so neither
the cut base nor the table contact is judged; completeness over the visible part of the truth).
It repeats that on a second capture of the same 150 frames spread over two turns at two
heights (`simulate --pitch 15,40`, as scanning apps guide users), the "two heights" section.
The full run adds a sweep of voxel size (1, 2, 4 mm) and frame count (30, 60, 150, 300) and
one row per lever (each option of `reconstruct` switched against the default).

Writes OUT/results.json and OUT/RESULTS.md (the section for BENCHMARKS.md). --quick runs the
three objects at the defaults and with two heights, plus Open3D, with fewer comparison samples (for checking).
Installs python3-open3d and python3-numpy (Debian's, apt-get) when they are missing; without
them (no root) the Open3D rows are marked "not run".
"""
import argparse
import datetime
import json
import os
import platform
import shutil
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SHARED = os.path.normpath(os.path.join(ROOT, "..", "shared", "data", "meshes"))

OBJECTS = [
    ("bunny", os.path.join(SHARED, "bunny.off"), 0.15),
    ("spot", os.path.join(ROOT, "data", "spot.obj"), 0.20),
    ("fertility", os.path.join(SHARED, "fertility.off"), 0.25),
]
TARGETS = {"mean_mm": 1.0, "p95_mm": 3.0, "completeness2": 0.95}
TWO_HEIGHTS = "15,40"  # degrees below horizontal of the two turns of the "two heights" section
SEED = 11  # not the seed of any test or of the quickstart: scans the defaults were not tuned on

# Levers: options of `reconstruct`, each run against the default (its measured effect).
LEVERS = [
    ("confidence weights 1,1,1 (none)", ["--confidence-weights", "1,1,1"]),
    ("confidence weights 0.05,0.3,1", ["--confidence-weights", "0.05,0.3,1"]),
    ("confidence weights 0,0.6,1 (low dropped)", ["--confidence-weights", "0,0.6,1"]),
    ("drop depth-edge pixels (--drop-edges 1)", ["--drop-edges", "1"]),
    ("outlier rejection off (--no-reject-outliers)", ["--no-reject-outliers"]),
    ("outlier rejection at 2 sigma", ["--outlier-sigmas", "2"]),
    ("rejection in the first pass too (--reject-first-pass, the default until 2026-12-20)", ["--reject-first-pass"]),
    ("occupied band off (--behind 0)", ["--behind", "0"]),
    ("occupied band 2 mu (--behind 2)", ["--behind", "2"]),
    ("free-space band off (--front 0)", ["--front", "0"]),
    ("carve after 1 frame (--carve-frames 1)", ["--carve-frames", "1"]),
    ("truncation 3 voxels (--trunc 0.006)", ["--trunc", "0.006"]),
    ("truncation 6 voxels (--trunc 0.012)", ["--trunc", "0.012"]),
    ("pose refinement on (--refine-poses)", ["--refine-poses"]),
    ("plain TSDF (--no-reject-outliers --behind 0 --front 0 --carve-frames 1)",
     ["--no-reject-outliers", "--behind", "0", "--front", "0", "--carve-frames", "1"]),
]


def run(cmd, log):
    t0 = time.time()
    p = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    with open(log, "a") as f:
        f.write("$ " + " ".join(cmd) + "\n" + p.stdout + "\n")
    if p.returncode != 0:
        raise RuntimeError(f"command failed ({p.returncode}): {' '.join(cmd)}\n{p.stdout[-2000:]}")
    return p.stdout, time.time() - t0


class Bench:
    def __init__(self, args):
        self.cli = os.path.join(ROOT, args.build, "scanforge")
        if not os.path.exists(self.cli):
            sys.exit(f"{self.cli}: not built (cmake + ninja scanforge first, or pass --build DIR)")
        self.out = os.path.abspath(args.out)
        os.makedirs(self.out, exist_ok=True)
        self.log = os.path.join(self.out, "commands.log")
        open(self.log, "w").close()
        self.samples = 60000 if args.quick else 200000
        self.captures = {}

    def capture(self, name, mesh, size, frames, pose_noise=0.0, pitch=""):
        key = (name, frames, pose_noise, pitch)
        if key in self.captures:
            return self.captures[key]
        d = os.path.join(self.out, f"cap-{name}-{frames}" + (f"-pose{pose_noise:g}" if pose_noise else "")
                         + (f"-pitch{pitch.replace(',', '-')}" if pitch else ""))
        if os.path.exists(d):
            shutil.rmtree(d)
        cmd = [self.cli, "simulate", mesh, "-o", d, "--size", str(size), "--frames", str(frames), "--seed", str(SEED)]
        if pose_noise:
            cmd += ["--pose-noise", str(pose_noise)]
        if pitch:
            cmd += ["--pitch", pitch]
        run(cmd, self.log)
        with open(os.path.join(d, "scanforge_sim.json")) as f:
            meta = json.load(f)
        self.captures[key] = (d, meta)
        return d, meta

    def compare(self, mesh, cap, meta):
        out, _ = run([self.cli, "compare", mesh, os.path.join(cap, "ground_truth.ply"), "--json",
                      "--samples", str(self.samples), "--clip-box", meta["compare_clip_box"],
                      "--visible-reference", os.path.join(cap, "ground_truth_visible.ply")], self.log)
        r = json.loads(out[out.index("{"):])
        return r

    def scanforge(self, cap, meta, tag, voxel=0.002, extra=()):
        mesh = os.path.join(self.out, f"rec-{tag}.ply")
        rep = os.path.join(self.out, f"rec-{tag}.json")
        cmd = [self.cli, "reconstruct", cap, "-o", mesh, "--box", meta["suggested_box"], "--world-frame",
               "--voxel", str(voxel), "--report", rep] + list(extra)
        _, secs = run(cmd, self.log)
        with open(rep) as f:
            report = json.load(f)
        return mesh, secs, report

    def topology(self, mesh):
        """'N component(s), genus G...' from `scanforge check` (the printability checker)."""
        p = subprocess.run([self.cli, "check", mesh], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        genus = [line.split("genus")[1].split(",")[0].strip() for line in p.stdout.splitlines() if "genus" in line]
        verdict = next((line.split()[-1] for line in p.stdout.splitlines() if line.startswith("verdict")), "?")
        return f"{len(genus)} component(s), genus {', '.join(genus)}, {verdict}"

    def open3d(self, cap, meta, tag, voxel=0.002, min_conf=1):
        try:
            import open3d_fuse
        except ImportError as e:
            return None, 0.0, str(e)
        mesh = os.path.join(self.out, f"o3d-{tag}.ply")
        t0 = time.time()
        open3d_fuse.fuse_stray(cap, mesh, voxel, 4 * voxel, [float(x) for x in meta["suggested_box"].split(",")],
                               min_conf)
        return mesh, time.time() - t0, ""


def summarise(r):
    m2r, r2m = r["mesh_to_reference"], r["reference_to_mesh"]
    obs = r.get("observed_mesh_to_reference") or m2r
    vis = r.get("visible_reference_to_mesh") or r2m
    comp = r.get("completeness_visible") or r["completeness"]
    return {
        "acc_mean_mm": m2r["mean_mm"], "acc_p95_mm": m2r["p95_mm"],
        "obs_mean_mm": obs["mean_mm"], "obs_p95_mm": obs["p95_mm"], "observed_share": obs["samples"] / max(1, m2r["samples"]),
        "comp_mean_mm": vis["mean_mm"], "comp_p95_mm": vis["p95_mm"],
        "mean_mm": 0.5 * (m2r["mean_mm"] + vis["mean_mm"]),
        "p95_mm": max(m2r["p95_mm"], vis["p95_mm"]),
        "signed_mm": m2r.get("signed_mean_mm", 0.0),
        "hausdorff_mm": r["hausdorff_mm"],
        "precision2": r["precision"]["2mm"], "completeness2": comp["2mm"], "completeness2_all": r["completeness"]["2mm"],
    }


def row_md(label, s, secs=None, extra=""):
    if s is None:
        return f"| {label} | not run | | | | | | | | | {extra} |"
    return (f"| {label} | {s['acc_mean_mm']:.2f} | {s['acc_p95_mm']:.2f} | {s['obs_mean_mm']:.2f} | "
            f"{s['obs_p95_mm']:.2f} | {s['comp_mean_mm']:.2f} | "
            f"{s['comp_p95_mm']:.2f} | {100 * s['precision2']:.1f} | {100 * s['completeness2']:.1f} | "
            f"{'' if secs is None else f'{secs:.1f}'} | {extra} |")


HEADER = ("| run | accuracy mean (mm) | accuracy p95 (mm) | observed accuracy mean (mm) | observed accuracy p95 (mm) "
          "| completeness mean (mm) | completeness p95 (mm) | precision @2mm (%) | completeness @2mm (%) | time (s) "
          "| notes |\n|---|---|---|---|---|---|---|---|---|---|---|")


def meets(s):
    return (s["mean_mm"] <= TARGETS["mean_mm"] and s["p95_mm"] <= TARGETS["p95_mm"]
            and s["completeness2"] >= TARGETS["completeness2"])


PEER_PACKAGES = ["python3-open3d", "python3-numpy"]  # Debian's; the Open3D rows need them


def ensure_peer_packages():
    """Installs Debian's Open3D and NumPy when this Python cannot import them (as
    bench/cpu/run.sh does; apt-get, root or sudo). Without them the Open3D rows say why."""
    probe = subprocess.run([sys.executable, "-c", "import numpy, open3d"], capture_output=True, text=True)
    if probe.returncode == 0 or not shutil.which("apt-get"):
        return
    sudo = [] if os.geteuid() == 0 else (["sudo"] if shutil.which("sudo") else None)
    if sudo is None:
        print(f"run.py: {' '.join(PEER_PACKAGES)} missing and no root to install them; Open3D rows will say so",
              flush=True)
        return
    print(f"run.py: installing {' '.join(PEER_PACKAGES)} (Debian)", flush=True)
    env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
    subprocess.run(sudo + ["apt-get", "update", "-qq"], env=env)
    subprocess.run(sudo + ["apt-get", "install", "-y", "-qq"] + PEER_PACKAGES, env=env)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--build", default="build", help="build directory holding the scanforge CLI")
    ap.add_argument("--out", default=os.path.join(ROOT, "out", "bench-accuracy"))
    ap.add_argument("--quick", action="store_true", help="defaults + Open3D only, fewer samples")
    ap.add_argument("--objects", default="bunny,spot,fertility")
    args = ap.parse_args()
    ensure_peer_packages()
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    b = Bench(args)
    wanted = args.objects.split(",")
    objs = [o for o in OBJECTS if o[0] in wanted]
    res = {"date_utc": datetime.datetime.utcnow().strftime("%Y-%m-%d %H:%M"), "machine": machine(),
           "quick": args.quick, "seed": SEED, "samples": b.samples, "rows": []}
    md = []

    def record(section, obj, label, s, secs, extra=""):
        res["rows"].append({"section": section, "object": obj, "run": label, "seconds": secs, **(s or {}),
                            "note": extra})
        md.append((section, obj, row_md(label, s, secs, extra)))
        print(f"[{section}] {obj}: {label}: " + (json.dumps({k: round(v, 3) for k, v in s.items()}) if s else extra),
              flush=True)
        save()  # after every row, so that an interrupted run still leaves its results

    def save():
        with open(os.path.join(b.out, "results.json"), "w") as f:
            json.dump(res, f, indent=1)
        with open(os.path.join(b.out, "RESULTS.md"), "w") as f:
            f.write(render(res, md))

    for name, path, size in objs:
        cap, meta = b.capture(name, path, size, 150)
        mesh, secs, rep = b.scanforge(cap, meta, f"{name}-default")
        s = summarise(b.compare(mesh, cap, meta))
        record("defaults", name, "ScanForge, defaults", s, secs, b.topology(mesh))
        variants = ((1, "Open3D, confidence >= medium"),) if args.quick else (
            (1, "Open3D, confidence >= medium"), (0, "Open3D, every pixel"))
        for conf, label in variants:
            om, osecs, err = b.open3d(cap, meta, f"{name}-c{conf}", min_conf=conf)
            record("defaults", name, label, summarise(b.compare(om, cap, meta)) if om else None, osecs, err)
        # The same 150 frames spread over two turns at two heights (simulate --pitch), as scanning
        # apps ask for: surfaces that one turn never sees (undersides, the insides of loops).
        hcap, hmeta = b.capture(name, path, size, 150, pitch=TWO_HEIGHTS)
        mesh, secs, _ = b.scanforge(hcap, hmeta, f"{name}-heights")
        record("two heights", name, f"ScanForge, defaults, --pitch {TWO_HEIGHTS}", summarise(b.compare(mesh, hcap, hmeta)),
               secs, b.topology(mesh))
        om, osecs, err = b.open3d(hcap, hmeta, f"{name}-heights")
        record("two heights", name, "Open3D, confidence >= medium",
               summarise(b.compare(om, hcap, hmeta)) if om else None, osecs, err)
        if args.quick:
            continue
        for voxel in (0.001, 0.004):
            mesh, secs, _ = b.scanforge(cap, meta, f"{name}-v{voxel}", voxel=voxel)
            record("voxel", name, f"ScanForge, voxel {voxel * 1e3:g} mm", summarise(b.compare(mesh, cap, meta)), secs)
            om, osecs, err = b.open3d(cap, meta, f"{name}-v{voxel}", voxel=voxel)
            record("voxel", name, f"Open3D, voxel {voxel * 1e3:g} mm", summarise(b.compare(om, cap, meta)) if om else None,
                   osecs, err)
        for frames in (30, 60, 300):
            fcap, fmeta = b.capture(name, path, size, frames)
            mesh, secs, _ = b.scanforge(fcap, fmeta, f"{name}-f{frames}")
            record("frames", name, f"ScanForge, {frames} frames", summarise(b.compare(mesh, fcap, fmeta)), secs)
            om, osecs, err = b.open3d(fcap, fmeta, f"{name}-f{frames}")
            record("frames", name, f"Open3D, {frames} frames", summarise(b.compare(om, fcap, fmeta)) if om else None,
                   osecs, err)
        for i, (label, flags) in enumerate(LEVERS):
            mesh, secs, _ = b.scanforge(cap, meta, f"{name}-lever{i}", extra=flags)
            record("levers", name, label, summarise(b.compare(mesh, cap, meta)), secs)
        # Pose error (the measured ARKit drift and jitter, simulate --pose-noise 1): off in the
        # default simulation, here to show what it costs and what pose refinement recovers.
        pcap, pmeta = b.capture(name, path, size, 150, pose_noise=1.0)
        for label, flags in (("ScanForge, defaults", []), ("ScanForge + --refine-poses", ["--refine-poses"])):
            mesh, secs, _ = b.scanforge(pcap, pmeta, f"{name}-pose-{len(flags)}", extra=flags)
            record("pose noise", name, label, summarise(b.compare(mesh, pcap, pmeta)), secs)
        om, osecs, err = b.open3d(pcap, pmeta, f"{name}-pose")
        record("pose noise", name, "Open3D, confidence >= medium", summarise(b.compare(om, pcap, pmeta)) if om else None,
               osecs, err)

    save()
    text = render(res, md)
    print(text)
    print(f"wrote {os.path.join(b.out, 'results.json')} and RESULTS.md")


def machine():
    cpu = platform.processor() or ""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} logical CPUs (shared), {platform.system()} {platform.release()}"


def targets_table(res, sec, title):
    """The target check of one section's rows (markdown lines)."""
    out = [f"\n### Targets {title}\n"]
    out.append("| object | accuracy mean <= 1 mm | completeness mean <= 1 mm | accuracy p95 <= 3 mm | observed accuracy "
               "p95 <= 3 mm | completeness p95 <= 3 mm | completeness @2mm >= 95 % | lower mean error than every "
               "Open3D run |\n|---|---|---|---|---|---|---|---|")
    for o in dict.fromkeys(r["object"] for r in res["rows"]):
        d = [r for r in res["rows"] if r["object"] == o and r["section"] == sec]
        sf = next((r for r in d if r["run"].startswith("ScanForge") and "mean_mm" in r), None)
        o3 = [r for r in d if r["run"].startswith("Open3D") and "mean_mm" in r]
        if not sf:
            continue
        def c(ok, v, fmt):
            return ("yes " if ok else "**no** ") + fmt.format(v)
        best = min(o3, key=lambda r: r["mean_mm"]) if o3 else None
        mean, p95, comp2 = TARGETS["mean_mm"], TARGETS["p95_mm"], TARGETS["completeness2"]
        cells = [c(sf["acc_mean_mm"] <= mean, sf["acc_mean_mm"], "({:.2f})"),
                 c(sf["comp_mean_mm"] <= mean, sf["comp_mean_mm"], "({:.2f})"),
                 c(sf["acc_p95_mm"] <= p95, sf["acc_p95_mm"], "({:.2f})"),
                 c(sf["obs_p95_mm"] <= p95, sf["obs_p95_mm"], "({:.2f})"),
                 c(sf["comp_p95_mm"] <= p95, sf["comp_p95_mm"], "({:.2f})"),
                 c(sf["completeness2"] >= comp2, 100 * sf["completeness2"], "({:.1f} %)"),
                 (("yes " if sf["mean_mm"] < best["mean_mm"] else "**no** ")
                  + f"(Open3D best {best['mean_mm']:.2f} vs {sf['mean_mm']:.2f}) " if best else "Open3D not run")]
        out.append(f"| {o} | " + " | ".join(cells) + " |")
    return out


def render(res, md):
    out = [f"## Accuracy (simulated iPhone LiDAR orbits with ground truth)\n",
           f"`/usr/bin/python3 bench/accuracy/run.py{' --quick' if res['quick'] else ''}`, {res['date_utc']} UTC, "
           f"{res['machine']}. Seed {res['seed']}, {res['samples']} comparison samples per surface. "
           "Each object is simulated with the measured noise model (the defaults of `scanforge simulate`, "
           "150 frames at 10 Hz, exact poses unless stated), reconstructed with the default settings at "
           "2 mm voxels, and fused by Open3D (ScalableTSDFVolume, same voxel and truncation, 4 voxels) "
           "from the same files. Accuracy: reconstruction -> truth; completeness: visible truth -> "
           "reconstruction; both counted 3 mm above the table. Targets: mean <= 1.0 mm, p95 <= 3 mm, "
           "completeness @2mm >= 95 %, lower error than Open3D.\n"]
    sections = []
    for sec, _, _ in md:
        if sec not in sections:
            sections.append(sec)
    for sec in sections:
        out.append(f"\n### {sec}\n")
        objs = []
        for s2, o, _ in md:
            if s2 == sec and o not in objs:
                objs.append(o)
        for o in objs:
            out.append(f"\n**{o}**\n\n" + HEADER)
            out += [r for s2, o2, r in md if s2 == sec and o2 == o]
    for sec, title in (("defaults", "at the defaults (one turn)"), ("two heights", f"with two heights (--pitch {TWO_HEIGHTS})")):
        if any(r["section"] == sec for r in res["rows"]):
            out += targets_table(res, sec, title)
    out.append("\nmean error for the Open3D comparison = average of the accuracy and completeness means. "
               "Observed accuracy counts only the reconstruction's samples whose nearest truth point was hit "
               "by some depth ray (`compare --visible-reference`); the rest faces surfaces no ray reached "
               "(an object's underside), closed by the unobserved-space policy.\n")
    return "\n".join(out) + "\n"


if __name__ == "__main__":
    main()
