#!/usr/bin/python3
"""Extraction side of the benchmark for the reference tools, one tool per process:

  vtk      vtkFlyingEdges3D (Debian python3-vtk9) on a vtkImageData holding the tsdf channel,
           contour value 0, normals/gradients/scalars off (the least work VTK can do);
           timed: Update() only.
  skimage  skimage.measure.marching_cubes(tsdf, level=0) (Debian python3-skimage, Lewiner);
           timed: the call only.

Each also times the finish step the way ScanForge's `mesh V.npy -o out.stl` does it: from
reading V.npy to a binary STL closed on disk (np.load + extraction + write; interpreter and
module start-up excluded, reported separately).

The volume is a ScanForge saved volume: V.npy float32 (nz, ny, nx, 2) = (tsdf, weight), x
fastest, sidecar V.json with origin_m and voxel_size_m. Unobserved voxels keep tsdf = 1, so the
zero level set is the observed surface only (no closure: these tools do not make it watertight).
"""
import argparse
import json
import os
import resource
import sys
import time

T_START = time.perf_counter()
import numpy as np  # noqa: E402


def max_rss_mb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def load(path):
    a = np.load(path, mmap_mode=None)
    side = json.load(open(os.path.splitext(path)[0] + ".json"))
    tsdf = np.ascontiguousarray(a[..., 0])  # (nz, ny, nx), x fastest
    return tsdf, np.array(side["origin_m"], float), float(side["voxel_size_m"])


def write_stl_numpy(path, verts, faces):
    """Binary STL from vertices (m, 3) and faces (n, 3): facet normals computed here."""
    tri = verts[faces].astype(np.float32)  # (n, 3, 3)
    nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    ln = np.linalg.norm(nrm, axis=1, keepdims=True)
    nrm = np.where(ln > 0, nrm / np.maximum(ln, 1e-30), 0).astype(np.float32)
    rec = np.zeros(len(faces), dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
    rec["n"] = nrm
    rec["v"] = tri
    with open(path, "wb") as fh:
        fh.write(b"skimage marching_cubes".ljust(80, b" "))
        fh.write(np.uint32(len(faces)).tobytes())
        rec.tofile(fh)


def vtk_image(tsdf, origin, vs):
    from vtkmodules.util import numpy_support
    from vtkmodules.vtkCommonDataModel import vtkImageData
    nz, ny, nx = tsdf.shape
    img = vtkImageData()
    img.SetDimensions(nx, ny, nz)
    img.SetSpacing(vs, vs, vs)
    img.SetOrigin(*origin)
    arr = numpy_support.numpy_to_vtk(tsdf.ravel(), deep=False)
    img.GetPointData().SetScalars(arr)
    return img, arr


def run_vtk(tsdf, origin, vs):
    from vtkmodules.vtkFiltersCore import vtkFlyingEdges3D
    img, keep = vtk_image(tsdf, origin, vs)
    fe = vtkFlyingEdges3D()
    fe.SetInputData(img)
    fe.SetValue(0, 0.0)
    fe.ComputeNormalsOff()
    fe.ComputeGradientsOff()
    fe.ComputeScalarsOff()
    t0 = time.perf_counter()
    fe.Update()
    dt = time.perf_counter() - t0
    out = fe.GetOutput()
    return dt, out.GetNumberOfPolys(), (fe, img, keep)


def finish_vtk(path, stl):
    from vtkmodules.vtkIOGeometry import vtkSTLWriter
    t0 = time.perf_counter()
    tsdf, origin, vs = load(path)
    dt_ex, ntri, held = run_vtk(tsdf, origin, vs)
    w = vtkSTLWriter()
    w.SetInputData(held[0].GetOutput())
    w.SetFileTypeToBinary()
    w.SetFileName(stl)
    w.Write()
    return time.perf_counter() - t0, ntri


def run_skimage(tsdf):
    from skimage.measure import marching_cubes
    t0 = time.perf_counter()
    verts, faces, normals, values = marching_cubes(tsdf, level=0.0)
    dt = time.perf_counter() - t0
    return dt, len(faces), (verts, faces)


def finish_skimage(path, stl):
    t0 = time.perf_counter()
    tsdf, origin, vs = load(path)
    dt_ex, ntri, (verts, faces) = run_skimage(tsdf)
    # skimage returns (z, y, x) index coordinates: to metres, x y z order
    xyz = verts[:, ::-1] * vs + origin
    write_stl_numpy(stl, xyz, faces[:, ::-1])  # axis flip reverses orientation: restore it
    return time.perf_counter() - t0, ntri


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--tool", required=True, choices=["vtk", "skimage"])
    ap.add_argument("--volume", required=True)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--finish-repeats", type=int, default=3)
    ap.add_argument("--stl", required=True)
    ap.add_argument("--out", required=True)
    a = ap.parse_args()

    t_imp = time.perf_counter()
    if a.tool == "vtk":
        import vtkmodules.vtkFiltersCore  # noqa: F401
        import vtkmodules.vtkIOGeometry  # noqa: F401
        from vtkmodules.vtkCommonCore import vtkSMPTools, vtkVersion
        version = vtkVersion.GetVTKVersion()
        smp = vtkSMPTools.GetBackend()
        threads = vtkSMPTools.GetEstimatedNumberOfThreads()
    else:
        import skimage
        import skimage.measure  # noqa: F401
        version, smp, threads = skimage.__version__, "none (single-threaded Cython)", 1
    import_s = time.perf_counter() - t_imp

    tsdf, origin, vs = load(a.volume)
    rss_loaded = max_rss_mb()
    times, ntri = [], None
    for _ in range(a.repeats):
        if a.tool == "vtk":
            dt, ntri, held = run_vtk(tsdf, origin, vs)
        else:
            dt, ntri, held = run_skimage(tsdf)
        del held
        times.append(dt)
    del tsdf
    fin = []
    for _ in range(a.finish_repeats):
        dt, n2 = (finish_vtk if a.tool == "vtk" else finish_skimage)(a.volume, a.stl)
        fin.append(dt)
    out = {
        "tool": a.tool, "version": version, "smp_backend": smp, "threads": threads,
        "volume": a.volume, "triangles": int(ntri), "extract_s": times,
        "extract_s_median": float(np.median(times)), "extract_s_min": float(min(times)),
        "finish_s": fin, "finish_s_median": float(np.median(fin)),
        "import_s": import_s, "python_start_to_import_s": t_imp - T_START,
        "rss_after_load_mb": rss_loaded, "rss_end_mb": max_rss_mb(),
        "stl_bytes": os.path.getsize(a.stl),
    }
    with open(a.out, "w") as fh:
        json.dump(out, fh, indent=2)
    print(json.dumps({k: out[k] for k in ("tool", "triangles", "extract_s_median", "finish_s_median")}))


if __name__ == "__main__":
    main()
