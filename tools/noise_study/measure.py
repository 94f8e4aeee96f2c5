#!/usr/bin/python3
"""Measure an iPhone LiDAR (ARKit sceneDepth) noise model from the two real captures in
../shared/data/captures and print the tables that docs/NOISE_MODEL.md quotes.

Setup (Debian 12):  apt-get update && apt-get install -y python3-numpy python3-scipy python3-pil
                    (g++ and libopenexr-dev for the Record3D EXR reader, exr2f32.cpp)
Run:                /usr/bin/python3 tools/noise_study/measure.py [--data DIR] [--json OUT.json]
                    [--quick]      (about 1 minute on 2 cores; --quick: fewer frames)

Sections (see docs/NOISE_MODEL.md for the method):
  A  fine-scale plane-patch residuals vs range, per confidence, against f16/mm quantisation
  B  temporal consistency of frame pairs: per-pixel error vs range and confidence after
     removing a per-pair rigid+scale correction; gap dependence; spatial correlation; fits
  C  per-frame offsets of world planes (fitted from the other frames): per-frame bias,
     pose jitter, drift, depth-scale bias
  D  confidence vs range / incidence / edge distance; flying pixels; dropout
  L  depth-pose time offset check;  R  pose rotation against the integrated gyro (imu.csv)
Output: markdown tables on stdout (results.md is a saved run), progress on stderr.
Everything is deterministic (fixed seeds).
"""
import argparse
import json
import os
import sys
import time

import numpy as np
from scipy import ndimage

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import nslib  # noqa: E402

RNG_SEED = 12345
CONF_NAMES = {0: "low", 1: "medium", 2: "high", 3: "n/a (Record3D)"}


def log(*a):
    print(*a, file=sys.stderr, flush=True)


def fmt_table(header, rows):
    cols = [header] + [[("" if v is None else (f"{v:.3g}" if isinstance(v, float) else str(v))) for v in r]
                       for r in rows]
    w = [max(len(c[i]) for c in cols) for i in range(len(header))]
    out = ["| " + " | ".join(h.ljust(w[i]) for i, h in enumerate(header)) + " |",
           "|" + "|".join("-" * (x + 2) for x in w) + "|"]
    for c in cols[1:]:
        out.append("| " + " | ".join(c[i].ljust(w[i]) for i in range(len(c))) + " |")
    return "\n".join(out)


def quant_sigma_mm(z):
    """Std (mm) of the storage quantisation: Stray = round_mm(float16(z)), Record3D = float16."""
    z = np.asarray(z, dtype=np.float64)
    step = 2.0 ** (np.floor(np.log2(z)) - 10) * 1000.0  # float16 spacing in mm
    return np.sqrt(step ** 2 + 1.0) / np.sqrt(12.0)  # rough: f16 and mm rounding combined


def quant_sigma_f16_mm(z):
    z = np.asarray(z, dtype=np.float64)
    return 2.0 ** (np.floor(np.log2(z)) - 10) * 1000.0 / np.sqrt(12.0)


# ----------------------------------------------------------------------------------------
# A: fine-scale plane patches
# ----------------------------------------------------------------------------------------
def plane_patches(C, frames, B=5, max_inc_deg=60.0):
    """Non-overlapping BxB windows; least-squares plane (PCA) on back-projected points;
    residual std along the normal converted to depth direction. A window counts as planar
    when it has no invalid pixel, one confidence level, incidence < max_inc_deg and at least
    3 of its 4 neighbour windows are coplanar with it (normals within 10 deg, centroid within
    3 sigma + 2 mm of its plane) -- a criterion on the surroundings, not on its own residual."""
    rays = C.rays()
    H2, W2 = (C.H // B) * B, (C.W // B) * B
    hb, wb = H2 // B, W2 // B
    out = []
    for f in frames:
        P = nslib.backproject(C.depth[f], rays)[:H2, :W2]
        P = P.reshape(hb, B, wb, B, 3).transpose(0, 2, 1, 3, 4).reshape(hb, wb, B * B, 3)
        valid = np.all(P[..., 2] > 0, axis=-1)
        if C.conf is not None:
            c = C.conf[f][:H2, :W2].reshape(hb, B, wb, B).transpose(0, 2, 1, 3).reshape(hb, wb, B * B)
            cmin, same = c.min(-1), c.min(-1) == c.max(-1)
        else:
            cmin, same = np.full(valid.shape, 3), np.ones(valid.shape, bool)
        mu = P.mean(2)
        X = P - mu[:, :, None, :]
        w, V = np.linalg.eigh(np.einsum("abni,abnj->abij", X, X) / (B * B))
        n = V[..., :, 0]
        cosi = np.abs(np.sum(n * mu, -1)) / np.linalg.norm(mu, axis=-1)
        sperp = np.sqrt(np.maximum(w[..., 0], 0) * B * B / (B * B - 3))
        ok = valid & same & (cosi > np.cos(np.radians(max_inc_deg)))
        cnt = np.zeros(ok.shape, int)
        for dy, dx in [(0, 1), (0, -1), (1, 0), (-1, 0)]:
            nn = np.roll(n, (dy, dx), axis=(0, 1))
            vv = np.roll(ok, (dy, dx), axis=(0, 1))
            dist = np.abs(np.sum((np.roll(mu, (dy, dx), axis=(0, 1)) - mu) * n, -1))
            cnt += vv & (np.abs(np.sum(nn * n, -1)) > np.cos(np.radians(10))) & (dist < 3 * sperp + 0.002)
        inner = np.zeros(ok.shape, bool)
        inner[1:-1, 1:-1] = True
        sel = ok & inner & (cnt >= 3)
        out.append(np.stack([mu[..., 2][sel], (sperp / np.maximum(cosi, 1e-3))[sel], cmin[sel],
                             np.full(sel.sum(), f)], -1))
    return np.concatenate(out)


def section_A(caps, frame_step, res):
    rows = []
    bins = {"stray-room-942": [0.35, 0.75, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 5.0, 7.0],
            "record3d-door-handle": [0.12, 0.17, 0.2, 0.25, 0.3, 0.4, 0.6, 1.3]}
    res["A"] = []
    for C in caps:
        A = plane_patches(C, range(0, C.N, frame_step[C.name]))
        for k in sorted(set(A[:, 2].astype(int)), reverse=True):
            for a, b in zip(bins[C.name][:-1], bins[C.name][1:]):
                m = (A[:, 2] == k) & (A[:, 0] >= a) & (A[:, 0] < b)
                if m.sum() < 30:
                    continue
                v = A[m, 1] * 1e3
                zc = np.median(A[m, 0])
                q = quant_sigma_mm(zc) if C.conf is not None else quant_sigma_f16_mm(zc)
                r = dict(capture=C.name, conf=CONF_NAMES[k], z_lo=a, z_hi=b, z_med=float(zc), n=int(m.sum()),
                         frames=int(len(np.unique(A[m, 3]))), sigma_med_mm=float(np.median(v)),
                         sigma_p25_mm=float(np.percentile(v, 25)), sigma_p75_mm=float(np.percentile(v, 75)),
                         quant_mm=float(q))
                res["A"].append(r)
                rows.append([C.name[:6], CONF_NAMES[k][:6], f"{a:g}-{b:g}", r["n"], r["frames"], r["sigma_med_mm"],
                             f"{r['sigma_p25_mm']:.2f}-{r['sigma_p75_mm']:.2f}", r["quant_mm"]])
    print("\n## A. Fine-scale noise: residual std of 5x5-pixel plane fits (depth direction)\n")
    print(fmt_table(["capture", "conf", "z bin (m)", "patches", "frames", "median sigma (mm)",
                     "IQR (mm)", "quantisation std (mm)"], rows))


# ----------------------------------------------------------------------------------------
# B: temporal consistency of frame pairs
# ----------------------------------------------------------------------------------------
def pair_residuals(C, i, j, rays, sub=2, fit=True, normals_j=None):
    """Reproject frame i's pixels into frame j with the poses, sample frame j's depth
    bilinearly (not across edges), and return per-point depth residuals before and after
    a robust 7-parameter correction (small rotation, translation and depth scale of frame j),
    fitted point-to-plane on high-confidence points with incidence < 60 deg."""
    Pfull = nslib.backproject(C.depth[i], rays)
    vs, us = np.mgrid[0:C.H:sub, 0:C.W:sub]
    P = Pfull[vs, us].reshape(-1, 3)
    vs, us = vs.ravel(), us.ravel()
    ci = C.conf[i][vs, us] if C.conf is not None else np.full(len(P), 3, np.uint8)
    m = P[:, 2] > 0
    Pj = (P @ C.R[i].T + C.t[i] - C.t[j]) @ C.R[j]
    m &= Pj[:, 2] > 0.05
    zc = np.where(m, Pj[:, 2], 1.0)
    u = C.K[0, 0] * Pj[:, 0] / zc + C.K[0, 2]
    v = C.K[1, 1] * Pj[:, 1] / zc + C.K[1, 2]
    zj, sp = nslib.bilinear(C.depth[j], u, v)
    m &= np.isfinite(zj)
    m[m] &= sp[m] < np.maximum(0.02, 0.02 * zj[m])
    ui = np.clip(np.rint(u).astype(int), 0, C.W - 1)
    vi = np.clip(np.rint(v).astype(int), 0, C.H - 1)
    if normals_j is None:
        normals_j = nslib.normals_from_depth(nslib.backproject(C.depth[j], rays))
    Nj = normals_j[vi, ui]
    m &= np.all(np.isfinite(Nj), 1)
    idx = np.flatnonzero(m)
    Pj, zj, Nj, ci = Pj[idx], zj[idx], Nj[idx], ci[idx]
    cj = C.conf[j][vi[idx], ui[idx]] if C.conf is not None else np.full(len(idx), 3, np.uint8)
    r = zj - Pj[:, 2]
    g = np.sum(Nj * Pj, 1) / Pj[:, 2]  # point-to-plane distance = r * g
    cosr = np.abs(g) * Pj[:, 2] / np.linalg.norm(Pj, axis=1)
    q = Pj * (zj / Pj[:, 2])[:, None]
    e0 = r * g
    A = np.concatenate([np.cross(Pj, Nj), Nj, -np.sum(Nj * q, 1)[:, None]], 1)
    x = np.zeros(7)
    topc = 2 if C.conf is not None else 3
    use = (ci == topc) & (cj == topc) & (cosr > 0.5) & (np.abs(r) < 0.05)
    if fit and use.sum() > 200:
        # iteratively reweighted LS with Tukey's biweight (redescending: occlusions and other
        # gross mismatches get zero weight), scale from the MAD of the current residual
        res = e0[use]
        for _ in range(8):
            s = max(nslib.robust_sigma(res), 1e-5)
            w = np.clip(1.0 - (res / (4.685 * s)) ** 2, 0.0, None)
            sw = np.sqrt(w)
            x = np.linalg.lstsq(A[use] * sw[:, None], e0[use] * sw, rcond=None)[0]
            res = e0[use] - A[use] @ x
    corr = A @ x
    dz = (e0 - corr) / np.where(np.abs(g) > 1e-6, g, 1e-6)
    # size of the removed rigid+scale part, as a depth change, robust over the fitted points
    rigid_rms = float(np.sqrt(np.median((corr[use] / g[use]) ** 2) / 0.455)) if use.any() else np.nan
    return dict(z=Pj[:, 2], dz=dz, dz0=r, ci=ci, cj=cj, cosr=cosr, x=x, rigid_rms=rigid_rms,
                v=vs[idx], u=us[idx], nuse=int(use.sum()))


def robust_bins(z, x, edges, groups=None, nboot=0, rng=None):
    """Robust sigma of x per z bin; bootstrap over groups (pairs) for the uncertainty."""
    out = []
    for a, b in zip(edges[:-1], edges[1:]):
        m = (z >= a) & (z < b)
        if m.sum() < 200:
            out.append(None)
            continue
        s = nslib.robust_sigma(x[m])
        se = np.nan
        if nboot and groups is not None:
            g = groups[m]
            xm = x[m]
            ug = np.unique(g)
            if len(ug) >= 5:
                parts = [xm[g == k] for k in ug]
                bs = []
                for _ in range(nboot):
                    pick = rng.integers(0, len(ug), len(ug))
                    bs.append(nslib.robust_sigma(np.concatenate([parts[k] for k in pick])))
                se = float(np.std(bs))
        tail3 = float(np.mean(np.abs(x[m] - np.median(x[m])) > 3 * s))
        out.append(dict(z_lo=a, z_hi=b, z_med=float(np.median(z[m])), n=int(m.sum()),
                        npairs=int(len(np.unique(groups[m]))) if groups is not None else 0,
                        sigma=float(s), se=se, tail3=tail3, bias=float(np.median(x[m]))))
    return out


def fit_sigma(rows, kind):
    """Weighted LS fit of sigma(z) = a + b z^2 (kind 'quad') or a + b z ('lin'); weights
    1/se^2 (se from the bootstrap, floored at 3 % of sigma). Returns a, b, their errors, chi2."""
    rows = [r for r in rows if r is not None]
    if len(rows) < 3:
        return None
    z = np.array([r["z_med"] for r in rows])
    s = np.array([r["sigma"] for r in rows])
    se = np.array([r["se"] if np.isfinite(r["se"]) else 0.1 * r["sigma"] for r in rows])
    se = np.maximum(se, 0.03 * s)
    X = np.stack([np.ones_like(z), z ** 2 if kind == "quad" else z], 1)
    Wt = 1.0 / se
    coef, *_ = np.linalg.lstsq(X * Wt[:, None], s * Wt, rcond=None)
    cov = np.linalg.inv((X * Wt[:, None]).T @ (X * Wt[:, None]))
    chi2 = float(np.sum(((X @ coef - s) / se) ** 2))
    return dict(a=float(coef[0]), b=float(coef[1]), da=float(np.sqrt(cov[0, 0])), db=float(np.sqrt(cov[1, 1])),
                chi2=chi2, dof=len(z) - 2)


def variogram(imgs, lags):
    """Correlation rho(d) of standardised residual images (NaN = missing) at pixel lag d,
    along rows and columns pooled: rho = 1 - gamma(d) / var."""
    num = np.zeros(len(lags))
    cnt = np.zeros(len(lags))
    var_s, var_n = 0.0, 0
    for R in imgs:
        ok = np.isfinite(R)
        var_s += np.sum(R[ok] ** 2)
        var_n += ok.sum()
        for li, d in enumerate(lags):
            for a, b in [(R[:, d:], R[:, :-d]), (R[d:, :], R[:-d, :])]:
                dd = a - b
                o = np.isfinite(dd)
                num[li] += 0.5 * np.sum(dd[o] ** 2)
                cnt[li] += o.sum()
    var = var_s / var_n
    return [float(1 - (num[i] / cnt[i]) / var) for i in range(len(lags))]


def section_B(caps, res, quick):
    rng = np.random.default_rng(RNG_SEED)
    res["B"] = {}
    edges = {"stray-room-942": [0.35, 0.75, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 5.0, 7.0],
             "record3d-door-handle": [0.12, 0.17, 0.2, 0.25, 0.3, 0.4, 0.6, 1.3]}
    gaps = [1, 10, 30, 60]
    main_gap = 30
    print("\n## B. Temporal consistency (frame i reprojected into frame j with the poses)\n")
    fitrows, gaprows, sigrows, lagrows = [], [], [], []
    for C in caps:
        rays = C.rays()
        normals_cache = {}

        def normals(j):
            if j not in normals_cache:
                normals_cache[j] = nslib.normals_from_depth(nslib.backproject(C.depth[j], rays))
            return normals_cache[j]

        step = 24 if not quick else 60
        resC = {"gaps": {}}
        main = None
        for gap in gaps:
            pairs = [(i, i + gap) for i in range(5, C.N - gap, step)]
            D = []
            for pi, (i, j) in enumerate(pairs):
                d = pair_residuals(C, i, j, rays, sub=1 if gap == main_gap else 2, normals_j=normals(j))
                d["pair"] = pi
                D.append(d)
            normals_cache.clear()
            topc = 2 if C.conf is not None else 3
            # per-pixel sigma (both frames same conf), /sqrt(2) for the difference of two frames
            per_conf = {}
            for k in ([2, 1, 0] if C.conf is not None else [3]):
                zz = np.concatenate([d["z"][(d["ci"] == k) & (d["cj"] == k) & (d["cosr"] > 0.5)] for d in D])
                xx = np.concatenate([d["dz"][(d["ci"] == k) & (d["cj"] == k) & (d["cosr"] > 0.5)] for d in D]) / np.sqrt(2)
                x0 = np.concatenate([d["dz0"][(d["ci"] == k) & (d["cj"] == k) & (d["cosr"] > 0.5)] for d in D]) / np.sqrt(2)
                gg = np.concatenate([np.full(((d["ci"] == k) & (d["cj"] == k) & (d["cosr"] > 0.5)).sum(), d["pair"])
                                     for d in D])
                nb = 100 if (gap == main_gap and not quick) else (30 if gap == main_gap else 0)
                per_conf[k] = dict(corrected=robust_bins(zz, xx, edges[C.name], gg, nb, rng),
                                   raw=robust_bins(zz, x0, edges[C.name], gg, 0, rng))
            rig = np.array([d["rigid_rms"] for d in D])
            xs = np.array([d["x"] for d in D])
            resC["gaps"][gap] = dict(npairs=len(D), dt_s=float(np.median(C.times[[p[1] for p in pairs]]
                                                                          - C.times[[p[0] for p in pairs]])),
                                     rigid_rms_mm_median=float(np.nanmedian(rig) * 1e3),
                                     rigid_rms_mm_p90=float(np.nanpercentile(rig, 90) * 1e3),
                                     scale_sd=float(np.std(xs[:, 6])), per_conf=per_conf)
            hb = per_conf[topc]["corrected"]
            sel_bins = [0.12, 0.2, 0.25] if C.conf is None else [1.0, 2.0, 3.0]
            cells = []
            for zl in sel_bins:
                b = [r for r in hb if r is not None and abs(r["z_lo"] - zl) < 1e-9]
                cells.append(f"{b[0]['z_lo']:g}-{b[0]['z_hi']:g}: {b[0]['sigma'] * 1e3:.2f}" if b else "")
            gaprows.append([C.name[:6], gap, f"{resC['gaps'][gap]['dt_s']:.2f}", len(D),
                            resC["gaps"][gap]["rigid_rms_mm_median"], resC["gaps"][gap]["rigid_rms_mm_p90"]] + cells)
            if gap == main_gap:
                main = (D, per_conf)
            log(f"  B {C.name} gap {gap}: {len(D)} pairs")
        D, per_conf = main
        fits = {}
        for k, pc in per_conf.items():
            for r in pc["corrected"]:
                if r is None:
                    continue
                sigrows.append([C.name[:6], CONF_NAMES[k][:6], f"{r['z_lo']:g}-{r['z_hi']:g}", r["n"], r["npairs"],
                                r["sigma"] * 1e3, r["se"] * 1e3, r["tail3"] * 100, r["bias"] * 1e3])
            fq, fl = fit_sigma(pc["corrected"], "quad"), fit_sigma(pc["corrected"], "lin")
            fits[k] = dict(quad=fq, lin=fl)
            for name, ff in [("a + b z^2", fq), ("a + b z", fl)]:
                if ff:
                    fitrows.append([C.name[:6], CONF_NAMES[k][:6], name, ff["a"] * 1e3, ff["da"] * 1e3,
                                    ff["b"] * 1e3, ff["db"] * 1e3, f"{ff['chi2']:.1f}/{ff['dof']}"])
        resC["fits"] = fits
        # spatial correlation of the standardised per-pixel error (top confidence, gap 30)
        topc = 2 if C.conf is not None else 3
        fq = fits[topc]["quad"]
        imgs = []
        for d in D:
            m = (d["ci"] == topc) & (d["cj"] == topc) & (d["cosr"] > 0.5)
            sd = fq["a"] + fq["b"] * d["z"] ** 2
            s = d["dz"] / sd / np.sqrt(2)
            m &= np.abs(s) < 5
            R = np.full((C.H, C.W), np.nan)
            R[d["v"][m], d["u"][m]] = s[m]
            R -= np.nanmean(R)
            imgs.append(R)
        # tails: zero-mean two-Gaussian mixture (EM) of the standardised per-frame error, pooled
        # over the depth range well covered; per-pair noise scale (robust sigma of each pair)
        zr = (0.75, 4.0) if C.conf is not None else (0.12, 0.4)
        us_, scl = [], []
        for d in D:
            m = (d["ci"] == topc) & (d["cj"] == topc) & (d["cosr"] > 0.5) & (d["z"] >= zr[0]) & (d["z"] < zr[1])
            u_ = d["dz"][m] / np.sqrt(2) / (fq["a"] + fq["b"] * d["z"][m] ** 2)
            us_.append(u_)
            if m.sum() >= 500:
                scl.append(nslib.robust_sigma(u_))
        u_ = np.concatenate(us_)
        u_ = u_[np.abs(u_) < 200]
        w1, s1, s2 = 0.9, 1.0, 5.0
        for _ in range(200):
            p1 = w1 * np.exp(-0.5 * (u_ / s1) ** 2) / s1
            p2 = (1 - w1) * np.exp(-0.5 * (u_ / s2) ** 2) / s2
            r1 = p1 / (p1 + p2 + 1e-300)
            w1 = r1.mean()
            s1 = np.sqrt(np.sum(r1 * u_ ** 2) / np.sum(r1))
            s2 = np.sqrt(np.sum((1 - r1) * u_ ** 2) / np.sum(1 - r1))
        scl = np.array(scl)
        resC["tails"] = dict(z_range=zr, n=int(u_.size), core_weight=float(w1), core_sigma=float(s1),
                             wide_sigma=float(s2), frac_gt5=float(np.mean(np.abs(u_) > 5)),
                             pct_abs=[float(v) for v in np.percentile(np.abs(u_), [50, 90, 99])],
                             pair_scale_median=float(np.median(scl)), pair_scale_p10=float(np.percentile(scl, 10)),
                             pair_scale_p90=float(np.percentile(scl, 90)), pair_scale_logsd=float(np.std(np.log(scl))),
                             npairs=int(len(scl)))
        lags = [1, 2, 3, 4, 6, 8, 12, 16, 24, 32, 48]
        rho = variogram(imgs, lags)
        from scipy.optimize import curve_fit

        def two_exp(d, w, l1, l2):
            return w * np.exp(-d / l1) + (1 - w) * np.exp(-d / l2)
        try:
            (w, l1, l2), _ = curve_fit(two_exp, np.array(lags, float), np.array(rho), p0=[0.3, 4.0, 60.0],
                                       bounds=([0, 0.3, 5], [1, 20, 500]))
        except RuntimeError:
            w = l1 = l2 = np.nan
        resC["spatial_corr"] = dict(lags_px=lags, rho=rho, fit_w_short=float(w), fit_L_short_px=float(l1),
                                    fit_L_long_px=float(l2))
        lagrows.append([C.name[:6]] + [f"{r:.2f}" for r in rho] +
                       [f"{w:.2f} exp(-d/{l1:.1f}) + {1 - w:.2f} exp(-d/{l2:.0f})"])
        res["B"][C.name] = resC
    print("Per-pixel error sigma(z) at gap 30 frames (0.5 s), both pixels of the same confidence,"
          " incidence < 60 deg, after the per-pair rigid+scale correction, divided by sqrt(2):\n")
    print(fmt_table(["capture", "conf", "z bin (m)", "points", "pairs", "sigma (mm)", "boot se (mm)",
                     "% beyond 3 sigma", "median (mm)"], sigrows))
    print("\nFits of sigma(z) to the table above (weighted by 1/se^2):\n")
    print(fmt_table(["capture", "conf", "model", "a (mm)", "+-", "b (mm/m^k)", "+-", "chi2/dof"], fitrows))
    tr = []
    for name, r in res["B"].items():
        t = r["tails"]
        tr.append([name[:6], f"{t['z_range'][0]:g}-{t['z_range'][1]:g}", t["n"], f"{t['pct_abs'][0]:.2f}",
                   f"{t['pct_abs'][1]:.2f}", f"{t['pct_abs'][2]:.1f}", f"{100 * t['frac_gt5']:.1f}",
                   f"{100 * t['core_weight']:.1f}", f"{t['core_sigma']:.2f}", f"{t['wide_sigma']:.1f}",
                   f"{t['pair_scale_median']:.2f} [{t['pair_scale_p10']:.2f}, {t['pair_scale_p90']:.2f}]",
                   f"{t['pair_scale_logsd']:.2f}"])
    print("\nShape of the top-confidence error, standardised by the a + b z^2 fit (u = error / sigma(z)):"
          " percentiles of |u|, two-Gaussian mixture (EM), and the spread of the per-pair noise scale:\n")
    print(fmt_table(["capture", "z range (m)", "points", "|u| p50", "p90", "p99", "% |u|>5", "core weight %",
                     "core sigma", "wide sigma", "per-pair scale median [p10, p90]", "sd of log scale"], tr))
    # combined fit over both captures (top confidence): a + b z^2 + c / z
    zz, ss, ee = [], [], []
    for name, r in res["B"].items():
        k = 2 if name.startswith("stray") else 3
        for b in r["gaps"][main_gap]["per_conf"][k]["corrected"]:
            if b is None or b["npairs"] < 5 or not np.isfinite(b["se"]) or (k == 3 and b["z_hi"] > 0.4):
                continue
            zz.append(b["z_med"])
            ss.append(b["sigma"])
            ee.append(max(b["se"], 0.03 * b["sigma"]))
    zz, ss, ee = map(np.array, (zz, ss, ee))
    X = np.stack([np.ones_like(zz), zz ** 2, 1 / zz], 1)
    cf = np.linalg.lstsq(X / ee[:, None], ss / ee, rcond=None)[0]
    cov = np.linalg.inv((X / ee[:, None]).T @ (X / ee[:, None]))
    chi2 = float(np.sum(((X @ cf - ss) / ee) ** 2))
    res["B_combined_fit"] = dict(a=float(cf[0]), b=float(cf[1]), c=float(cf[2]), se=np.sqrt(np.diag(cov)).tolist(),
                                 chi2=chi2, dof=len(zz) - 3)
    print(f"\nCombined top-confidence fit over both captures (Stray high 0.35-5 m, Record3D 0.12-0.4 m):"
          f" sigma = a + b z^2 + c / z with a = {cf[0] * 1e3:.2f} +- {np.sqrt(cov[0, 0]) * 1e3:.2f} mm,"
          f" b = {cf[1] * 1e3:.3f} +- {np.sqrt(cov[1, 1]) * 1e3:.3f} mm/m^2, c = {cf[2] * 1e3:.3f} +-"
          f" {np.sqrt(cov[2, 2]) * 1e3:.3f} mm m; chi2 {chi2:.1f}/{len(zz) - 3}")
    print("\nGap dependence (top confidence). 'rigid part' = robust rms, as a depth change, of the fitted"
          " per-pair rigid+scale correction (how far the two frames disagree as wholes); then the per-pixel"
          " sigma (mm) left after it, in three depth bins:\n")
    print(fmt_table(["capture", "gap (frames)", "dt (s)", "pairs", "rigid part median (mm)", "rigid part p90 (mm)",
                     "sigma bin 1", "sigma bin 2", "sigma bin 3"], gaprows))
    print("\nSpatial correlation rho(d) of the per-pixel error (gap 30, top confidence) at pixel lag d:\n")
    print(fmt_table(["capture"] + [f"d={d}" for d in lags] + ["fit (d in px)"], lagrows))


# ----------------------------------------------------------------------------------------
# C: world planes, per-frame offsets
# ----------------------------------------------------------------------------------------
def frame_points(C, f, sub=2, conf_min=2, depth_scale=1.0, min_cos=0.34):
    P = nslib.backproject(C.depth[f] * depth_scale, C._rays)
    N, vs, us = nslib.normals_sub(P, sub)
    Pc = P[vs][:, us]
    m = np.all(np.isfinite(N), -1) & (Pc[..., 2] > 0)
    if C.conf is not None:
        m &= C.conf[f][vs][:, us] >= conf_min
    Pc, N = Pc[m], N[m]
    cosi = np.abs(np.sum(N * Pc, -1)) / np.linalg.norm(Pc, axis=-1)
    keep = cosi > min_cos
    return Pc[keep] @ C.R[f].T + C.t[f], N[keep] @ C.R[f].T, Pc[keep]


def find_planes(C, frames, depth_scale=1.0, max_planes=8, min_support=2000):
    """Greedy: the most populated normal direction (8 deg cone), then the most populated 1 cm
    offset bin along it, inliers within 3 cm, least-squares refit; a plane within 10 deg and
    10 cm of an earlier one is dropped (same wall smeared)."""
    rng = np.random.default_rng(RNG_SEED)
    X, Nn = [], []
    for f in frames:
        a, b, _ = frame_points(C, f, sub=3, depth_scale=depth_scale)
        X.append(a)
        Nn.append(b)
    X, Nn = np.concatenate(X), np.concatenate(Nn)
    rem = np.ones(len(X), bool)
    planes = []
    for _ in range(4 * max_planes):
        idx = np.flatnonzero(rem)
        if len(idx) < min_support or len(planes) >= max_planes:
            break
        cand = Nn[rng.choice(idx, 300)]
        sub = rng.choice(idx, min(len(idx), 20000), replace=False)
        cnt = (np.abs(cand @ Nn[sub].T) > np.cos(np.radians(8))).sum(1)
        n0 = cand[np.argmax(cnt)]
        sel = idx[np.abs(Nn[idx] @ n0) > np.cos(np.radians(8))]
        d = X[sel] @ n0
        h, e = np.histogram(d, bins=np.arange(d.min(), d.max() + 0.02, 0.01))
        pk = e[np.argmax(h)] + 0.005
        inl = sel[np.abs(d - pk) < 0.03]
        rem[inl] = False
        if len(inl) < min_support:
            continue
        mu = X[inl].mean(0)
        _, _, Vt = np.linalg.svd(X[inl] - mu, full_matrices=False)
        n = Vt[2] * np.sign(Vt[2] @ n0)
        dd = float(n @ mu)
        if any(abs(n @ p[0]) > np.cos(np.radians(10)) and abs(dd - p[1] * np.sign(n @ p[0])) < 0.10 for p in planes):
            continue
        planes.append((n, dd, len(inl)))
    return planes


def lagged_rms(frames, vals, lags):
    idx = {f: i for i, f in enumerate(frames)}
    out = {}
    for lag in lags:
        d = [vals[idx[f + lag]] - vals[i] for i, f in enumerate(frames) if f + lag in idx]
        if len(d) >= 10:
            out[lag] = (float(np.sqrt(np.mean(np.square(d), axis=0).sum())), len(d))
    return out


def plane_observations(C, planes, frames, depth_scale):
    """Per frame and plane: inlier moments, median depth, and g = mean z (n . ray_z1) (the
    offset a depth scale error beta adds is beta * g)."""
    obs = []
    for f in frames:
        X, Nw, Pc = frame_points(C, f, sub=2, depth_scale=depth_scale)
        ray_w = (Pc / Pc[:, 2:3]) @ C.R[f].T
        for k, (n, d, _) in enumerate(planes):
            r = X @ n - d
            sel = (np.abs(r) < 0.05) & (np.abs(Nw @ n) > np.cos(np.radians(15)))
            if sel.sum() < 150:
                continue
            med = np.median(r[sel])
            sel &= np.abs(r - med) < 0.02
            if sel.sum() < 150:
                continue
            Y = X[sel]
            obs.append(dict(f=f, k=k, cnt=len(Y), s1=Y.sum(0), s2=Y.T @ Y, z=float(np.median(Pc[sel, 2])),
                            g=float(np.mean(Pc[sel, 2] * (ray_w[sel] @ n)))))
    # leave-one-frame-out plane per observation; offset = mean residual of the frame's inliers,
    # tilt = this frame's own plane normal against the LOO normal (2 tangent components, deg)
    for k, (n0, _, _) in enumerate(planes):
        ob = [o for o in obs if o["k"] == k]
        if len(ob) < 30:
            for o in ob:
                o["drop"] = True
            continue
        S1, S2, NT = sum(o["s1"] for o in ob), sum(o["s2"] for o in ob), sum(o["cnt"] for o in ob)
        t1 = np.cross(n0, [0.0, 0.0, 1.0] if abs(n0[2]) < 0.9 else [1.0, 0.0, 0.0])
        t1 /= np.linalg.norm(t1)
        t2 = np.cross(n0, t1)
        for o in ob:
            cnt = NT - o["cnt"]
            mu = (S1 - o["s1"]) / cnt
            w, V = np.linalg.eigh((S2 - o["s2"]) / cnt - np.outer(mu, mu))
            n = V[:, 0] * np.sign(V[:, 0] @ n0)
            muf = o["s1"] / o["cnt"]
            o["off"] = float(n @ (muf - mu))
            wf, Vf = np.linalg.eigh(o["s2"] / o["cnt"] - np.outer(muf, muf))
            nf = Vf[:, 0] * np.sign(Vf[:, 0] @ n)
            o["tilt"] = np.degrees(np.array([nf @ t1, nf @ t2]))
    return [o for o in obs if not o.get("drop")]


def fit_scale(C, obs, planes):
    """offset = c_plane + beta * g: one depth-vs-pose scale mismatch for the whole capture
    (equivalently a trajectory scale error); se by a 1 s block bootstrap."""
    ks = sorted(set(o["k"] for o in obs))
    A = np.stack([np.array([1.0 if o["k"] == k else 0.0 for o in obs]) for k in ks] +
                 [np.array([o["g"] for o in obs])], 1)
    y = np.array([o["off"] for o in obs])
    coef = np.linalg.lstsq(A, y, rcond=None)[0]
    rng = np.random.default_rng(RNG_SEED)
    blocks = np.floor(np.array([C.times[o["f"]] for o in obs])).astype(int)
    ub = np.unique(blocks)
    bs = []
    for _ in range(300):
        ii = np.concatenate([np.flatnonzero(blocks == b) for b in rng.choice(ub, len(ub))])
        bs.append(np.linalg.lstsq(A[ii], y[ii], rcond=None)[0][-1])
    e = y - A @ coef
    e0 = y - A[:, :-1] @ np.linalg.lstsq(A[:, :-1], y, rcond=None)[0]
    return dict(beta=float(coef[-1]), beta_se=float(np.std(bs)), rms_before_mm=float(np.sqrt(np.mean(e0 ** 2)) * 1e3),
                rms_after_mm=float(np.sqrt(np.mean(e ** 2)) * 1e3), n_obs=len(obs),
                g_range_m=float(np.ptp([o["g"] for o in obs])))


def section_C(caps, res, quick):
    res["C"] = {}
    rows, lagrows, scalerows, tiltrows, modelrows = [], [], [], [], []
    lags = [1, 3, 6, 15, 30, 60, 120]
    for C in caps:
        C._rays = C.rays()
        frames = list(range(0, C.N, 1 if not quick else 3))
        dt = float(np.median(np.diff(C.times)))
        # pass 1: as recorded; estimate the scale mismatch
        planes1 = find_planes(C, range(0, C.N, 10))
        obs1 = plane_observations(C, planes1, frames, 1.0)
        sc = fit_scale(C, obs1, planes1)
        beta = sc["beta"] if abs(sc["beta"]) > 3 * sc["beta_se"] else 0.0
        scalerows.append([C.name[:6], len(planes1), sc["n_obs"], f"{sc['g_range_m']:.2f}",
                          f"{sc['beta'] * 100:+.2f} +- {sc['beta_se'] * 100:.2f}",
                          sc["rms_before_mm"], sc["rms_after_mm"]])
        # pass 2: depth scaled by 1/(1+beta) (only where beta is significant), planes refound
        planes = find_planes(C, range(0, C.N, 10), depth_scale=1.0 / (1.0 + beta)) if beta else planes1
        obs = plane_observations(C, planes, frames, 1.0 / (1.0 + beta)) if beta else obs1
        resC = dict(scale_fit=sc, beta_applied=beta, planes=[dict(n=p[0].tolist(), d=p[1], support=p[2]) for p in planes],
                    per_plane={})
        for k, (n0, d0, _) in enumerate(planes):
            ob = [o for o in obs if o["k"] == k]
            if len(ob) < 30:
                continue
            fr = [o["f"] for o in ob]
            offs = np.array([o["off"] for o in ob])
            tilts = np.array([o["tilt"] for o in ob])
            lr = lagged_rms(fr, offs, lags)
            lt = lagged_rms(fr, tilts, lags)
            zs = [o["z"] for o in ob]
            # rms(L)^2 = 2 s_j^2 (jitter, short lags) + q * L dt (random walk); fit on L >= 6
            LL = np.array([a for a in lr if a >= 6], float)
            if len(LL) >= 2:
                yy = np.array([lr[int(a)][0] ** 2 for a in LL])
                X = np.stack([np.ones_like(LL), LL * dt], 1)
                cq = np.linalg.lstsq(X, yy, rcond=None)[0]
                X2 = np.stack([np.ones_like(LL), (LL * dt) ** 2], 1)
                cl = np.linalg.lstsq(X2, yy, rcond=None)[0]
                e_rw = float(np.sqrt(np.mean((X @ cq - yy) ** 2)))
                e_lin = float(np.sqrt(np.mean((X2 @ cl - yy) ** 2)))
                p = np.polyfit(np.log(LL * dt), np.log(np.sqrt(yy)), 1)
            else:
                cq = cl = [np.nan, np.nan]
                e_rw = e_lin = np.nan
                p = [np.nan, np.nan]
            short = min(lr) if lr else None
            # fast / slow split: slow = centred moving average over +-30 frames (1 s window)
            fa = np.array(fr)
            slow = np.array([offs[np.abs(fa - f) <= 30].mean() for f in fa])
            fast = offs - slow
            lf = lagged_rms(fr, fast, [1, 3, 6, 15])
            ls = lagged_rms(fr, slow, [60])
            fsd = float(fast.std())
            fac = {a: 1 - lf[a][0] ** 2 / (2 * fsd ** 2) for a in lf}
            slow_rate = ls[60][0] / (60 * dt) if 60 in ls else np.nan
            pp = dict(frames=len(ob), z_med=float(np.median(zs)), off_sd_mm=float(offs.std() * 1e3),
                      off_p5_p95_mm=[float(np.percentile(offs, 5) * 1e3), float(np.percentile(offs, 95) * 1e3)],
                      off_range_mm=float(np.ptp(offs) * 1e3), corr_z=float(np.corrcoef(offs, zs)[0, 1]),
                      lag_rms_mm={str(a): b[0] * 1e3 for a, b in lr.items()},
                      jitter_mm=(lr[short][0] / np.sqrt(2) * 1e3) if short else np.nan, jitter_lag=short,
                      rw_mm_per_sqrt_s=float(np.sqrt(max(cq[1], 0)) * 1e3), rw_fit_err=e_rw,
                      lin_drift_mm_s=float(np.sqrt(max(cl[1], 0)) * 1e3), lin_fit_err=e_lin,
                      power_law_exponent=float(p[0]), fast_sd_mm=fsd * 1e3,
                      fast_autocorr={str(a): float(v) for a, v in fac.items()},
                      slow_change_mm_per_s=float(slow_rate * 1e3),
                      tilt_rms_deg=float(np.sqrt(np.mean(np.sum(tilts ** 2, 1)))),
                      tilt_lag_rms_deg={str(a): b[0] for a, b in lt.items()})
            resC["per_plane"][k] = pp
            rows.append([C.name[:6], k, "(" + ", ".join(f"{v:+.2f}" for v in n0) + ")", len(ob), pp["z_med"],
                         pp["off_sd_mm"], f"{pp['off_p5_p95_mm'][0]:+.1f} / {pp['off_p5_p95_mm'][1]:+.1f}",
                         pp["corr_z"]])
            lagrows.append([C.name[:6], k] + [(f"{lr[a][0] * 1e3:.2f}" if a in lr else "") for a in lags])
            tiltrows.append([C.name[:6], k, pp["tilt_rms_deg"]] + [(f"{lt[a][0]:.3f}" if a in lt else "") for a in lags])
            modelrows.append([C.name[:6], k, pp["z_med"], pp["jitter_mm"], pp["fast_sd_mm"],
                              "/".join(f"{fac.get(a, np.nan):.2f}" for a in [1, 3, 6, 15]),
                              pp["slow_change_mm_per_s"], pp["rw_mm_per_sqrt_s"], pp["lin_drift_mm_s"],
                              "random walk" if e_rw < e_lin else "linear", f"{p[0]:.2f}"])
        res["C"][C.name] = resC
        log(f"  C {C.name}: {len(planes)} planes, {len(obs)} plane-frame observations")
    print("\n## C. Per-frame offsets of world planes (each frame against the plane fitted from all other frames)\n")
    print("Depth-vs-pose scale mismatch: offset = c_plane + beta * z (n . ray), over all planes and frames"
          " (beta > 0: depth too long for the trajectory, or trajectory too short):\n")
    print(fmt_table(["capture", "planes", "plane-frames", "spread of z(n.ray) (m)", "beta (%)",
                     "offset rms without beta (mm)", "with beta (mm)"], scalerows))
    print("\nPer-frame offsets after the scale mismatch is removed (where significant at 3 se):\n")
    print(fmt_table(["capture", "plane", "world normal", "frames", "median z (m)", "offset sd (mm)",
                     "p5 / p95 (mm)", "corr(offset, z)"], rows))
    print("\nRMS change of a plane's per-frame offset over a lag of L frames (mm; 60 fps, L=30 is 0.5 s):\n")
    print(fmt_table(["capture", "plane"] + [f"L={a}" for a in lags], lagrows))
    print("\nJitter = rms(shortest lag)/sqrt2. fast = offset minus its 1 s moving average (sd, autocorrelation"
          " at L = 1/3/6/15); slow = the moving average, rms change per second; random walk: rms(L)^2 = c + q L dt;"
          " linear: c + (v L dt)^2 (fits on L >= 6); exponent p of rms ~ (L dt)^p:\n")
    print(fmt_table(["capture", "plane", "median z (m)", "jitter (mm)", "fast sd (mm)", "fast autocorr",
                     "slow change (mm/s)", "random walk (mm/sqrt s)", "linear drift (mm/s)", "better fit",
                     "exponent p"], modelrows))
    print("\nPer-frame plane tilt (this frame's fitted normal vs the other frames'), rms and rms change over L"
          " frames (deg; depth-map tilt and rotation error combined):\n")
    print(fmt_table(["capture", "plane", "tilt rms"] + [f"L={a}" for a in lags], tiltrows))


# ----------------------------------------------------------------------------------------
# D: confidence, flying pixels, dropout
# ----------------------------------------------------------------------------------------
def pixel_features(C, f, rays, abs_thr=0.02, rel_thr=0.02):
    z = C.depth[f].astype(np.float64)
    H, W = z.shape
    valid = z > 0
    # discontinuity: a 4-neighbour step > abs + rel * z (the simulator's rule), or an invalid neighbour
    edge = np.zeros((H, W), bool)
    for a, b, sa, sb in [(z[:, 1:], z[:, :-1], (slice(None), slice(1, None)), (slice(None), slice(None, -1))),
                         (z[1:, :], z[:-1, :], (slice(1, None), slice(None)), (slice(None, -1), slice(None)))]:
        step = np.abs(a - b) > abs_thr + rel_thr * np.minimum(a, b)
        step |= (a > 0) != (b > 0)
        edge[sa] |= step
        edge[sb] |= step
    dist = ndimage.distance_transform_cdt(~edge, metric="chessboard") if edge.any() else np.full((H, W), 99)
    N = nslib.normals_from_depth(nslib.backproject(z, rays))
    cosi = np.abs(np.sum(N * rays, -1)) / np.linalg.norm(rays, axis=-1)
    inc = np.degrees(np.arccos(np.clip(cosi, 0, 1)))
    # side of the jump: foreground if nearer than the 5x5 local mid depth
    zmin = ndimage.minimum_filter(np.where(valid, z, np.inf), size=5)
    zmax = ndimage.maximum_filter(z, size=5)
    fg = (z - zmin) < (zmax - z)
    # flying pixels: within 2 px of an edge, off both surfaces extrapolated from 3-4 px away
    # along the axis with the larger depth change
    fly = np.zeros((H, W), bool)
    frac = np.full((H, W), np.nan)
    zp = np.pad(z, 4, mode="edge")
    best = np.zeros((H, W))
    zA_b = np.zeros((H, W))
    zB_b = np.zeros((H, W))
    for ax in (0, 1):
        def sh(k):
            return zp[4 + (k if ax == 0 else 0):4 + H + (k if ax == 0 else 0),
                      4 + (k if ax == 1 else 0):4 + W + (k if ax == 1 else 0)]
        zA = sh(-3) + 3 * (sh(-3) - sh(-4))
        zB = sh(3) + 3 * (sh(3) - sh(4))
        jump = np.abs(sh(-3) - sh(3))
        upd = jump > best
        best = np.where(upd, jump, best)
        zA_b = np.where(upd, zA, zA_b)
        zB_b = np.where(upd, zB, zB_b)
    tol = 0.01 + 0.01 * z
    near = (dist <= 2) & valid & (best > abs_thr + rel_thr * z)
    lo, hi = np.minimum(zA_b, zB_b), np.maximum(zA_b, zB_b)
    off_both = (np.abs(z - zA_b) > tol) & (np.abs(z - zB_b) > tol)
    fly = near & off_both & (z > lo) & (z < hi)
    outside = near & off_both & ~((z > lo) & (z < hi))
    frac = np.where(fly, (z - lo) / np.maximum(hi - lo, 1e-6), np.nan)
    return dict(z=z, valid=valid, dist=dist, inc=inc, fg=fg, fly=fly, outside=outside, near=near, frac=frac)


def section_D(caps, res, quick):
    res["D"] = {}
    zb = [0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5, 5.0, 6.0, 7.5]
    ib = [0, 15, 30, 45, 60, 70, 80, 90]
    db = [(0, 0), (1, 1), (2, 2), (3, 3), (4, 5), (6, 10), (11, 999)]
    rows_z, rows_i, rows_d, rows_zi, rows_f, rows_drop, rows_ez, rows_ns = [], [], [], [], [], [], [], []
    for C in caps:
        rays = C.rays()
        step = 4 if not quick else 12
        frames = range(0, C.N, step)
        acc = {k: [] for k in ["z", "conf", "dist", "inc", "fg", "fly", "outside", "near", "frac", "valid"]}
        for f in frames:
            F = pixel_features(C, f, rays)
            sub = (slice(None), slice(None))
            for k in ["z", "dist", "inc", "fg", "fly", "outside", "near", "frac", "valid"]:
                acc[k].append(F[k][sub].ravel())
            acc["conf"].append((C.conf[f] if C.conf is not None else np.full((C.H, C.W), 3, np.uint8)).ravel())
        A = {k: np.concatenate(v) for k, v in acc.items()}
        resC = dict(frames=len(frames), pixels=int(A["z"].size), invalid=int((~A["valid"]).sum()),
                    invalid_all_frames=int((C.depth == 0).sum()), pixels_all_frames=int(C.depth.size),
                    max_depth_m=float(C.depth.max()))
        rows_drop.append([C.name, C.N, C.depth.size, int((C.depth == 0).sum()), f"{C.depth[C.depth > 0].min():.3f}",
                          f"{C.depth.max():.3f}"])
        v = A["valid"]
        interior = v & (A["dist"] > 4) & np.isfinite(A["inc"])
        if C.conf is not None:
            conf = A["conf"]
            tot = np.bincount(conf[v], minlength=3) / v.sum()
            resC["conf_overall"] = tot.tolist()
            rows_z.append(["all", int(v.sum())] + [f"{x * 100:.1f}" for x in tot] + ["", "", "", ""])
            resC["conf_vs_z"] = []
            for a, b in zip(zb[:-1], zb[1:]):
                m = v & (A["z"] >= a) & (A["z"] < b)
                if m.sum() < 500:
                    continue
                p = np.bincount(conf[m], minlength=3) / m.sum()
                mi = m & interior & (A["inc"] < 45)
                pi = np.bincount(conf[mi], minlength=3) / max(mi.sum(), 1)
                resC["conf_vs_z"].append(dict(z_lo=a, z_hi=b, n=int(m.sum()), p=p.tolist(), n_interior=int(mi.sum()),
                                              p_interior=pi.tolist()))
                rows_z.append([f"{a:g}-{b:g}", int(m.sum())] + [f"{x * 100:.1f}" for x in p] +
                              [int(mi.sum())] + [f"{x * 100:.1f}" for x in pi])
            resC["conf_vs_inc"] = []
            for a, b in zip(ib[:-1], ib[1:]):
                m = interior & (A["inc"] >= a) & (A["inc"] < b)
                if m.sum() < 500:
                    continue
                p = np.bincount(conf[m], minlength=3) / m.sum()
                m2 = m & (A["z"] < 3.0)
                p2 = np.bincount(conf[m2], minlength=3) / max(m2.sum(), 1)
                resC["conf_vs_inc"].append(dict(inc_lo=a, inc_hi=b, n=int(m.sum()), p=p.tolist(), p_z_lt3=p2.tolist()))
                rows_i.append([f"{a}-{b}", int(m.sum())] + [f"{x * 100:.1f}" for x in p] + [int(m2.sum())] +
                              [f"{x * 100:.1f}" for x in p2])
            # joint z x incidence table of P(high), P(low) for interior pixels
            resC["conf_z_inc"] = []
            for a, b in zip(zb[:-1], zb[1:]):
                row = [f"{a:g}-{b:g}"]
                for ia, ibb in [(0, 30), (30, 60), (60, 75), (75, 90)]:
                    m = interior & (A["z"] >= a) & (A["z"] < b) & (A["inc"] >= ia) & (A["inc"] < ibb)
                    if m.sum() < 300:
                        row.append("")
                        continue
                    p = np.bincount(conf[m], minlength=3) / m.sum()
                    resC["conf_z_inc"].append(dict(z_lo=a, z_hi=b, inc_lo=ia, inc_hi=ibb, n=int(m.sum()), p=p.tolist()))
                    row.append(f"{p[2] * 100:.0f}/{p[1] * 100:.0f}/{p[0] * 100:.0f}")
                if any(row[1:]):
                    rows_zi.append(row)
        resC["edges"] = []
        for a, b in db:
            m = v & (A["dist"] >= a) & (A["dist"] <= b)
            if m.sum() < 200:
                continue
            r = dict(d_lo=a, d_hi=b, n=int(m.sum()), frac_pixels=float(m.sum() / v.sum()))
            row = [f"{a}" if a == b else (f"{a}-{b}" if b < 999 else f">={a}"), int(m.sum()), f"{100 * m.sum() / v.sum():.2f}"]
            if C.conf is not None:
                p = np.bincount(conf[m], minlength=3) / m.sum()
                r["p"] = p.tolist()
                row += [f"{x * 100:.1f}" for x in p]
                for side, sm in [("fg", A["fg"]), ("bg", ~A["fg"])]:
                    mm = m & sm
                    if b <= 2 and mm.sum() > 100:
                        r[f"p_low_{side}"] = float(np.mean(conf[mm] == 0))
                row += [f"{r['p_low_fg'] * 100:.1f}" if "p_low_fg" in r else "",
                        f"{r['p_low_bg'] * 100:.1f}" if "p_low_bg" in r else ""]
            else:
                row += ["", "", "", "", ""]
            if b <= 2:
                nm = m & A["near"]
                r["p_fly"] = float(A["fly"][m].mean())
                r["p_outside"] = float(A["outside"][m].mean())
                row += [f"{100 * r['p_fly']:.2f}", f"{100 * r['p_outside']:.2f}"]
                if C.conf is not None and A["fly"][m].sum() > 20:
                    r["fly_conf"] = (np.bincount(conf[m & A["fly"]], minlength=3) / (m & A["fly"]).sum()).tolist()
            else:
                row += ["", ""]
            resC["edges"].append(r)
            rows_d.append([C.name[:6]] + row)
        if C.conf is not None:
            # spatial coherence of the confidence map: P(right / lower neighbour has the same level)
            same = {}
            for k in range(3):
                num = den = 0
                for f in frames:
                    c = C.conf[f]
                    for a, b in [(c[:, :-1], c[:, 1:]), (c[:-1, :], c[1:, :])]:
                        m = a == k
                        num += int((b[m] == k).sum())
                        den += int(m.sum())
                same[k] = num / max(den, 1)
            resC["p_neighbour_same"] = [same[0], same[1], same[2]]
            rows_ns.append([C.name, f"{same[0] * 100:.1f}", f"{same[1] * 100:.1f}", f"{same[2] * 100:.1f}"])
            resC["edge_by_z"] = []
            for (a, b) in [(0, 0), (1, 1), (2, 2), (3, 5), (6, 10), (11, 999)]:
                row = [f"{a}" if a == b else (f"{a}-{b}" if b < 999 else f">={a}")]
                for za, zb2 in [(0, 2.5), (2.5, 4.0), (4.0, 8.0)]:
                    m = v & (A["dist"] >= a) & (A["dist"] <= b) & (A["z"] >= za) & (A["z"] < zb2)
                    if m.sum() < 300:
                        row.append("")
                        continue
                    pz = np.bincount(A["conf"][m], minlength=3) / m.sum()
                    resC["edge_by_z"].append(dict(d_lo=a, d_hi=b, z_lo=za, z_hi=zb2, n=int(m.sum()), p=pz.tolist()))
                    row.append(f"{pz[2] * 100:.0f}/{pz[1] * 100:.0f}/{pz[0] * 100:.0f}")
                rows_ez.append(row)
        fl = A["frac"][np.isfinite(A["frac"])]
        if fl.size:
            h, _ = np.histogram(fl, bins=np.linspace(0, 1, 6))
            resC["fly_frac_hist"] = (h / h.sum()).tolist()
            rows_f.append([C.name[:6], int(fl.size), f"{np.median(fl):.2f}"] + [f"{x * 100:.0f}" for x in h / h.sum()])
            if C.conf is not None:
                resC["fly_conf"] = (np.bincount(A["conf"][A["fly"]], minlength=3) / A["fly"].sum()).tolist()
        res["D"][C.name] = resC
        log(f"  D {C.name}: {len(frames)} frames")
    print("\n## D. Confidence, edges, flying pixels, dropout\n")
    print("Invalid (0 / NaN) depth pixels, all frames:\n")
    print(fmt_table(["capture", "frames", "pixels", "invalid", "min depth (m)", "max depth (m)"], rows_drop))
    print("\nstray-room-942 confidence fractions (%) vs depth; 'interior' = >4 px from a discontinuity and"
          " incidence < 45 deg:\n")
    print(fmt_table(["z bin (m)", "pixels", "low", "medium", "high", "interior px", "low", "medium", "high"], rows_z))
    print("\nstray-room-942 confidence (%) vs incidence angle (interior pixels, all depths; and depth < 3 m):\n")
    print(fmt_table(["incidence (deg)", "pixels", "low", "medium", "high", "px z<3m", "low", "medium", "high"], rows_i))
    print("\nstray-room-942 P(high)/P(medium)/P(low) in % by depth and incidence (interior pixels):\n")
    print(fmt_table(["z bin (m)", "0-30 deg", "30-60 deg", "60-75 deg", "75-90 deg"], rows_zi))
    print("\nBy Chebyshev distance to a depth discontinuity (4-neighbour step > 0.02 m + 0.02 z); flying ="
          " within 2 px, strictly between the two surfaces and > 1 cm + 1 % z off both (extrapolated from"
          " 3-4 px away); 'outside' = off both surfaces but not between them:\n")
    print(fmt_table(["capture", "edge dist (px)", "pixels", "% of px", "low %", "medium %", "high %",
                     "low % (fg side)", "low % (bg side)", "flying %", "outside %"], rows_d))
    print("\nConfidence map coherence: P(4-neighbour has the same level | level), %:\n")
    print(fmt_table(["capture", "low", "medium", "high"], rows_ns))
    print("\nstray-room-942 P(high)/P(medium)/P(low) in % by edge distance (px) and depth (all incidences):\n")
    print(fmt_table(["edge dist (px)", "z < 2.5 m", "2.5-4 m", ">= 4 m"], rows_ez))
    print("\nWhere flying pixels lie between the surfaces, t = (z - z_near) / (z_far - z_near), % per fifth:\n")
    print(fmt_table(["capture", "flying px", "median t", "0-0.2", "0.2-0.4", "0.4-0.6", "0.6-0.8", "0.8-1"], rows_f))


# ----------------------------------------------------------------------------------------
# R: pose rotation against the gyro (Stray's imu.csv)
# ----------------------------------------------------------------------------------------
def section_R(C, folder, res):
    """Rotation rate from consecutive poses vs the gyro (imu.csv alpha_*, rad/s): fit the
    gyro-to-camera rotation, a constant bias and a time offset; then integrate the gyro over
    windows of L frames and compare with the poses' relative rotation."""
    from scipy.spatial.transform import Rotation as Rot
    path = os.path.join(folder, "imu.csv")
    if not os.path.exists(path):
        return
    imu = np.loadtxt(path, delimiter=",", skiprows=1)
    odo = np.loadtxt(os.path.join(folder, "odometry.csv"), delimiter=",", skiprows=1)
    tim = odo[:, 0][-C.N:]
    ti, gyro = imu[:, 0], imu[:, 4:7]
    Rs = Rot.from_matrix(C.R)
    dt = np.diff(tim)
    w_pose = (Rs[:-1].inv() * Rs[1:]).as_rotvec() / dt[:, None]
    tm = 0.5 * (tim[:-1] + tim[1:])
    best = None
    for shift in np.arange(-0.020, 0.0201, 0.001):
        g = np.stack([np.interp(tm + shift, ti, gyro[:, k]) for k in range(3)], 1)
        U, _, Vt = np.linalg.svd((w_pose - w_pose.mean(0)).T @ (g - g.mean(0)))
        Rg = U @ np.diag([1, 1, np.sign(np.linalg.det(U @ Vt))]) @ Vt
        b = w_pose.mean(0) - Rg @ g.mean(0)
        r = float(np.sqrt(np.mean(np.sum((w_pose - g @ Rg.T - b) ** 2, 1))))
        if best is None or r < best[0]:
            best = (r, shift, Rg, b)
    r, shift, Rg, b = best
    tf = np.arange(tim[0], tim[-1] + 1e-9, 0.0005)
    gf = np.stack([np.interp(tf + shift, ti, gyro[:, k]) for k in range(3)], 1) @ Rg.T + b
    inc = Rot.from_rotvec(gf[:-1] * np.diff(tf)[:, None])
    mats = [np.eye(3)]
    M = np.eye(3)
    for A in inc.as_matrix():
        M = M @ A
        mats.append(M)
    Q = Rot.from_matrix(np.array(mats)[np.clip(np.searchsorted(tf, tim), 0, len(tf) - 1)])
    out = dict(shift_s=float(shift), rate_rms_err_deg_s=float(np.degrees(r)), bias_deg_s=np.degrees(b).tolist(),
               R_gyro_to_cam=np.round(Rg, 3).tolist(), pose_rate_rms_deg_s=float(np.degrees(np.sqrt(np.mean(np.sum(w_pose ** 2, 1))))),
               lags={})
    rows = []
    for L in [1, 3, 6, 15, 30, 60, 120]:
        a = np.degrees(((Rs[:-L].inv() * Rs[L:]).inv() * (Q[:-L].inv() * Q[L:])).magnitude())
        out["lags"][str(L)] = dict(rms_deg=float(np.sqrt(np.mean(a ** 2))), p95_deg=float(np.percentile(a, 95)))
        rows.append([L, f"{L * np.median(dt):.2f}", len(a), f"{np.sqrt(np.mean(a ** 2)):.4f}", f"{np.percentile(a, 95):.4f}"])
    res["R"] = {C.name: out}
    print("\n## R. Pose rotation vs gyro (stray-room-942 imu.csv)\n")
    print(f"gyro-to-camera rotation {out['R_gyro_to_cam']}, time offset {shift * 1e3:+.0f} ms, bias "
          f"{', '.join(f'{v:+.3f}' for v in out['bias_deg_s'])} deg/s; rotation-rate rms error "
          f"{out['rate_rms_err_deg_s']:.2f} deg/s (pose rate rms {out['pose_rate_rms_deg_s']:.1f} deg/s)\n")
    print(fmt_table(["lag L (frames)", "dt (s)", "windows", "rms angle pose vs gyro (deg)", "p95 (deg)"], rows))



# ----------------------------------------------------------------------------------------
def latency_check(C, res):
    """Depth-pose time offset: median per-pair robust residual (gap 30, top confidence, no
    correction) when the poses are interpolated at t + delta."""
    from scipy.spatial.transform import Rotation as Rot, Slerp
    sl = Slerp(C.times, Rot.from_matrix(C.R))
    rays = C.rays()
    pairs = [(i, i + 30) for i in range(40, C.N - 31, 40)]
    out = {}
    R0, t0 = C.R.copy(), C.t.copy()
    for dms in [-20, -10, 0, 10, 20]:
        tq = np.clip(C.times + dms * 1e-3, C.times[0], C.times[-1])
        C.R = sl(tq).as_matrix()
        C.t = np.stack([np.interp(tq, C.times, t0[:, k]) for k in range(3)], -1)
        vals = []
        for i, j in pairs:
            d = pair_residuals(C, i, j, rays, sub=3, fit=False)
            topc = 2 if C.conf is not None else 3
            m = (d["ci"] == topc) & (d["cj"] == topc) & (np.abs(d["dz0"]) < 0.1)
            vals.append(nslib.robust_sigma(d["dz0"][m]))
        out[dms] = float(np.median(vals) * 1e3)
    C.R, C.t = R0, t0
    res.setdefault("latency", {})[C.name] = out
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=nslib.DEFAULT_DATA)
    ap.add_argument("--json", default=None, help="also write all numbers to this JSON file")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--sections", default="ABLRCD")
    args = ap.parse_args()
    t0 = time.time()
    caps = [nslib.load_stray(os.path.join(args.data, "stray-room-942")),
            nslib.load_record3d(os.path.join(args.data, "record3d-door-handle"))]
    res = {"captures": {}}
    print("# ScanForge LiDAR noise study (tools/noise_study/measure.py)\n")
    for C in caps:
        fx, fy, cx, cy = C.K[0, 0], C.K[1, 1], C.K[0, 2], C.K[1, 2]
        res["captures"][C.name] = dict(frames=C.N, size=[C.W, C.H], K=[fx, fy, cx, cy],
                                       duration_s=float(C.times[-1]), notes=C.notes,
                                       path_m=float(np.sum(np.linalg.norm(np.diff(C.t, axis=0), axis=1))))
        print(f"- {C.name}: {C.N} frames {C.W}x{C.H}, {C.times[-1]:.1f} s, camera path "
              f"{res['captures'][C.name]['path_m']:.2f} m, fx={fx:.2f} fy={fy:.2f} cx={cx:.2f} cy={cy:.2f}; "
              + "; ".join(C.notes))
    log(f"loaded in {time.time() - t0:.1f} s")
    quick = args.quick
    if "A" in args.sections:
        section_A(caps, {"stray-room-942": 4 if not quick else 12, "record3d-door-handle": 3 if not quick else 9}, res)
        log(f"A done {time.time() - t0:.1f} s")
    if "B" in args.sections:
        section_B(caps, res, quick)
        log(f"B done {time.time() - t0:.1f} s")
    if "L" in args.sections:
        print("\n## Depth-pose time offset check (median robust residual in mm, gap 30, no correction)\n")
        rows = []
        for C in caps:
            o = latency_check(C, res)
            rows.append([C.name] + [f"{o[k]:.2f}" for k in sorted(o)])
        print(fmt_table(["capture"] + [f"{k:+d} ms" for k in [-20, -10, 0, 10, 20]], rows))
        log(f"L done {time.time() - t0:.1f} s")
    if "R" in args.sections:
        section_R(caps[0], os.path.join(args.data, "stray-room-942"), res)
        log(f"R done {time.time() - t0:.1f} s")
    if "C" in args.sections:
        section_C(caps, res, quick)
        log(f"C done {time.time() - t0:.1f} s")
    if "D" in args.sections:
        section_D(caps, res, quick)
        log(f"D done {time.time() - t0:.1f} s")
    print(f"\n(total run time {time.time() - t0:.0f} s)")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(res, fh, indent=1, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o))


if __name__ == "__main__":
    main()
