#!/usr/bin/python3
"""ScanForge vs Open3D / VTK / scikit-image on the CPU, side by side in one run (issue 6,
item 1). Called by bench/cpu/run.sh (which installs the packages and builds ScanForge);
writes bench/cpu/RESULTS.md and prints the same tables.

Every measured thing runs in its own process under /usr/bin/time -v so that each gets its own
peak memory (maximum resident set size). Only ratios measured within this one run mean
anything: the machines are shared and figures move by up to 4x between runs.
"""
import argparse
import datetime
import json
import os
import re
import shlex
import statistics
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(os.path.dirname(HERE))
PY = "/usr/bin/python3"
COMMANDS = []  # every command run, for RESULTS.md


def log(msg):
    print(msg, flush=True)


def run(cmd, cwd=None, check=True, record=True):
    """Runs cmd under /usr/bin/time -v. Returns dict(rc, out, wall_s, rss_mb)."""
    if record:
        COMMANDS.append(" ".join(shlex.quote(c) for c in cmd))
    full = ["/usr/bin/time", "-v"] + cmd
    t0 = time.perf_counter()
    p = subprocess.run(full, cwd=cwd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    m = re.search(r"Maximum resident set size \(kbytes\): (\d+)", p.stderr)
    rss = int(m.group(1)) / 1024.0 if m else float("nan")
    err = p.stderr.split("\tCommand being timed:")[0]
    err = "\n".join(l for l in err.splitlines() if not l.startswith("Command exited with non-zero status")
                    and not l.startswith("Command terminated by signal"))
    if check and p.returncode != 0:
        sys.stderr.write(p.stdout + p.stderr)
        raise SystemExit(f"command failed ({p.returncode}): {' '.join(cmd)}")
    return {"rc": p.returncode, "out": p.stdout, "err": err, "wall_s": wall, "rss_mb": rss}


def med(xs):
    return statistics.median(xs) if xs else float("nan")


def machine_info():
    info = {}
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
        for line in out.splitlines():
            k, _, v = line.partition(":")
            if k.strip() in ("Model name", "CPU(s)", "Thread(s) per core", "Core(s) per socket", "Socket(s)",
                             "L3 cache", "Hypervisor vendor", "CPU max MHz"):
                info[k.strip()] = v.strip()
    except OSError:
        pass
    with open("/proc/meminfo") as fh:
        for line in fh:
            if line.startswith("MemTotal:"):
                info["MemTotal"] = f"{int(line.split()[1]) / 2**20:.1f} GiB"
    info["kernel"] = os.uname().release
    try:
        info["os"] = open("/etc/debian_version").read().strip()
    except OSError:
        pass
    return info


def pkg_versions():
    names = ["python3-open3d", "libopen3d0.16", "python3-vtk9", "python3-skimage", "python3-numpy", "libtbb12",
             "g++-12"]
    out = {}
    for n in names:
        p = subprocess.run(["dpkg-query", "-W", "-f=${Version}", n], capture_output=True, text=True)
        if p.returncode == 0 and p.stdout:
            out[n] = p.stdout
    return out


def loadavg():
    return open("/proc/loadavg").read().split()[:3]


# ---------------------------------------------------------------------------------------------
# Cases

def wants(args, key):
    return not args.only or key in args.only.split(",")


def cases(args, sim_dir):
    data = args.data
    sim_json = json.load(open(os.path.join(sim_dir, "scanforge_sim.json"))) if sim_dir else {"suggested_box": None}
    c = [
        {"key": "object", "label": "simulated bunny, 30 cm, 150 frames 256x192, 2 mm voxels",
         "capture": sim_dir, "voxel": 0.002, "box": sim_json["suggested_box"], "mask_variants": True,
         "save_volume": True, "o3d_repeats": args.o3d_repeats_small, "sf_runs": args.sf_runs,
         "scale": "object",
         "skip": {"scalable": "not run on the raw frames: the simulated table extends far outside the box "
                  "and ScalableTSDFVolume allocates all of it at 2 mm (a development run on this machine took "
                  "almost 10 minutes); see Scalable +mask"}},
        {"key": "7scenes-2cm", "label": "7scenes-200, 200 frames 640x480, 2 cm voxels",
         "capture": os.path.join(data, "captures/7scenes-200"), "voxel": 0.02, "box": None,
         "save_volume": True, "o3d_repeats": args.o3d_repeats_small, "sf_runs": args.sf_runs, "scale": "room"},
        {"key": "7scenes-1cm", "label": "7scenes-200, 200 frames 640x480, 1 cm voxels",
         "capture": os.path.join(data, "captures/7scenes-200"), "voxel": 0.01, "box": None,
         "save_volume": False, "o3d_repeats": 1, "sf_runs": args.sf_runs, "scale": "room"},
        {"key": "stray-2cm", "label": "stray-room-942, 942 listed frames 256x192, 2 cm voxels",
         "capture": os.path.join(data, "captures/stray-room-942"), "voxel": 0.02, "box": None,
         "save_volume": False, "o3d_repeats": 1, "sf_runs": args.sf_runs, "scale": "room"},
    ]
    # Captures the benchmark has not seen (--capture, repeatable): a room scan at --capture-voxel
    # with ScanForge's observed bounds, or an object scan inside --capture-box; integrated and
    # extracted side by side like the cases above, ranked against the same targets.
    for path in args.capture or []:
        path = os.path.abspath(path)
        v = args.capture_voxel
        name = os.path.basename(path.rstrip("/"))
        c.append({"key": f"capture-{name}-{v:g}", "label": f"{name} (--capture {path}), {v * 100:g} cm voxels"
                  + (f", box {args.capture_box}" if args.capture_box else ""),
                  "capture": path, "voxel": v, "box": args.capture_box, "save_volume": True,
                  "mask_variants": bool(args.capture_box), "o3d_repeats": 1, "sf_runs": args.sf_runs,
                  "scale": "object" if args.capture_box else "room"})
    return [x for x in c if wants(args, x["key"]) or (x["key"].startswith("capture-") and wants(args, "capture"))]


# ScanForge with Open3D's algorithm: the truncation band only. Its defaults also update a
# free-space band in front of each depth and an occupied band behind it (4 truncation distances
# each: a ray segment of 10 mu instead of 2 mu), which Open3D does not do.
SAME_AS_O3D = ["--front", "0", "--behind", "0"]


def sf_reconstruct(args, case, i, save_volume=None, extra=()):
    out_dir = os.path.join(args.work, "out")
    os.makedirs(out_dir, exist_ok=True)
    tag = "-band" if extra else ""
    stl = os.path.join(out_dir, f"sf-{case['key']}{tag}.stl")
    rep = os.path.join(out_dir, f"sf-{case['key']}{tag}-{i}.json")
    cmd = [args.cli, "reconstruct", case["capture"], "-o", stl, "--voxel", f"{case['voxel']:g}",
           "--trunc", f"{4 * case['voxel']:g}", "--min-depth", "0.1", "--max-depth", "5.0",
           "--report", rep, "--device", "cpu", "--threads", "0", "-q"] + args.sf_fusion_args + list(extra)
    if case["box"]:
        cmd += ["--box", case["box"]]
    if save_volume:
        cmd += ["--save-volume", save_volume]
    r = run(cmd, record=(i == 0 or save_volume is not None))
    r["report"] = json.load(open(rep))
    r["stl"] = stl
    return r


def integration_case(args, case, results):
    log(f"== integrate: {case['label']}")
    key = case["key"]
    sf = []
    for i in range(case["sf_runs"]):
        r = sf_reconstruct(args, case, i)
        st = r["report"]["stage_seconds"]
        log(f"   scanforge run {i + 1}: integrate_kernels {st['integrate_kernels']:.3f} s, "
            f"integrate loop {st['integrate']:.3f} s, peak {r['rss_mb']:.0f} MB")
        sf.append(r)
    same = []
    for i in range(case["sf_runs"]):
        r = sf_reconstruct(args, case, i, extra=SAME_AS_O3D)
        st = r["report"]["stage_seconds"]
        log(f"   scanforge {' '.join(SAME_AS_O3D)} run {i + 1}: integrate_kernels {st['integrate_kernels']:.3f} s, "
            f"peak {r['rss_mb']:.0f} MB")
        same.append(r)
    rep0 = sf[0]["report"]
    sf_report_path = os.path.join(args.work, "out", f"sf-{key}-0.json")
    chk = run([args.cli, "check", sf[0]["stl"], "--json"], check=False)
    try:
        check = json.loads(chk["out"])
    except ValueError:
        check = {"raw": chk["out"][-400:]}
    res = {"case": case, "sf_runs": [{"stage_seconds": r["report"]["stage_seconds"], "rss_mb": r["rss_mb"],
                                      "wall_s": r["wall_s"]} for r in sf],
           "sf_same_runs": [{"stage_seconds": r["report"]["stage_seconds"], "rss_mb": r["rss_mb"],
                             "wall_s": r["wall_s"]} for r in same],
           "sf_report": rep0, "sf_check": check, "o3d": {}}
    if case.get("save_volume"):
        vol = os.path.join(args.work, "vol", f"{key}.npy")
        os.makedirs(os.path.dirname(vol), exist_ok=True)
        sf_reconstruct(args, case, 99, save_volume=vol)
        res["volume_path"] = vol

    # Open3D: the same frames, settings and (for uniform / masks) ScanForge's box.
    methods = [("scalable", False), ("uniform", False), ("vbg8", False), ("vbg16", False)]
    if case.get("mask_variants"):
        methods += [("scalable", True), ("vbg8", True), ("vbg16", True)]
    for name, why in case.get("skip", {}).items():
        res["o3d"][name] = {"skipped": why}
        log(f"   open3d {name}: skipped: {why}")
    methods = [(m, k) for m, k in methods if (m + ("+mask" if k else "")) not in case.get("skip", {})]
    nx, ny, nz = rep0["volume"]["dims"]
    frames_read = rep0["frames"]["read"]
    for method, mask in methods:
        name = method + ("+mask" if mask else "")
        if method == "uniform":
            n = max(nx, ny, nz)
            est_bytes = n ** 3 * args.uniform_voxel_bytes
            est_updates = n ** 3 * frames_read
            if est_bytes > args.uniform_max_gb * 2**30 or est_updates > args.uniform_max_updates:
                why = (f"skipped: the cube {n}^3 would need about {est_bytes / 2**30:.1f} GiB "
                       f"and {est_updates / 1e9:.0f} G voxel updates ({frames_read} frames x {n}^3), "
                       f"over this run's limits ({args.uniform_max_gb:g} GiB, "
                       f"{args.uniform_max_updates / 1e9:.0f} G updates)")
                res["o3d"][name] = {"skipped": why}
                log(f"   open3d {name}: {why}")
                continue
        out_json = os.path.join(args.work, "out", f"o3d-{key}-{name}.json")
        cmd = [PY, os.path.join(HERE, "o3d_integrate.py"), "--capture", case["capture"], "--method", method,
               "--voxel", f"{case['voxel']:g}", "--trunc", f"{4 * case['voxel']:g}", "--min-depth", "0.1",
               "--max-depth", "5.0", "--sf-report", sf_report_path, "--repeats", str(case["o3d_repeats"]),
               "--expect-frames", str(frames_read), "--out", out_json]
        if mask:
            cmd.append("--mask-box")
        if args.o3d_mesh:
            cmd.append("--mesh")
        r = run(cmd, check=False)
        retried = None
        if r["rc"] != 0:  # Open3D 0.16 aborts now and then (seen once for VoxelBlockGrid): one retry, noted
            retried = f"first attempt failed (exit {r['rc']}): " + (r["err"].strip().splitlines() or [""])[-1][:160]
            log(f"   open3d {name}: {retried}; retrying once")
            r = run(cmd, check=False, record=False)
        if r["rc"] != 0:
            res["o3d"][name] = {"skipped": f"failed twice (exit {r['rc']}): " + (r["err"].strip().splitlines() or [""])[-1][:200]}
            log(f"   open3d {name}: {res['o3d'][name]['skipped']}")
            continue
        o = json.load(open(out_json))
        o["rss_mb"] = r["rss_mb"]
        if retried:
            o["retried"] = retried
        res["o3d"][name] = o
        log(f"   open3d {name}: integrate {o['integrate_s_median']:.3f} s (median of {len(o['runs'])}), "
            f"peak {r['rss_mb']:.0f} MB")
    results["integration"].append(res)


def extraction_case(args, key, label, vol, results):
    log(f"== extract / finish: {label}")
    side = json.load(open(os.path.splitext(vol)[0] + ".json"))
    out_dir = os.path.join(args.work, "out")
    res = {"key": key, "label": label, "volume": vol, "sidecar": side, "sf": [], "tools": {}}
    res["npy_bytes"] = os.path.getsize(vol)
    import numpy as np
    res["shape"] = list(np.load(vol, mmap_mode="r").shape)
    stl = os.path.join(out_dir, f"mesh-sf-{key}.stl")
    for i in range(args.mesh_runs):
        r = run([args.cli, "mesh", vol, "-o", stl, "--device", "cpu", "--threads", "0"], record=(i == 0))
        m = re.search(r"extract ([0-9.]+) write ([0-9.]+)", r["out"])
        t = re.search(r"mesh\s+(\d+) triangles", r["out"])
        res["sf"].append({"extract_s": float(m.group(1)), "write_s": float(m.group(2)), "wall_s": r["wall_s"],
                          "rss_mb": r["rss_mb"], "triangles": int(t.group(1))})
    # The same extraction warm, in one process (bench/cpu/extract_micro.cpp, built by run.sh):
    # like VTK's and scikit-image's in-process repeats, without process start-up, .npy
    # decoding and first-touch page faults; vertex normals off, as for STL and as VTK is run.
    micro = os.path.join(args.build, "extract_micro")
    if os.path.exists(micro):
        # --stages: after the timed runs, as many again timed stage by stage (plan: checks and the
        # policy-filled field; cells; finish: cleanup and statistics), to show where the time goes.
        r = run([micro, vol, "--repeats", str(args.micro_repeats), "--no-normals", "--threads", "0", "--stages"],
                check=False)
        m = re.search(r"(\d+) triangles; first ([0-9.]+) ms; min ([0-9.]+) ms median ([0-9.]+) ms", r["out"])
        st = re.search(r"stages \(median ms\): plan ([0-9.]+) cells ([0-9.]+) finish ([0-9.]+); (\d+) active", r["out"])
        if r["rc"] == 0 and m:
            res["sf_inproc"] = {"triangles": int(m.group(1)), "first_s": float(m.group(2)) / 1e3,
                                "min_s": float(m.group(3)) / 1e3, "median_s": float(m.group(4)) / 1e3,
                                "repeats": args.micro_repeats, "rss_mb": r["rss_mb"]}
            if st:
                res["sf_inproc"]["stages_ms"] = {"plan": float(st.group(1)), "cells": float(st.group(2)),
                                                 "finish": float(st.group(3)), "active_blocks": int(st.group(4))}
            log(f"   scanforge in-process: first {m.group(2)} ms, median {m.group(4)} ms")
        else:
            log(f"   scanforge in-process: failed ({r['rc']}): {(r['err'] or r['out']).strip()[-200:]}")
    # process start-up alone, to read the finish figure fairly
    r = run([args.cli, "--help"], record=False)
    res["sf_startup_s"] = r["wall_s"]
    chk = run([args.cli, "check", stl, "--json"], check=False)
    try:
        res["sf_check"] = json.loads(chk["out"])
    except ValueError:
        res["sf_check"] = {"raw": chk["out"][-400:]}
    res["sf_stl_bytes"] = os.path.getsize(stl)
    s = res["sf"]
    log(f"   scanforge mesh: extract {med([x['extract_s'] for x in s]):.3f} s, process "
        f"{med([x['wall_s'] for x in s]):.3f} s, peak {med([x['rss_mb'] for x in s]):.0f} MB")
    for tool in ("vtk", "skimage"):
        out_json = os.path.join(out_dir, f"ex-{tool}-{key}.json")
        r = run([PY, os.path.join(HERE, "py_extract.py"), "--tool", tool, "--volume", vol,
                 "--repeats", str(args.extract_repeats), "--finish-repeats", str(args.finish_repeats),
                 "--stl", os.path.join(out_dir, f"mesh-{tool}-{key}.stl"), "--out", out_json], check=False)
        if r["rc"] != 0:
            res["tools"][tool] = {"failed": (r["err"].strip().splitlines() or [""])[-1][:200]}
            log(f"   {tool}: failed: {res['tools'][tool]['failed']}")
            continue
        o = json.load(open(out_json))
        o["rss_mb"] = r["rss_mb"]
        o["process_wall_s"] = r["wall_s"]
        res["tools"][tool] = o
        log(f"   {tool}: extract {o['extract_s_median']:.3f} s, finish {o['finish_s_median']:.3f} s, "
            f"peak {r['rss_mb']:.0f} MB")
    results["extraction"].append(res)


# ---------------------------------------------------------------------------------------------
# Report

def ratio_col(values, lower_is_better=True):
    """Ratio of each value to the best in the group; None for missing."""
    vals = [v for v in values if v is not None and v == v and v > 0]
    if not vals:
        return [None] * len(values)
    best = min(vals) if lower_is_better else max(vals)
    return [None if (v is None or v != v or v <= 0) else v / best for v in values]


def fmt_s(v):
    if v is None or v != v:
        return "-"
    return f"{v * 1000:.1f} ms" if v < 1 else f"{v:.2f} s"


def fmt_r(v):
    return "-" if v is None else f"{v:.2f}x"


def table(headers, rows):
    out = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def mesh_bytes_in_memory(vertices, triangles):
    return 12 * vertices + 12 * triangles


def write_results(args, results, meta):
    L = []
    L.append("# CPU benchmark: ScanForge vs Open3D, VTK and scikit-image (issue 6)")
    L.append("")
    L.append(f"Written by `bench/cpu/run.sh` on {meta['date']} ({meta['duration_s'] / 60:.1f} min run). "
             "**Only ratios within this one run mean anything**: the machine is shared and absolute figures "
             "move by up to 4x between runs. Ratios are to the best (fastest / smallest) entry of the same "
             "group: 1.00x is the best, 2.00x takes twice as long.")
    L.append("")
    mi = meta["machine"]
    L.append(f"- Machine: {mi.get('Model name', '?')}, {mi.get('CPU(s)', '?')} CPUs "
             f"({mi.get('Thread(s) per core', '?')} thread(s) per core), {mi.get('MemTotal', '?')} RAM, "
             f"kernel {mi.get('kernel', '?')}, Debian {mi.get('os', '?')}"
             + (f", hypervisor {mi['Hypervisor vendor']}" if "Hypervisor vendor" in mi else ""))
    L.append(f"- Load average (1/5/15 min) at start {' / '.join(meta['load_start'])}, at end "
             f"{' / '.join(meta['load_end'])} (other work shares this machine)")
    L.append(f"- ScanForge commit {meta['commit']}{' (with uncommitted changes)' if meta['dirty'] else ''}, "
             f"build `{meta['build']}` (Release, CUDA off), `--device cpu --threads 0` (all cores)")
    L.append("- Debian packages: " + ", ".join(f"{k} {v}" for k, v in meta["packages"].items()))
    if meta.get("vtk_smp"):
        L.append(f"- VTK SMP backend: {meta['vtk_smp']}; Open3D CPU kernels: OpenMP/TBB, all cores")
    L.append("")

    # ---- integration
    L.append("## Integration (same frames, voxel size, truncation = 4 voxels, depth range [0.1, 5.0] m)")
    L.append("")
    L.append("Timed: the integrate calls only, frames pre-decoded in memory. ScanForge's figure is the report's "
             "`stage_seconds.integrate_kernels` (median of the runs); its whole integrate loop (PNG decoding "
             "included) is shown for context, not ranked. ScanForge runs twice: with Open3D's algorithm "
             "(`--front 0 --behind 0`: only the truncation band around each depth is updated, as Open3D does; "
             "ranked against Open3D) and with its defaults, which also update a free-space band in front of "
             "each depth and an occupied band behind it (4 truncation distances each, a ray segment of 10 mu "
             "instead of 2 mu) so that solid objects come out solid. Open3D: median over in-process repeats of the whole "
             "sequence into a fresh volume; for VoxelBlockGrid the timed call is "
             "`compute_unique_block_coordinates` + `integrate`. `+mask`: Open3D given only the pixels whose "
             "measured point lies inside ScanForge's volume box (ScanForge discards the others itself), "
             "the fairest reading for the object scan whose table extends far outside the box. Peak memory = "
             "the process's maximum resident set (Open3D's includes the pre-loaded frames and Python, "
             "shown as 'loaded').")
    L.append("")
    summary = []
    for res in results["integration"]:
        c = res["case"]
        rep = res["sf_report"]
        nx, ny, nz = rep["volume"]["dims"]
        frames = rep["frames"]
        L.append(f"### {c['label']}")
        L.append("")
        L.append(f"ScanForge volume {nx} x {ny} x {nz} voxels ({rep['volume']['bytes'] / 2**20:.0f} MiB), "
                 f"frames read {frames['read']}, integrated {frames['integrated']}"
                 + (f", skipped at open: {rep['frames']['skipped']}" if rep["frames"].get("skipped") else "")
                 + (f"; box `{c['box']}` (simulator's suggested_box)" if c["box"] else
                    "; box = ScanForge's robust observed bounds"))
        L.append("")
        rows = []
        names, times, fps, mems = [], [], [], []
        extra = {}
        own = {}
        for key_runs, label in (("sf_same_runs", f"ScanForge, Open3D's band only (`{' '.join(SAME_AS_O3D)}`)"),
                                ("sf_runs", "ScanForge defaults (+ free-space and occupied bands)")):
            runs = res.get(key_runs, [])
            if not runs:
                continue
            sfk = [r["stage_seconds"]["integrate_kernels"] for r in runs]
            sfl = [r["stage_seconds"]["integrate"] for r in runs]
            names.append(f"{label} (median of {len(sfk)})")
            times.append(med(sfk))
            mems.append(med([r["rss_mb"] for r in runs]))
            extra[names[-1]] = f"loop incl. decoding {fmt_s(med(sfl))}; runs " + ", ".join(f"{x:.3f}" for x in sfk) + " s"
            own[names[-1]] = None
        n_sf = len(names)
        skipped = []
        for name, o in res["o3d"].items():
            label = f"Open3D {'Scalable' if name.startswith('scalable') else 'Uniform' if name.startswith('uniform') else 'VoxelBlockGrid ' + name[3:5].rstrip('+') + '^3'}" + (" +mask" if "+mask" in name else "")
            if "skipped" in o:
                skipped.append(f"{label}: {o['skipped']}")
                continue
            names.append(label)
            times.append(o["integrate_s_median"])
            mems.append(o["rss_mb"])
            own[label] = o["rss_after_integrate_mb"] - o["rss_after_load_mb"]
            bits = [f"runs " + ", ".join(f"{r['integrate_s']:.3f}" for r in o["runs"]) + " s",
                    f"loaded {o['rss_after_load_mb']:.0f} MB"]
            if "mesh_triangles" in o:
                bits.append(f"{o['mesh_triangles']:,} triangles")
            if "blocks" in o:
                bits.append(f"{o['blocks']:,} blocks")
            if "uniform_resolution" in o:
                bits.append(f"cube {o['uniform_resolution']}^3")
            if o.get("retried"):
                bits.append(o["retried"] + ", the retry succeeded")
            if o["frames"] != frames["read"]:
                bits.append(f"**{o['frames']} frames**")
            extra[label] = "; ".join(bits)
        rt = ratio_col(times)
        rm = ratio_col(mems)
        nfr = frames["read"]
        for n, t, r1, m, r2 in zip(names, times, rt, mems, rm):
            inc = own.get(n)
            rows.append([n, fmt_s(t), f"{nfr / t:.0f}" if t else "-", fmt_r(r1), f"{m:.0f} MB", fmt_r(r2),
                         "-" if inc is None else f"{inc:.0f} MB", extra.get(n, "")])
        L.append(table(["integrator", "integrate", "frames/s", "time ratio", "peak memory (process)",
                        "memory ratio", "of which integrating", "notes"], rows))
        L.append("")
        for s in skipped:
            L.append(f"- {s}")
        o3d_times = [(n, t) for n, t in zip(names[n_sf:], times[n_sf:])]
        raw = [(n, t) for n, t in o3d_times if "+mask" not in n]
        if raw and times[0] > 0:
            bn, bt = min(raw, key=lambda x: x[1])
            line = (f"- Same algorithm and settings as Open3D (truncation band only): ScanForge throughput = "
                    f"**{bt / times[0]:.2f}x** the fastest Open3D integrator on the same frames ({bn}, {fmt_s(bt)})")
            masked = [(n, t) for n, t in o3d_times if "+mask" in n]
            if masked:
                mn, mt = min(masked, key=lambda x: x[1])
                line += f"; **{mt / times[0]:.2f}x** the fastest box-masked one ({mn}, {fmt_s(mt)})"
            target = 3.0 if c["scale"] == "object" else 2.0
            best_any = min(t for _, t in o3d_times)
            line += (f". Target (issue 6): {target:g}x -> "
                     f"{'met' if best_any / times[0] >= target else 'NOT met'}"
                     + (" (against the masked figure)" if masked else "") + ".")
            if n_sf > 1 and times[1] > 0:
                line += (f" With its default bands (a ray segment five times as long, for the watertight "
                         f"interior: docs/ACCURACY.md) ScanForge does more work per frame and runs at "
                         f"**{best_any / times[1]:.2f}x** the fastest Open3D figure.")
            L.append(line)
            summary.append((c["label"], bt / times[0], best_any / times[0], target))
        chk = res["sf_check"]
        L.append(f"- ScanForge mesh: {rep['mesh']['triangles']:,} triangles, `scanforge check`: "
                 f"{'PRINTABLE' if chk.get('printable') else 'NOT PRINTABLE'}"
                 f" ({chk.get('components', '?')} component(s), {chk.get('boundary_edges', '?')} boundary edges, "
                 f"{chk.get('nonmanifold_edges', '?')} non-manifold edges)")
        st = {k: med([r["stage_seconds"][k] for r in res["sf_runs"]]) for k in res["sf_runs"][0]["stage_seconds"]}
        L.append("- ScanForge stage seconds (medians): " + ", ".join(f"{k} {v:.3f}" for k, v in st.items())
                 + f"; whole process {med([r['wall_s'] for r in res['sf_runs']]):.3f} s")
        budget = rep["volume"]["bytes"] + 3 * (84 + 50 * rep["mesh"]["triangles"]) + 64 * 2**20
        budget_mem = rep["volume"]["bytes"] + 3 * mesh_bytes_in_memory(rep["mesh"]["vertices"],
                                                                       rep["mesh"]["triangles"]) + 64 * 2**20
        pk = med([r["rss_mb"] for r in res["sf_runs"]]) * 2**20
        L.append(f"- ScanForge peak memory {pk / 2**20:.0f} MB vs the issue's budget volume + 3 x mesh + 64 MB = "
                 f"{budget / 2**20:.0f} MB taking the mesh as its STL bytes (50 B/triangle), "
                 f"{budget_mem / 2**20:.0f} MB taking it as the indexed mesh in memory (12 B/vertex + 12 B/triangle): "
                 f"{'within' if pk <= budget else 'OVER'} / {'within' if pk <= budget_mem else 'OVER'}")
        L.append("")

    # ---- extraction
    L.append("## Extraction (the same saved ScanForge TSDF volume)")
    L.append("")
    L.append("Timed: ScanForge `scanforge mesh V.npy -o out.stl` printed extract seconds (its extraction "
             "includes the watertight closure against unobserved space, the component filter and the checks); "
             "vtkFlyingEdges3D `Update()` on a vtkImageData of the tsdf channel (contour 0; normals, gradients "
             "and scalars off); `skimage.measure.marching_cubes(tsdf, level=0)` (the call only). Medians of "
             f"{args.mesh_runs} ScanForge processes / {args.extract_repeats} in-process repeats. VTK and "
             "scikit-image extract the raw zero level set (unobserved voxels hold tsdf = 1): their meshes are "
             "open where the scan is, so triangle counts differ.")
    L.append("")
    fin_summary = []
    for res in results["extraction"]:
        side = res["sidecar"]
        nz, ny, nx = res["shape"][:3]
        dims = [nx, ny, nz]
        L.append(f"### {res['label']}")
        L.append("")
        L.append(f"Volume `{os.path.basename(res['volume'])}`: {nx} x {ny} x {nz} voxels, {res['npy_bytes'] / 2**20:.0f} MiB "
                 f"on disk, voxel {side.get('voxel_size_m')} m")
        L.append("")
        s = res["sf"]
        names = ["ScanForge", "vtkFlyingEdges3D", "skimage marching_cubes"]
        ex = [med([x["extract_s"] for x in s])]
        tri = [s[0]["triangles"]]
        mem = [med([x["rss_mb"] for x in s])]
        notes = ["runs " + ", ".join(f"{x['extract_s']:.3f}" for x in s) + " s"]
        fin = [med([x["wall_s"] for x in s])]
        fin_notes = [f"whole process (start-up ~{res['sf_startup_s'] * 1000:.0f} ms, npy read, extract "
                     f"{fmt_s(ex[0])}, write {fmt_s(med([x['write_s'] for x in s]))})"]
        for tool in ("vtk", "skimage"):
            o = res["tools"].get(tool, {})
            if "failed" in o or not o:
                ex.append(None); tri.append(None); mem.append(None); fin.append(None)
                notes.append("failed: " + o.get("failed", "")); fin_notes.append("")
                continue
            ex.append(o["extract_s_median"])
            tri.append(o["triangles"])
            mem.append(o["rss_mb"])
            notes.append(f"{o['version']}, {o['smp_backend']}, {o['threads']} thread(s); runs "
                         + ", ".join(f"{x:.3f}" for x in o["extract_s"]) + " s")
            fin.append(o["finish_s_median"])
            fin_notes.append(f"in-process np.load -> STL closed (imports {o['import_s']:.2f} s excluded); runs "
                             + ", ".join(f"{x:.3f}" for x in o["finish_s"]) + " s")
        fin_names = list(names)
        ip = res.get("sf_inproc")
        if ip:
            names = names + ["ScanForge in-process"]
            ex.append(ip["median_s"])
            tri.append(ip["triangles"])
            mem.append(ip["rss_mb"])
            sm = ip.get("stages_ms")
            notes.append(f"bench/cpu/extract_micro: median of {ip['repeats']} warm runs in one process "
                         f"(min {fmt_s(ip['min_s'])}, first {fmt_s(ip['first_s'])}); vertex normals off"
                         + (f"; stages, medians of as many more runs: plan {sm['plan']:.1f} ms (policy-filled field), "
                            f"cells {sm['cells']:.1f} ms ({sm['active_blocks']:,} active 8^3 cell blocks), "
                            f"finish {sm['finish']:.1f} ms (component cleanup, statistics)" if sm else ""))
        rows = []
        for n, e, r1, t, m, r2, no in zip(names, ex, ratio_col(ex), tri, mem, ratio_col(mem), notes):
            rows.append([n, fmt_s(e), fmt_r(r1), "-" if t is None else f"{t:,}", "-" if m is None else f"{m:.0f} MB",
                         fmt_r(r2), no])
        L.append(table(["extractor", "extract", "time ratio", "triangles", "peak memory (process)", "memory ratio",
                        "notes"], rows))
        L.append("")
        if ex[1]:
            L.append(f"- ScanForge extraction vs vtkFlyingEdges3D, one cold run per process (CLI figure vs VTK's "
                     f"median): {ex[1] / ex[0]:.2f}x VTK's speed")
            vt = res["tools"]["vtk"]
            if ip:
                L.append(f"- Like for like, warm in one process: ScanForge median {fmt_s(ip['median_s'])} vs "
                         f"vtkFlyingEdges3D median {fmt_s(vt['extract_s_median'])} = **{vt['extract_s_median'] / ip['median_s']:.2f}x** "
                         f"VTK's speed; first run in the process: ScanForge {fmt_s(ip['first_s'])} vs VTK "
                         f"{fmt_s(vt['extract_s'][0])} (target: at least 1x -> "
                         f"{'met' if ip['median_s'] <= vt['extract_s_median'] else 'NOT met'})")
        chk = res["sf_check"]
        L.append(f"- `scanforge check` on ScanForge's STL: {'PRINTABLE' if chk.get('printable') else 'NOT PRINTABLE'}"
                 f" ({chk.get('components', '?')} component(s), {chk.get('boundary_edges', '?')} boundary edges)")
        L.append("")
        L.append(f"Finish step (volume file to STL on disk), {res['label']}:")
        L.append("")
        rows = []
        for n, f, r1, no in zip(fin_names, fin, ratio_col(fin), fin_notes):
            rows.append([n, fmt_s(f), fmt_r(r1), no])
        L.append(table(["tool", "finish", "time ratio", "what is timed"], rows))
        L.append("")
        vox = 1
        for d in (dims or []):
            vox *= int(d)
        fin_summary.append((res["label"], fin[0], ex[0] + med([x["write_s"] for x in s]), vox))
        L.append(f"- ScanForge finish: whole process {fmt_s(fin[0])}, in-process extract + write "
                 f"{fmt_s(ex[0] + med([x['write_s'] for x in s]))} (issue target for a 156^3 object volume: "
                 "at most 150 ms)")
        L.append("")

    # ---- perf guard reference
    if results.get("perf_reference"):
        pr = results["perf_reference"]
        L.append("## Regression-guard reference (scripts/perf_guard.sh)")
        L.append("")
        L.append(f"`scripts/perf_guard.sh --record` in this run ({pr['runs']} runs of `scanforge reconstruct` on "
                 f"the fixed simulated capture: data/spot.obj, simulate `{pr['setup']['simulate']}`, reconstruct "
                 f"`{pr['setup']['reconstruct']}` with the suggested box, volume {pr['setup']['volume_dims']}, "
                 f"{pr['setup']['triangles']:,} triangles), kept in `bench/cpu/perf_reference.json`. "
                 "`scripts/perf_guard.sh` compares a new run with these and flags a stage only when its median "
                 "is over 1.5x the reference and its fastest run is slower than the slowest reference run.")
        L.append("")
        rows = []
        for k, v in pr["stages"].items():
            u = "MB" if k == "peak_rss_mb" else "s"
            rows.append([k, f"{v['median']:.4f} {u}", f"{v['min']:.4f} .. {v['max']:.4f}"])
        L.append(table(["stage", "median", "min .. max"], rows))
        L.append("")

    L.append("## Commands")
    L.append("")
    L.append("Every command this run executed (each measured one under `/usr/bin/time -v`; repeats of the "
             "same command listed once):")
    L.append("")
    L.append("```")
    seen = set()
    for c in COMMANDS:
        if c not in seen:
            L.append(c)
            seen.add(c)
    L.append("```")
    L.append("")
    text = "\n".join(L) + "\n"
    with open(args.results + ".tmp", "w") as fh:
        fh.write(text)
    os.replace(args.results + ".tmp", args.results)
    return text, summary, fin_summary


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--build", required=True)
    ap.add_argument("--work", required=True)
    ap.add_argument("--data", default=os.path.join(REPO, "..", "shared", "data"))
    ap.add_argument("--results", default=os.path.join(HERE, "RESULTS.md"))
    ap.add_argument("--only", help="comma-separated case keys (object,7scenes-2cm,7scenes-1cm,stray-2cm; "
                    "capture = every --capture)")
    ap.add_argument("--capture", action="append", metavar="DIR",
                    help="also benchmark this capture (any layout ScanForge reads; Open3D's side reads the "
                    "7-Scenes / 3DMatch, Redwood and Stray layouts); repeatable")
    ap.add_argument("--capture-voxel", type=float, default=0.02, help="voxel size for --capture (m)")
    ap.add_argument("--capture-box", help="volume box for --capture, as reconstruct --box (an object scan); "
                    "default: ScanForge's observed bounds (a room scan)")
    ap.add_argument("--sf-runs", type=int, default=3)
    ap.add_argument("--o3d-repeats-small", type=int, default=2)
    ap.add_argument("--o3d-mesh", action="store_true", default=True)
    ap.add_argument("--mesh-runs", type=int, default=5)
    ap.add_argument("--extract-repeats", type=int, default=5)
    ap.add_argument("--finish-repeats", type=int, default=3)
    ap.add_argument("--micro-repeats", type=int, default=15, help="warm in-process ScanForge extractions")
    ap.add_argument("--uniform-max-gb", type=float, default=8.0)
    ap.add_argument("--uniform-max-updates", type=float, default=10e9)
    ap.add_argument("--uniform-voxel-bytes", type=int, default=48,
                    help="legacy TSDFVoxel size (measured on 0.16: see README.md)")
    ap.add_argument("--no-extract", action="store_true")
    ap.add_argument("--perf-reference", help="perf_reference.json to include in RESULTS.md")
    a = ap.parse_args()
    a.cli = os.path.join(a.build, "scanforge")
    # Open3D fuses every frame once; ScanForge's default re-fuses with outlier rejection (a second
    # pass, src/refine) and then reports no integrate_kernels figure. Time the same single
    # fusion pass, when this CLI has the switch.
    helptext = subprocess.run([a.cli, "reconstruct", "--help"], capture_output=True, text=True).stdout
    a.sf_fusion_args = ["--no-reject-outliers"] if "--no-reject-outliers" in helptext else []
    a.data = os.path.abspath(a.data)
    os.makedirs(a.work, exist_ok=True)
    t_start = time.perf_counter()
    meta = {"date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
            "machine": machine_info(), "packages": pkg_versions(), "load_start": loadavg(), "build": a.build}
    meta["commit"] = subprocess.run(["git", "-C", REPO, "rev-parse", "--short", "HEAD"], capture_output=True,
                                    text=True).stdout.strip()
    # Uncommitted changes to anything but this benchmark's own outputs (run.sh records the
    # regression-guard reference before this script starts).
    meta["dirty"] = bool(subprocess.run(["git", "-C", REPO, "status", "--porcelain", "--untracked-files=no", "--",
                                         ".", ":!bench/cpu/RESULTS.md", ":!bench/cpu/perf_reference.json"],
                                        capture_output=True, text=True).stdout.strip())
    p = subprocess.run([PY, "-c", "from vtkmodules.vtkCommonCore import vtkSMPTools as s;"
                        "print(s.GetBackend(), s.GetEstimatedNumberOfThreads())"], capture_output=True, text=True)
    if p.returncode == 0:
        b, n = p.stdout.split()
        meta["vtk_smp"] = f"{b}, {n} threads"

    # The simulated 30 cm object (cached: the simulator is deterministic for a seed).
    sim = os.path.join(a.work, "sim-bunny-0.3m-150f-s1")
    if not wants(a, "object"):
        sim = None
    elif not os.path.exists(os.path.join(sim, "scanforge_sim.json")):
        subprocess.run(["rm", "-rf", sim], check=True)
        log("== simulating the 30 cm bunny (150 frames)")
        run([a.cli, "simulate", os.path.join(a.data, "meshes/bunny.off"), "-o", sim, "--size", "0.3",
             "--frames", "150", "--seed", "1", "-q"])
    else:
        COMMANDS.append(" ".join([a.cli, "simulate", os.path.join(a.data, "meshes/bunny.off"), "-o", sim,
                                  "--size", "0.3", "--frames", "150", "--seed", "1", "-q"]) + "   # cached")

    results = {"integration": [], "extraction": []}
    for case in cases(a, sim):
        integration_case(a, case, results)
    if not a.no_extract:
        for res in results["integration"]:
            if res.get("volume_path"):
                extraction_case(a, res["case"]["key"], res["case"]["label"], res["volume_path"], results)
    if a.perf_reference and os.path.exists(a.perf_reference):
        results["perf_reference"] = json.load(open(a.perf_reference))
    meta["load_end"] = loadavg()
    meta["duration_s"] = time.perf_counter() - t_start
    with open(os.path.join(a.work, "results.json"), "w") as fh:
        json.dump({"meta": meta, "results": results, "commands": COMMANDS}, fh, indent=2, default=str)
    text, summary, fin_summary = write_results(a, results, meta)
    print()
    print(text)
    log(f"wrote {a.results} ({meta['duration_s'] / 60:.1f} min)")


if __name__ == "__main__":
    main()
