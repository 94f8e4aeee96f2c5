"""Loads a capture's frames exactly as ScanForge's readers do (src/capture/*.cpp), for the
Open3D side of the benchmark: the same depth decoded to the same float metres, the same
intrinsics, the same camera-to-world poses and the same skip rules.

Layouts handled: Redwood / Open3D RGB-D folders (depth/NNNNN.png, trajectory.log,
intrinsics JSON), 7-Scenes / 3DMatch frame folders (frame-NNNNNN.depth.png uint16 mm, 0 and
65535 invalid; frame-NNNNNN.pose.txt 4x4 c2w; camera-intrinsics.txt) and Stray Scanner
(depth/NNNNNN.png uint16 mm; odometry.csv `timestamp, frame, x, y, z, qx, qy, qz, qw` c2w CV
axes, scalar-last quaternion; camera_matrix.csv at the RGB size, rescaled to the depth size).
ScanForge's simulator writes the Stray layout.

Skip rules copied from src/capture/poses.cpp: non-finite pose, quaternion norm off by more
than 1e-2, non-rigid 4x4 (7-Scenes), missing pose, and ARKit's leading run of exactly-zero
translations with a changing rotation (tracking not started).
"""
import csv
import json
import math
import os
import re

import numpy as np


def _read_png_u16(path):
    import open3d as o3d  # reads 16-bit PNG exactly (libpng)
    img = np.asarray(o3d.io.read_image(path))
    if img.dtype != np.uint16:
        raise ValueError(f"{path}: expected a 16-bit PNG, got {img.dtype}")
    return img


def _depth_to_metres(raw, drop_65535, min_depth, max_depth):
    """ScanForge: float(double(v) * 0.001), 0 = no reading; then the integrator's depth range
    [min_depth, max_depth]. Out-of-range pixels become 0 so Open3D ignores them too."""
    d = (raw.astype(np.float64) * 0.001).astype(np.float32)
    bad = raw == 0
    if drop_65535:
        bad |= raw == 65535
    d[bad] = 0.0
    d[~((d >= np.float32(min_depth)) & (d <= np.float32(max_depth)))] = 0.0
    return d


def _numbered(folder, prefix, suffix):
    pat = re.compile("^" + re.escape(prefix) + r"(\d+)" + re.escape(suffix) + "$")
    out = []
    for name in os.listdir(folder):
        m = pat.match(name)
        if m:
            out.append((int(m.group(1)), name[: -len(suffix)], os.path.join(folder, name)))
    out.sort()
    return out


def _quat_to_matrix(qx, qy, qz, qw):
    return np.array(
        [
            [1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qz * qw), 2 * (qx * qz + qy * qw)],
            [2 * (qx * qy + qz * qw), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qx * qw)],
            [2 * (qx * qz - qy * qw), 2 * (qy * qz + qx * qw), 1 - 2 * (qx * qx + qy * qy)],
        ]
    )


def _mark_tracking_not_started(frames):
    run = []
    for f in frames:
        if f["skip"]:
            continue
        if np.all(f["T"][:3, 3] == 0.0):
            run.append(f)
        else:
            break
    if len(run) < 2:
        return
    R0 = run[0]["T"][:3, :3]
    if not any(np.any(f["T"][:3, :3] != R0) for f in run[1:]):
        return
    for f in run:
        f["skip"] = "tracking_not_started"


def _list_seven_scenes(root):
    dirs = [root] + sorted(
        os.path.join(root, d) for d in os.listdir(root)
        if d.startswith("seq-") and os.path.isdir(os.path.join(root, d))
    )
    top_K = None
    frames = []
    for d in dirs:
        files = _numbered(d, "frame-", ".depth.png")
        if not files:
            continue
        kp = os.path.join(d, "camera-intrinsics.txt")
        if d != root and os.path.exists(kp):
            K = np.loadtxt(kp).reshape(3, 3)
        else:
            if top_K is None:
                top_K = np.loadtxt(os.path.join(root, "camera-intrinsics.txt")).reshape(3, 3)
            K = top_K
        for fid, stem, path in files:
            f = {"id": fid, "depth": path, "K": K.copy(), "skip": None, "T": np.eye(4)}
            pp = os.path.join(d, stem + ".pose.txt")
            if not os.path.exists(pp):
                f["skip"] = "missing_pose"
            else:
                _set_pose_from_matrix(f, np.loadtxt(pp).reshape(4, 4))
            frames.append(f)
    return frames, True, None


def _set_pose_from_matrix(f, m):
    """src/capture/poses.cpp pose_from_matrix: a 4x4 camera-to-world matrix, CV axes."""
    if not np.all(np.isfinite(m)):
        f["skip"] = "non_finite_pose"
        return
    R = m[:3, :3]
    rigid = np.all(np.abs(R.T @ R - np.eye(3)) <= 1e-3) and np.linalg.det(R) > 0
    bottom = np.all(np.abs(m[3, :3]) <= 1e-6) and abs(m[3, 3] - 1) <= 1e-6
    if not (rigid and bottom):
        f["skip"] = "non_rigid_rotation"
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = m[:3, 3]
    f["T"] = T


def _redwood_log(root):
    """src/capture/redwood.cpp find_redwood_log: trajectory.log, else the one other .log."""
    if os.path.isfile(os.path.join(root, "trajectory.log")):
        return os.path.join(root, "trajectory.log")
    logs = [n for n in os.listdir(root) if n.endswith(".log") and n != "odometry.log"]
    return os.path.join(root, logs[0]) if len(logs) == 1 else None


def _list_redwood(root, log_path):
    """Redwood / Open3D RGB-D folders (src/capture/redwood.cpp): depth/NNNNN.png uint16 mm,
    poses "i j n" + 4x4 camera-to-world rows per frame, intrinsics from the JSON file holding
    "intrinsic_matrix" (column-major) at its width x height, else Open3D's PrimeSense default."""
    K = np.array([[525.0, 0, 319.5], [0, 525.0, 239.5], [0, 0, 1]])
    src = (640.0, 480.0)
    for name in sorted(os.listdir(root)):
        if not name.endswith(".json"):
            continue
        text = open(os.path.join(root, name)).read()
        if "intrinsic_matrix" not in text:
            continue
        j = json.loads(text)
        K = np.array(j["intrinsic_matrix"], float).reshape(3, 3).T
        src = (float(j.get("width", 640)), float(j.get("height", 480)))
        break
    lines = [ln.split() for ln in open(log_path) if ln.strip()]
    poses = {}
    for i in range(0, len(lines) - 4, 5):
        poses[int(lines[i][0])] = np.array([[float(x) for x in row] for row in lines[i + 1:i + 5]])
    frames = []
    for fid, stem, path in _numbered(os.path.join(root, "depth"), "", ".png"):
        f = {"id": fid, "depth": path, "K": K.copy(), "skip": None, "T": np.eye(4)}
        if fid not in poses:
            f["skip"] = "missing_pose"
        else:
            _set_pose_from_matrix(f, poses[fid])
        frames.append(f)
    return frames, False, src


def _list_stray(root):
    depth = _numbered(os.path.join(root, "depth"), "", ".png")
    with open(os.path.join(root, "odometry.csv")) as fh:
        rows = [r for r in csv.reader(fh) if r and any(c.strip() for c in r)]
    head = [c.strip().lower() for c in rows[0]]
    try:
        float(head[0])
        has_header = False
    except ValueError:
        has_header = True
    if has_header:
        col = {n: i for i, n in enumerate(head)}
        data = rows[1:]
    else:
        names = ["x", "y", "z", "qx", "qy", "qz", "qw"] if len(head) == 7 else \
            ["timestamp", "frame", "x", "y", "z", "qx", "qy", "qz", "qw"]
        col = {n: i for i, n in enumerate(names)}
        data = rows
    by_frame = "frame" in col
    row_of = {}
    for i, r in enumerate(data):
        if by_frame:
            row_of[int(float(r[col["frame"]]))] = r
    Kc = np.loadtxt(os.path.join(root, "camera_matrix.csv"), delimiter=",").reshape(3, 3)
    cx, cy = Kc[0, 2], Kc[1, 2]
    if abs(cx - 960) <= 0.05 * 960 and abs(cy - 720) <= 0.05 * 720:
        src = (1920.0, 1440.0)
    else:
        src = (max(16.0, 16.0 * round(2 * cx / 16)), max(16.0, 16.0 * round(2 * cy / 16)))
    frames = []
    for i, (fid, stem, path) in enumerate(depth):
        f = {"id": fid, "depth": path, "K": Kc.copy(), "skip": None, "T": np.eye(4)}
        r = row_of.get(fid) if by_frame else (data[i] if i < len(data) else None)
        if r is None:
            f["skip"] = "missing_pose"
        else:
            v = [float(r[col[n]]) for n in ("qx", "qy", "qz", "qw", "x", "y", "z")]
            if not all(math.isfinite(a) for a in v):
                f["skip"] = "non_finite_pose"
            else:
                n = math.sqrt(sum(a * a for a in v[:4]))
                if not (n > 0) or abs(n - 1) > 1e-2:
                    f["skip"] = "non_rigid_rotation"
                else:
                    T = np.eye(4)
                    T[:3, :3] = _quat_to_matrix(*(a / n for a in v[:4]))
                    T[:3, 3] = v[4:]
                    f["T"] = T
        frames.append(f)
    return frames, False, src


def load(root, min_depth=0.1, max_depth=5.0):
    """Returns (frames, info): frames = list of dicts with 'depth' (float32 HxW metres, 0 = no
    reading or outside [min_depth, max_depth]), 'K' (3x3 at depth size), 'T_wc' (4x4 c2w),
    'T_cw' (4x4 world-to-camera, what Open3D calls the extrinsic), 'id'."""
    if os.path.isdir(os.path.join(root, "depth")) and os.path.exists(os.path.join(root, "odometry.csv")):
        listed, drop_65535, src = _list_stray(root)
        layout = "stray"
    elif os.path.isdir(os.path.join(root, "depth")) and _redwood_log(root):
        listed, drop_65535, src = _list_redwood(root, _redwood_log(root))
        layout = "redwood"
    else:
        listed, drop_65535, src = _list_seven_scenes(root)
        layout = "7scenes"
    _mark_tracking_not_started(listed)
    usable = [f for f in listed if not f["skip"]]
    skipped = {}
    for f in listed:
        if f["skip"]:
            skipped[f["skip"]] = skipped.get(f["skip"], 0) + 1
    out = []
    H = W = None
    for f in usable:
        raw = _read_png_u16(f["depth"])
        if H is None:
            H, W = raw.shape
        K = f["K"].copy()
        if src is not None:
            K[0, 0] *= W / src[0]
            K[0, 2] *= W / src[0]
            K[1, 1] *= H / src[1]
            K[1, 2] *= H / src[1]
        d = _depth_to_metres(raw, drop_65535, min_depth, max_depth)
        out.append({"id": f["id"], "depth": d, "K": K, "T_wc": f["T"], "T_cw": np.linalg.inv(f["T"])})
    info = {"layout": layout, "listed": len(listed), "usable": len(usable), "skipped": skipped,
            "width": W, "height": H}
    return out, info
