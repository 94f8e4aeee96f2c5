"""Loaders and geometry helpers for the LiDAR noise study (see measure.py).

Dependencies (Debian 12): apt-get install -y python3-numpy python3-scipy python3-pil
plus g++ and libopenexr-dev for the tiny EXR converter (exr2f32.cpp), built on first use.
"""
import json
import os
import shutil
import subprocess
import tempfile

import numpy as np
from PIL import Image

HERE = os.path.dirname(os.path.abspath(__file__))
DEFAULT_DATA = os.path.normpath(os.path.join(HERE, "..", "..", "..", "shared", "data", "captures"))


def quat_to_R(q):
    """q = (..., 4) as (qx, qy, qz, qw), scalar last -> (..., 3, 3)."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    R = np.empty(q.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - z * w)
    R[..., 0, 2] = 2 * (x * z + y * w)
    R[..., 1, 0] = 2 * (x * y + z * w)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - x * w)
    R[..., 2, 0] = 2 * (x * z - y * w)
    R[..., 2, 1] = 2 * (y * z + x * w)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


class Capture:
    """depth: (N, H, W) float32 metres, 0 = invalid; conf: (N, H, W) uint8 or None;
    R, t: (N, 3, 3), (N, 3) camera-to-world, CV camera axes; times: (N,) seconds;
    K: 3x3 at depth resolution; ids: frame ids as in the file names."""

    def __init__(self, name, depth, conf, R, t, times, K, ids, notes):
        self.name, self.depth, self.conf = name, depth, conf
        self.R, self.t, self.times, self.K, self.ids = R, t, times, K, ids
        self.notes = notes
        self.N, self.H, self.W = depth.shape

    def rays(self):
        """(H, W, 3) rays with z = 1 for every pixel centre (u = column, v = row)."""
        fx, fy, cx, cy = self.K[0, 0], self.K[1, 1], self.K[0, 2], self.K[1, 2]
        v, u = np.mgrid[0:self.H, 0:self.W].astype(np.float64)
        return np.stack([(u - cx) / fx, (v - cy) / fy, np.ones_like(u)], axis=-1)


def load_stray(folder):
    notes = []
    ids = sorted(int(f[:-4]) for f in os.listdir(os.path.join(folder, "depth")) if f.endswith(".png"))
    odo = np.loadtxt(os.path.join(folder, "odometry.csv"), delimiter=",", skiprows=1)
    by_id = {int(r[1]): r for r in odo}
    ids = [i for i in ids if i in by_id]
    rows = np.array([by_id[i] for i in ids])
    # skip a leading run of frames whose translation is exactly zero (tracking not started)
    zero = np.all(rows[:, 2:5] == 0, axis=1)
    lead = int(np.argmax(~zero)) if (~zero).any() else len(zero)
    notes.append(f"leading frames with exactly zero translation skipped: {lead}")
    ids, rows = ids[lead:], rows[lead:]
    depth = np.stack([np.asarray(Image.open(os.path.join(folder, "depth", f"{i:06d}.png")), dtype=np.float32)
                      for i in ids]) / 1000.0
    conf = np.stack([np.asarray(Image.open(os.path.join(folder, "confidence", f"{i:06d}.png")), dtype=np.uint8)
                     for i in ids])
    H, W = depth.shape[1:]
    Krgb = np.loadtxt(os.path.join(folder, "camera_matrix.csv"), delimiter=",")
    K = Krgb.copy()
    K[0, :] *= W / 1920.0
    K[1, :] *= H / 1440.0
    K[2, :] = [0, 0, 1]
    R = quat_to_R(rows[:, 5:9])
    t = rows[:, 2:5].astype(np.float64)
    return Capture("stray-room-942", depth, conf, R, t, rows[:, 0] - rows[0, 0], K, np.array(ids), notes)


def _exr_tool():
    cache = os.path.join(tempfile.gettempdir(), "scanforge_noise_study")
    os.makedirs(cache, exist_ok=True)
    exe = os.path.join(cache, "exr2f32")
    src = os.path.join(HERE, "exr2f32.cpp")
    if not os.path.exists(exe) or os.path.getmtime(exe) < os.path.getmtime(src):
        flags = subprocess.run(["pkg-config", "--cflags", "--libs", "OpenEXR"], check=True,
                               capture_output=True, text=True).stdout.split()
        subprocess.run(["g++", "-O2", "-std=c++20", src, "-o", exe] + flags, check=True)
    return exe, cache


def load_record3d(folder):
    notes = []
    meta = json.load(open(os.path.join(folder, "metadata.json")))
    ids = sorted(int(f[:-4]) for f in os.listdir(os.path.join(folder, "depth")) if f.endswith(".exr"))
    exe, cache = _exr_tool()
    out = os.path.join(cache, "record3d.bin")
    subprocess.run([exe, out] + [os.path.join(folder, "depth", f"{i}.exr") for i in ids], check=True)
    n, w, h = np.fromfile(out, dtype=np.int32, count=3)
    depth = np.fromfile(out, dtype=np.float32, offset=12).reshape(n, h, w).copy()
    nan = ~np.isfinite(depth)
    notes.append(f"NaN pixels in EXR: {int(nan.sum())} of {depth.size}")
    depth[nan] = 0.0
    K = np.array(meta["K"], dtype=np.float64).reshape(3, 3).T  # column-major
    K[0, :] *= w / float(meta["w"])
    K[1, :] *= h / float(meta["h"])
    K[2, :] = [0, 0, 1]
    poses = np.array(meta["poses"], dtype=np.float64)[ids]
    R = quat_to_R(poses[:, :4]) @ np.diag([1.0, -1.0, -1.0])  # GL -> CV camera axes
    t = poses[:, 4:7]
    times = np.array(meta["frameTimestamps"], dtype=np.float64)[ids]
    return Capture("record3d-door-handle", depth, None, R, t, times - times[0], K, np.array(ids), notes)


def backproject(depth, rays):
    """depth (..., H, W), rays (H, W, 3) -> points (..., H, W, 3) in camera coordinates."""
    return depth[..., None] * rays


def normals_from_depth(P, step=2):
    """Camera-frame normals from central differences of back-projected points, oriented to
    face the camera. P: (H, W, 3). Returns (H, W, 3) unit normals (NaN at the border)."""
    H, W, _ = P.shape
    n = np.full(P.shape, np.nan)
    du = P[step:-step, 2 * step:] - P[step:-step, :-2 * step]
    dv = P[2 * step:, step:-step] - P[:-2 * step, step:-step]
    c = np.cross(du, dv)
    c /= np.linalg.norm(c, axis=-1, keepdims=True) + 1e-30
    flip = np.sum(c * P[step:-step, step:-step], axis=-1) > 0
    c[flip] *= -1
    n[step:-step, step:-step] = c
    return n


def bilinear(img, u, v):
    """Bilinear sample of img (H, W) at float pixel coords; returns (value, spread) where
    spread = max - min of the 4 neighbours (NaN outside or where a neighbour is invalid)."""
    H, W = img.shape
    u0 = np.floor(u).astype(np.int64)
    v0 = np.floor(v).astype(np.int64)
    ok = (u0 >= 0) & (v0 >= 0) & (u0 < W - 1) & (v0 < H - 1)
    u0c, v0c = np.clip(u0, 0, W - 2), np.clip(v0, 0, H - 2)
    a, b = u - u0c, v - v0c
    z00, z01 = img[v0c, u0c], img[v0c, u0c + 1]
    z10, z11 = img[v0c + 1, u0c], img[v0c + 1, u0c + 1]
    val = (1 - b) * ((1 - a) * z00 + a * z01) + b * ((1 - a) * z10 + a * z11)
    lo = np.minimum(np.minimum(z00, z01), np.minimum(z10, z11))
    hi = np.maximum(np.maximum(z00, z01), np.maximum(z10, z11))
    ok &= lo > 0
    val = np.where(ok, val, np.nan)
    return val, np.where(ok, hi - lo, np.nan)


def robust_sigma(x):
    x = np.asarray(x)
    if x.size == 0:
        return np.nan
    return 1.4826 * np.median(np.abs(x - np.median(x)))


def normals_sub(P, sub, step=2):
    """Normals (as normals_from_depth) only on the grid [step::sub, step::sub] inside the
    border; returns (normals (h, w, 3), row index array, column index array)."""
    H, W, _ = P.shape
    vs = np.arange(step, H - step, sub)
    us = np.arange(step, W - step, sub)
    c = P[vs][:, us]
    du = P[vs][:, us + step] - P[vs][:, us - step]
    dv = P[vs + step][:, us] - P[vs - step][:, us]
    n = np.cross(du, dv)
    n /= np.linalg.norm(n, axis=-1, keepdims=True) + 1e-30
    flip = np.sum(n * c, axis=-1) > 0
    n[flip] *= -1
    return n, vs, us
