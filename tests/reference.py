"""An independent float64 numpy renderer written straight from docs/conventions.md's conventions.

It shares no code with the kernels: the oracle for the naive renderer on
small cases (the other renderers are checked against naive).
"""

from __future__ import annotations

import numpy as np


def rays(cam):
    nu, nv = cam.views
    W, H = cam.view_size
    w, h = cam.half_window
    f, r, u = cam.forward, cam.right, cam.true_up
    bx, by = cam.baseline
    j, i, y, x = np.meshgrid(
        np.arange(nv), np.arange(nu), np.arange(H), np.arange(W), indexing="ij"
    )
    c = (
        cam.center
        + ((i - (nu - 1) / 2) * bx)[..., None] * r
        - ((j - (nv - 1) / 2) * by)[..., None] * u
    )
    a = (2 * (x + 0.5) / W - 1) * w
    b = (1 - 2 * (y + 0.5) / H) * h
    target = cam.center + cam.focus * f + a[..., None] * r + b[..., None] * u
    d = target - c
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    return c, d


def trilinear(data, q):
    nz, ny, nx = data.shape
    n = np.array([nx, ny, nz])
    cell = np.clip(np.floor(q), 0, n - 2).astype(int)
    f = q - cell
    out = 0.0
    for dz in (0, 1):
        for dy in (0, 1):
            for dx in (0, 1):
                wgt = (
                    (f[..., 0] if dx else 1 - f[..., 0])
                    * (f[..., 1] if dy else 1 - f[..., 1])
                    * (f[..., 2] if dz else 1 - f[..., 2])
                )
                out = out + wgt * data[cell[..., 2] + dz, cell[..., 1] + dy, cell[..., 0] + dx]
    return out


def tf_lookup(tf, v):
    lo, hi = tf.value_range
    table = tf.table.astype(np.float64)
    n = len(table)
    u = np.clip((v - lo) / (hi - lo), 0, 1)
    x = u * (n - 1)
    i = np.minimum(np.floor(x).astype(int), n - 2)
    fr = (x - i)[..., None]
    return table[i] + fr * (table[i + 1] - table[i])


def render(volume, cam, tf, step=None, ref_step=None, ert=1.0, shading=None):
    data = volume.data.astype(np.float64)
    spacing, origin = volume.spacing, volume.origin
    step = 0.5 * spacing.min() if step is None else step
    ref_step = spacing.min() if ref_step is None else ref_step
    n = np.array(volume.dims)
    o, d = rays(cam)
    acc = np.zeros(o.shape[:-1] + (4,))
    kmax = (
        int(
            np.ceil(
                (np.linalg.norm(o - volume.center, axis=-1).max() + np.linalg.norm(volume.extent))
                / step
            )
        )
        + 2
    )
    for k in range(kmax):
        q = (o + (k * step) * d - origin) / spacing
        inside = np.all((q >= 0) & (q <= n - 1), axis=-1) & (acc[..., 3] < ert)
        if not inside.any():
            continue
        qi = q[inside]
        with np.errstate(invalid="ignore"):
            v = trilinear(data, qi)
        ok = np.isfinite(v)
        c = tf_lookup(tf, np.where(ok, v, 0.0))
        alpha = 1 - (1 - c[:, 3]) ** (step / ref_step)
        alpha[~ok] = 0.0
        rgb = c[:, :3]
        if shading is not None:
            ka, kd, ks, sh = shading
            g = np.zeros_like(qi)
            for a in range(3):
                e = np.zeros(3)
                e[a] = 1.0
                hi = np.clip(qi + e, 0, n - 1)
                lo = np.clip(qi - e, 0, n - 1)
                with np.errstate(invalid="ignore"):
                    g[:, a] = (trilinear(data, hi) - trilinear(data, lo)) / (2 * spacing[a])
            glen = np.linalg.norm(g, axis=-1)
            with np.errstate(invalid="ignore", divide="ignore"):
                ndl = np.abs(np.sum(g * d[inside], axis=-1)) / glen
            ndl = np.where((glen > 0) & np.isfinite(ndl), np.minimum(ndl, 1.0), 1.0)
            rgb = np.clip(rgb * (ka + kd * ndl)[:, None] + (ks * ndl**sh)[:, None], 0, 1)
        a_prev = acc[inside, 3]
        wgt = (1 - a_prev) * alpha
        upd = acc[inside]
        upd[:, :3] += wgt[:, None] * rgb
        upd[:, 3] += wgt
        acc[inside] = upd
    return acc.astype(np.float32)
