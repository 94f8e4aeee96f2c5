#!/usr/bin/env python3
"""Fuses a Stray Scanner folder with Open3D's TSDF (the accuracy benchmark's baseline).

usage: open3d_fuse.py CAPTURE OUT.ply [--voxel 0.002] [--trunc 0.008] [--box x0,y0,z0,x1,y1,z1]
                      [--min-confidence 1]

Reads depth/NNNNNN.png (uint16 mm), confidence/NNNNNN.png (0/1/2), odometry.csv (c2w, CV axes,
`timestamp, frame, x, y, z, qx, qy, qz, qw`) and camera_matrix.csv (at the RGB size, rescaled
to the depth size), integrates every frame into o3d.pipelines.integration.ScalableTSDFVolume
(no colour) and writes the extracted mesh, cropped to the box when given, in the capture's
world frame (metres). Pixels below --min-confidence are dropped (0 keeps every pixel).
"""
import argparse
import os
import sys

import numpy as np
import open3d as o3d


def quat_to_R(qx, qy, qz, qw):
    n = np.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    x, y, z, w = qx / n, qy / n, qz / n, qw / n
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def read_png(path, dtype):
    img = o3d.io.read_image(path)
    a = np.asarray(img)
    if a.size == 0:
        raise RuntimeError(f"{path}: could not read the image")
    return a.astype(dtype)


def fuse_stray(capture, out_path, voxel, trunc, box=None, min_conf=1):
    K = np.loadtxt(os.path.join(capture, "camera_matrix.csv"), delimiter=",")
    rows = np.loadtxt(os.path.join(capture, "odometry.csv"), delimiter=",", skiprows=1, ndmin=2)
    vol = o3d.pipelines.integration.ScalableTSDFVolume(
        voxel_length=voxel, sdf_trunc=trunc, color_type=o3d.pipelines.integration.TSDFVolumeColorType.NoColor)
    intr = None
    # Depth beyond the farthest corner of the box cannot matter to the cropped result; fusing
    # the whole table out to 7 m only costs Open3D time and memory (at 2 mm voxels, gigabytes).
    depth_trunc = 7.0
    if box is not None:
        corners = np.array([[box[i], box[1 + j], box[2 + k]] for i in (0, 3) for j in (0, 3) for k in (0, 3)])
        depth_trunc = min(7.0, max(np.linalg.norm(corners - r[2:5], axis=1).max() for r in rows) + 0.05)
    for row in rows:
        frame = int(row[1])
        depth = read_png(os.path.join(capture, "depth", f"{frame:06d}.png"), np.uint16)
        h, w = depth.shape
        if intr is None:
            s = w / 1920.0  # camera_matrix.csv is at the 1920x1440 RGB size (FORMATS.md)
            intr = o3d.camera.PinholeCameraIntrinsic(w, h, K[0, 0] * s, K[1, 1] * s, K[0, 2] * s, K[1, 2] * s)
        cpath = os.path.join(capture, "confidence", f"{frame:06d}.png")
        if min_conf > 0 and os.path.exists(cpath):
            conf = read_png(cpath, np.uint8)
            depth = np.where(conf >= min_conf, depth, 0).astype(np.uint16)
        color = o3d.geometry.Image(np.zeros((h, w, 3), np.uint8))
        rgbd = o3d.geometry.RGBDImage.create_from_color_and_depth(
            color, o3d.geometry.Image(np.ascontiguousarray(depth)), depth_scale=1000.0, depth_trunc=depth_trunc,
            convert_rgb_to_intensity=False)
        T = np.eye(4)
        T[:3, :3] = quat_to_R(row[5], row[6], row[7], row[8])
        T[:3, 3] = row[2:5]
        vol.integrate(rgbd, intr, np.linalg.inv(T))
    mesh = vol.extract_triangle_mesh()
    if box is not None:
        bb = o3d.geometry.AxisAlignedBoundingBox(np.array(box[:3]), np.array(box[3:]))
        mesh = mesh.crop(bb)
    if len(mesh.triangles) == 0:
        raise RuntimeError(f"{capture}: Open3D produced no triangles")
    o3d.io.write_triangle_mesh(out_path, mesh, write_ascii=False)
    return mesh


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("capture")
    ap.add_argument("out")
    ap.add_argument("--voxel", type=float, default=0.002)
    ap.add_argument("--trunc", type=float, default=0)
    ap.add_argument("--box", default="")
    ap.add_argument("--min-confidence", type=int, default=1)
    a = ap.parse_args()
    box = [float(x) for x in a.box.split(",")] if a.box else None
    fuse_stray(a.capture, a.out, a.voxel, a.trunc or 4 * a.voxel, box, a.min_confidence)
    return 0


if __name__ == "__main__":
    sys.exit(main())
