#!/usr/bin/python3
"""Open3D side of the integration benchmark: one integrator per process (so /usr/bin/time -v
gives each its own peak memory), the same frames ScanForge integrates, all pre-loaded, and
only the integrate calls timed.

Integrators (Debian python3-open3d, CPU):
  scalable  legacy o3d.pipelines.integration.ScalableTSDFVolume (volume units of 16^3)
  uniform   legacy UniformTSDFVolume: a dense cube covering ScanForge's volume box, voxel
            centres on ScanForge's voxel centres (Open3D's volume is cubic: the side is the
            box's largest dimension)
  vbg8      tensor o3d.t.geometry.VoxelBlockGrid, attributes tsdf + weight (float32), 8^3 blocks
  vbg16     the same with Open3D's default 16^3 blocks
For VoxelBlockGrid the timed call is compute_unique_block_coordinates + integrate (both are
needed per frame; the first is the block-finding pass ScanForge also times).

Frame preparation (untimed): depth decoded as ScanForge does (frames.py), pixels outside
[min_depth, max_depth] zeroed; --mask-box also zeroes the pixels whose measured point lies
outside ScanForge's volume box (Open3D has no box; ScanForge discards such samples itself).
"""
import argparse
import json
import resource
import sys
import time

import numpy as np

sys.path.insert(0, __import__("os").path.dirname(__file__))
import frames as frames_mod  # noqa: E402


def max_rss_mb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def mask_outside_box(fr, box_min, box_max):
    d = fr["depth"]
    H, W = d.shape
    K = fr["K"]
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    z = d.astype(np.float64)
    x = (u - K[0, 2]) / K[0, 0] * z
    y = (v - K[1, 2]) / K[1, 1] * z
    T = fr["T_wc"]
    pw = np.stack([x, y, z], -1) @ T[:3, :3].T + T[:3, 3]
    inside = np.all((pw >= box_min) & (pw <= box_max), axis=-1)
    d = d.copy()
    d[~inside] = 0.0
    fr["depth"] = d


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--capture", required=True)
    ap.add_argument("--method", required=True, choices=["scalable", "uniform", "vbg8", "vbg16"])
    ap.add_argument("--voxel", type=float, required=True)
    ap.add_argument("--trunc", type=float, required=True)
    ap.add_argument("--min-depth", type=float, default=0.1)
    ap.add_argument("--max-depth", type=float, default=5.0)
    ap.add_argument("--sf-report", help="ScanForge --report JSON: volume box for uniform / --mask-box")
    ap.add_argument("--mask-box", action="store_true")
    ap.add_argument("--repeats", type=int, default=1, help="integrate the whole sequence this many times")
    ap.add_argument("--mesh", action="store_true", help="extract a mesh afterwards (untimed) to count triangles")
    ap.add_argument("--expect-frames", type=int, help="fail unless this many frames load (ScanForge's frames.read)")
    ap.add_argument("--out", required=True)
    a = ap.parse_args()

    import open3d as o3d

    t_load = time.perf_counter()
    frs, info = frames_mod.load(a.capture, a.min_depth, a.max_depth)
    if a.expect_frames is not None and len(frs) != a.expect_frames:
        sys.exit(f"frames.py loaded {len(frs)} frames, ScanForge read {a.expect_frames}: readers disagree")
    box = None
    if a.sf_report:
        rep = json.load(open(a.sf_report))
        vol = rep["volume"]
        org = np.array(vol["origin_m"], float)
        dims = np.array(vol["dims"], int)
        vs = float(vol["voxel_size_m"])
        box = (org - 0.5 * vs, org + (dims - 0.5) * vs, dims, vs, org)
    if a.mask_box:
        for fr in frs:
            mask_outside_box(fr, box[0], box[1])
    H, W = info["height"], info["width"]
    valid_px = int(sum(int(np.count_nonzero(fr["depth"])) for fr in frs))

    vs = a.voxel
    items = []
    if a.method in ("scalable", "uniform"):
        NoColor = o3d.pipelines.integration.TSDFVolumeColorType.NoColor
        for fr in frs:
            r = o3d.geometry.RGBDImage()  # depth only: NoColor volumes never read the colour
            r.depth = o3d.geometry.Image(fr["depth"])
            K = fr["K"]
            intr = o3d.camera.PinholeCameraIntrinsic(W, H, K[0, 0], K[1, 1], K[0, 2], K[1, 2])
            items.append((r, intr, np.ascontiguousarray(fr["T_cw"])))
    else:
        for fr in frs:
            dimg = o3d.t.geometry.Image(o3d.core.Tensor(np.ascontiguousarray(fr["depth"])))
            items.append((dimg, o3d.core.Tensor(fr["K"], o3d.core.float64),
                          o3d.core.Tensor(np.ascontiguousarray(fr["T_cw"]), o3d.core.float64)))
    for fr in frs:
        fr["depth"] = None  # keep only Open3D's copies
    load_s = time.perf_counter() - t_load
    rss_loaded = max_rss_mb()

    def make_volume():
        if a.method == "scalable":
            return o3d.pipelines.integration.ScalableTSDFVolume(
                voxel_length=vs, sdf_trunc=a.trunc, color_type=NoColor)
        if a.method == "uniform":
            n = int(box[2].max())
            return o3d.pipelines.integration.UniformTSDFVolume(
                length=n * vs, resolution=n, sdf_trunc=a.trunc, color_type=NoColor, origin=box[0].reshape(3, 1))
        # Initial hash-map capacity: about 80-100 MB of blocks; the CPU hash map grows by itself
        # beyond that (the growth is then part of the timed integration, as in normal use).
        res, count = (8, 20000) if a.method == "vbg8" else (16, 3000)
        return o3d.t.geometry.VoxelBlockGrid(
            ["tsdf", "weight"], [o3d.core.float32, o3d.core.float32], [[1], [1]], vs, res, count)

    mult = a.trunc / vs
    runs = []
    vol = None
    for rep_i in range(a.repeats):
        vol = None
        t_alloc = time.perf_counter()
        vol = make_volume()
        alloc_s = time.perf_counter() - t_alloc
        per_frame = []
        if a.method in ("scalable", "uniform"):
            for r, intr, E in items:
                t0 = time.perf_counter()
                vol.integrate(r, intr, E)
                per_frame.append(time.perf_counter() - t0)
        else:
            for dimg, Kt, Et in items:
                t0 = time.perf_counter()
                coords = vol.compute_unique_block_coordinates(dimg, Kt, Et, 1.0, a.max_depth, mult)
                vol.integrate(coords, dimg, Kt, Et, 1.0, a.max_depth, mult)
                per_frame.append(time.perf_counter() - t0)
        runs.append({"integrate_s": float(sum(per_frame)), "alloc_s": alloc_s,
                     "median_frame_s": float(np.median(per_frame))})
    out = {
        "tool": "open3d-" + a.method, "open3d_version": o3d.__version__,
        "capture": a.capture, "frames": len(items), "frames_info": info, "valid_pixels": valid_px,
        "voxel_m": vs, "trunc_m": a.trunc, "min_depth_m": a.min_depth, "max_depth_m": a.max_depth,
        "mask_box": a.mask_box, "load_s": load_s, "runs": runs,
        "integrate_s_median": float(np.median([r["integrate_s"] for r in runs])),
        "integrate_s_min": float(min(r["integrate_s"] for r in runs)),
        "rss_after_load_mb": rss_loaded, "rss_after_integrate_mb": max_rss_mb(),
    }
    if a.method == "uniform":
        n = int(box[2].max())
        out["uniform_resolution"] = n
    if a.method.startswith("vbg"):
        out["blocks"] = int(vol.hashmap().size())
    if a.mesh:
        t0 = time.perf_counter()
        try:
            if a.method.startswith("vbg"):
                m = vol.extract_triangle_mesh(weight_threshold=0.0)
                out["mesh_triangles"] = int(m.triangle.indices.shape[0])
            else:
                m = vol.extract_triangle_mesh()
                out["mesh_triangles"] = len(m.triangles)
        except Exception as e:  # context only: never fail the benchmark on it
            out["mesh_error"] = str(e).strip().splitlines()[-1][:200]
        out["mesh_extract_s"] = time.perf_counter() - t0
    out["rss_end_mb"] = max_rss_mb()
    with open(a.out, "w") as fh:
        json.dump(out, fh, indent=2)
    print(json.dumps({k: out[k] for k in ("tool", "frames", "integrate_s_median", "rss_after_integrate_mb")}))


if __name__ == "__main__":
    main()
