#!/usr/bin/env python3
"""Independent point-to-mesh distances for tests/compare (Open3D's RaycastingScene).

usage: open3d_distance.py MESH.obj POINTS.txt OUT.txt
Reads a triangle mesh and one point per line ("x y z"), writes one unsigned distance per line.
Exits 77 (the test's skip code) when Open3D cannot be imported.
"""
import sys

try:
    import numpy as np
    import open3d as o3d
except ImportError as e:  # the test reports this as a visible skip
    print(f"open3d unavailable: {e}", file=sys.stderr)
    sys.exit(77)


def main():
    mesh_path, pts_path, out_path = sys.argv[1:4]
    mesh = o3d.io.read_triangle_mesh(mesh_path)
    if len(mesh.triangles) == 0:
        print(f"{mesh_path}: no triangles read", file=sys.stderr)
        return 2
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
    pts = np.loadtxt(pts_path, dtype=np.float64).reshape(-1, 3)
    # RaycastingScene computes in float32: centre the coordinates first (the caller does too).
    d = scene.compute_distance(o3d.core.Tensor(pts.astype(np.float32))).numpy()
    np.savetxt(out_path, d.astype(np.float64), fmt="%.9g")
    return 0


if __name__ == "__main__":
    sys.exit(main())
