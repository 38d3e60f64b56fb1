"""A peer renderer in the same run: VTK's CPU ray caster, one light-field view after another.

This is how VTK's Looking Glass module, ParaView and 3D Slicer make a quilt:
``vtkFixedPointVolumeRayCastMapper`` renders every view of the rig in turn,
each a full single-view ray cast. ``render_views_vtk`` reproduces lfdvr's rig
(docs/conventions.md's camera: parallel cameras on a plane sharing one window on the
focal plane) with one vtkCamera per view and an off-axis frustum, so the two
renderers' images can be compared pixel for pixel and timed side by side.

Camera match. View (i, j) sits at ``c = center + dx r + dy u`` with
``dx = (i - (nu-1)/2) bx`` and ``dy = -(j - (nv-1)/2) by``; it looks along
the rig's forward ``f`` (parallel views, not toe-in) and sees the shared
window, centred at ``center + focus f`` with half-size ``(w, h)``. Relative
to the view's own axis that window is displaced by ``(-dx, -dy)``. vtkCamera's
perspective frustum spans ``[(cx - 1) w, (cx + 1) w] x [(cy - 1) h, (cy + 1) h]``
at the focal distance for a window centre ``(cx, cy)`` (vtkCamera::
ComputeProjectionTransform), so ``SetWindowCenter(-dx / w, -dy / h)`` with
``SetViewAngle(fov_y)`` gives lfdvr's rays. What remains different is VTK's:
its pixel grid (its images are magnified by a fraction of a pixel towards the
edges, at any resolution), its samples (spaced by ``step`` from where each
ray enters the volume, not at global ``t = k step``), its 15-bit fixed-point
TF tables and weights, and the 8-bit framebuffer the images are read from.
tests/test_vtk_peer.py measures all of it against lfdvr.
"""

from __future__ import annotations

import functools
import os
import re
import statistics
import subprocess
import sys
import time

import numpy as np

from .._camera import LightFieldCamera
from .._transfer import TransferFunction
from .._volume import Volume

#: The fixed-point caster stops a ray once its remaining opacity (15-bit fixed
#: point, 0x7fff = 1) falls below 0xff (VTKKWRCHelper_CompositeColorAndCheck-
#: EarlyTermination), i.e. at accumulated alpha >= 1 - 255/32767 = 0.9922.
VTK_ERT = 1.0 - 255.0 / 32767.0

INSTALL_HINT = "pip install 'lfdvr[peer]' (VTK >= 9.3)"


def _vtk():
    """The VTK classes used here; EGL offscreen unless the caller chose a window class."""
    # Read when the first render window is made: headless machines need EGL.
    os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    import vtkmodules.vtkRenderingOpenGL2  # noqa: F401  (registers the OpenGL render window)
    import vtkmodules.vtkRenderingVolumeOpenGL2  # noqa: F401  (the mapper's image display helper)
    from vtkmodules import vtkCommonCore, vtkCommonDataModel, vtkRenderingCore, vtkRenderingVolume
    from vtkmodules.util import numpy_support

    return dict(
        FloatArray=vtkCommonCore.vtkFloatArray,
        ImageData=vtkCommonDataModel.vtkImageData,
        Piecewise=vtkCommonDataModel.vtkPiecewiseFunction,
        ColorTF=vtkRenderingCore.vtkColorTransferFunction,
        VolumeProperty=vtkRenderingCore.vtkVolumeProperty,
        Volume=vtkRenderingCore.vtkVolume,
        Renderer=vtkRenderingCore.vtkRenderer,
        RenderWindow=vtkRenderingCore.vtkRenderWindow,
        Mapper=vtkRenderingVolume.vtkFixedPointVolumeRayCastMapper,
        Version=vtkCommonCore.vtkVersion,
        np=numpy_support,
    )


@functools.lru_cache(maxsize=1)
def available() -> str | None:
    """None when VTK imports and renders offscreen; otherwise why not (with the install hint)."""
    try:
        _vtk()
    except ImportError as exc:
        return f"VTK is not installed or incomplete ({exc}); {INSTALL_HINT}"
    # A failing OpenGL context can crash the process (a segfault with no X
    # display, say), so the first render is tried in a child process.
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    env = dict(
        os.environ, PYTHONPATH=os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH")) if p)
    )  # this lfdvr, installed or not
    probe = [sys.executable, "-c", "import lfdvr.bench.vtk_peer as m; m._probe()"]
    try:
        proc = subprocess.run(probe, capture_output=True, text=True, timeout=120, env=env)
    except subprocess.TimeoutExpired:
        return f"VTK's offscreen probe hung for 120 s (broken OpenGL driver?); {INSTALL_HINT}"
    if proc.returncode != 0:
        rc = proc.returncode
        why = f"the probe crashed with signal {-rc}" if rc < 0 else f"the probe exited with {rc}"
        lines = [ln for ln in re.sub(r"\x1b\[[0-9;]*m", "", proc.stderr).splitlines() if ln.strip()]
        if lines:
            why += f"; last message: {lines[-1].strip()}"
        return (
            f"VTK cannot render offscreen here ({why}); it needs EGL or a display "
            f"(VTK_DEFAULT_OPENGL_WINDOW selects the window class); {INSTALL_HINT}"
        )
    return None


def _probe() -> None:
    """A 4^3 cube through an 8 x 8 view; exits non-zero unless it shows up opaque."""
    data = np.zeros((4, 4, 4), np.float32)
    data[1:3, 1:3, 1:3] = 1.0
    tf = TransferFunction.ramp((0.0, 1.0), opacity=1.0)
    cam = LightFieldCamera((1.5, 1.5, 8.0), (1.5, 1.5, 1.5), view_size=(8, 8))
    images, _ = render_views_vtk(Volume(data), tf, cam, step=0.5, warmup=False)
    if not images[..., 3].max() > 0.5:
        sys.exit("VTK rendered an empty image offscreen")


def _vtk_image(vtk, volume: Volume):
    img = vtk["ImageData"]()
    img.SetDimensions(*volume.dims)  # (nx, ny, nz): VTK's x-fastest order is numpy's C order
    img.SetSpacing(*volume.spacing)
    img.SetOrigin(*volume.origin)
    data = volume.data
    if data.dtype == np.float16:  # VTK has no half type
        data = data.astype(np.float32)
    scalars = vtk["np"].numpy_to_vtk(data.reshape(-1), deep=True)
    img.GetPointData().SetScalars(scalars)
    return img


def _vtk_property(vtk, tf: TransferFunction, ref_step: float):
    """Colour and opacity functions through the TF's entries: both interpolate linearly."""
    lo, hi = tf.value_range
    n = len(tf.table)
    color, opacity = vtk["ColorTF"](), vtk["Piecewise"]()
    for k, (r, g, b, a) in enumerate(tf.table.astype(np.float64)):
        v = lo + (hi - lo) * k / (n - 1)
        color.AddRGBPoint(v, r, g, b)
        opacity.AddPoint(v, a)
    # Values outside (lo, hi) take the end entries, as lfdvr's clamp does.
    color.ClampingOn()
    opacity.ClampingOn()
    prop = vtk["VolumeProperty"]()
    prop.SetColor(color)
    prop.SetScalarOpacity(opacity)
    prop.SetScalarOpacityUnitDistance(ref_step)  # the table's alpha is per ref_step, as in lfdvr
    prop.SetInterpolationTypeToLinear()
    prop.ShadeOff()
    return prop


def render_views_vtk(
    volume: Volume,
    tf: TransferFunction,
    camera: LightFieldCamera,
    step=None,
    ref_step=None,
    threads: int | None = None,
    warmup: bool = True,
):
    """Every view of `camera` with vtkFixedPointVolumeRayCastMapper, one after another.

    Returns (images, seconds_per_view): images float32 (nv, nu, H, W, 4),
    premultiplied RGBA with y = 0 the top row (lfdvr's layout, read back from
    an 8-bit RGBA framebuffer), and the wall time of each view's Render() plus
    readback. `step` and `ref_step` default as in `lfdvr.render`. `threads`
    None keeps VTK's default (all cores); the count used is in
    `render_views_vtk.last_threads`. With `warmup`, one untimed render first
    builds VTK's per-volume tables (space-leaping min/max, TF tables).
    """
    vtk = _vtk()
    smallest = float(volume.spacing.min())
    step = 0.5 * smallest if step is None else float(step)
    ref_step = smallest if ref_step is None else float(ref_step)
    nu, nv = camera.views
    W, H = camera.view_size
    w, h = camera.half_window

    mapper = vtk["Mapper"]()
    mapper.SetInputData(_vtk_image(vtk, volume))
    mapper.SetBlendModeToComposite()
    mapper.AutoAdjustSampleDistancesOff()  # else VTK coarsens steps to meet a frame rate
    mapper.SetSampleDistance(step)
    mapper.SetImageSampleDistance(1.0)  # one ray per pixel
    if threads is not None:
        mapper.SetNumberOfThreads(int(threads))
    actor = vtk["Volume"]()
    actor.SetMapper(mapper)
    actor.SetProperty(_vtk_property(vtk, tf, ref_step))

    ren = vtk["Renderer"]()
    ren.AddVolume(actor)
    ren.SetBackground(0.0, 0.0, 0.0)
    ren.SetBackgroundAlpha(0.0)  # transparent, so the framebuffer holds premultiplied RGBA
    win = vtk["RenderWindow"]()
    win.SetOffScreenRendering(1)
    win.SetAlphaBitPlanes(1)
    win.SetMultiSamples(0)
    win.AddRenderer(ren)
    win.SetSize(W, H)

    vcam = ren.GetActiveCamera()
    vcam.SetViewAngle(camera.fov_y)  # vertical, like lfdvr's fov_y
    f, r, u = camera.forward, camera.right, camera.true_up
    bx, by = camera.baseline
    buf = vtk["FloatArray"]()

    def render(i, j):
        dx = (i - (nu - 1) / 2.0) * bx
        dy = -(j - (nv - 1) / 2.0) * by
        pos = camera.center + dx * r + dy * u
        vcam.SetPosition(*pos)
        vcam.SetFocalPoint(*(pos + camera.focus * f))  # parallel views: no toe-in
        vcam.SetViewUp(*u)
        vcam.SetWindowCenter(-dx / w, -dy / h)  # the shared window, seen off-axis
        ren.ResetCameraClippingRange()
        win.Render()
        win.GetRGBAPixelData(0, 0, W - 1, H - 1, 0, buf)
        return vtk["np"].vtk_to_numpy(buf).reshape(H, W, 4)[::-1]  # OpenGL rows are bottom-up

    if warmup:
        render(0, 0)
    images = np.empty((nv, nu, H, W, 4), np.float32)
    seconds = []
    for j in range(nv):
        for i in range(nu):
            t0 = time.perf_counter()
            images[j, i] = render(i, j)
            seconds.append(time.perf_counter() - t0)
    render_views_vtk.last_threads = mapper.GetNumberOfThreads()
    win.Finalize()
    return images, seconds


render_views_vtk.last_threads = None


def looking_glass_portrait_rig(
    volume: Volume, views=48, view_size=(420, 560), fov_y=14.0, view_cone=40.0, margin=1.1
) -> LightFieldCamera:
    """A horizontal-only rig as a Looking Glass Portrait shows it (8 x 6 quilt of 420 x 560).

    The camera stands on the volume's +z side at the distance where the
    window's narrow (horizontal) side spans the domain with `margin`; the
    outer views see the focal point `view_cone` degrees apart, the device's
    view cone (Looking Glass's HoloPlay rigs space cameras evenly in angle;
    evenly in position, as here, differs by a few per cent at 40 degrees).
    """
    W, H = view_size
    half_w = margin * 0.5 * float(volume.extent[:2].max())
    half_h = half_w * H / W
    distance = half_h / np.tan(np.radians(fov_y) / 2.0)
    spread = 2.0 * distance * np.tan(np.radians(view_cone) / 2.0)
    center = volume.center + np.array([0.0, 0.0, distance])
    return LightFieldCamera(
        center,
        volume.center,
        up=(0.0, 1.0, 0.0),
        views=(views, 1),
        view_size=view_size,
        fov_y=fov_y,
        baseline=(spread / max(views - 1, 1), 0.0),
    )


def compare(a: np.ndarray, b: np.ndarray) -> dict:
    """Max and mean |a - b| (all channels), mean |alpha difference| and alpha correlation."""
    a, b = a.reshape(-1, *a.shape[-3:]), b.reshape(-1, *b.shape[-3:])
    worst = total = total_alpha = 0.0
    for va, vb in zip(a, b):  # view by view: a full quilt's float64 difference is 360 MB
        d = np.abs(va.astype(np.float64) - vb)
        worst = max(worst, d.max())
        total += d.sum()
        total_alpha += d[..., 3].sum()
    aa, ba = a[..., 3].ravel(), b[..., 3].ravel()
    corr = float(np.corrcoef(aa, ba)[0, 1]) if aa.std() > 0 and ba.std() > 0 else float("nan")
    n = a[..., 3].size
    return dict(
        max_abs_diff=float(worst),
        mean_abs_diff=float(total / (4 * n)),
        mean_abs_alpha_diff=float(total_alpha / n),
        alpha_correlation=corr,
    )


def bench_quilt(
    size=256,
    t=0.5,
    views=48,
    view_size=(420, 560),
    columns=8,
    rows=6,
    step=None,
    ert=VTK_ERT,
    brick_size=None,
    out=None,
    lfdvr_method="bricked",
) -> dict:
    """VTK's fixed-point caster against lfdvr on a Looking Glass Portrait quilt, side by side.

    A `size`^3 float32 supernova (time `t`), the rig of
    `looking_glass_portrait_rig`, one step for both (default half a voxel),
    the 'fire' TF, no shading. lfdvr renders with `ert` = VTK's own early
    termination threshold (VTK_ERT), so both stop rays at the same opacity.
    With `out`, both quilts are written there as Looking Glass PNGs.
    """
    from .. import scenes
    from .._core import max_threads
    from .._render import render
    from ..io.writers import write_quilt

    reason = available()
    if reason:
        raise RuntimeError(reason)
    vol = scenes.supernova(size, t=t)
    tf = TransferFunction.preset("fire", (0.0, 1.0))
    cam = looking_glass_portrait_rig(vol, views, view_size)
    step = 0.5 * float(vol.spacing.min()) if step is None else float(step)

    vtk_images, per_view = render_views_vtk(vol, tf, cam, step=step)
    vtk_threads = render_views_vtk.last_threads
    # An untimed warm-up, as VTK's: the brick renderer keeps its sub-buffer
    # pages for the next render (what a stream or an interactive viewer sees).
    render(vol, cam, tf, method=lfdvr_method, step=step, ert=ert, brick_size=brick_size)
    t0 = time.perf_counter()
    lf = render(vol, cam, tf, method=lfdvr_method, step=step, ert=ert, brick_size=brick_size)
    t_lfdvr = time.perf_counter() - t0

    result = dict(
        scene=f"supernova {size}^3 float32 t={t}",
        views=f"{views}x1 ({columns}x{rows} quilt)",
        view_size=list(view_size),
        step=step,
        ert=ert,
        vtk_version=_vtk()["Version"].GetVTKVersion(),
        vtk_threads=vtk_threads,
        vtk_seconds_total=float(sum(per_view)),
        vtk_seconds_per_view_median=statistics.median(per_view),
        lfdvr_method=lfdvr_method,
        lfdvr_brick_size=lf.stats.get("brick_size"),
        lfdvr_threads=max_threads(),
        lfdvr_seconds_total=t_lfdvr,
        lfdvr_seconds_render=lf.stats.get("t_render"),
        lfdvr_samples=lf.stats.get("samples"),
    )
    result["vtk_over_lfdvr"] = result["vtk_seconds_total"] / t_lfdvr
    result.update(compare(vtk_images, lf.images))
    if out is not None:
        os.makedirs(out, exist_ok=True)
        result["quilts"] = [
            write_quilt(
                vtk_images, os.path.join(out, "vtk_fixedpoint"), columns=columns, rows=rows
            ),
            write_quilt(
                lf.images, os.path.join(out, f"lfdvr_{lfdvr_method}"), columns=columns, rows=rows
            ),
        ]
    return result


if __name__ == "__main__":
    import argparse
    import json

    p = argparse.ArgumentParser(
        description="VTK fixed-point caster vs lfdvr on a Looking Glass Portrait quilt"
    )
    p.add_argument("--size", type=int, default=256)
    p.add_argument("--out", default=None, help="folder for the two quilt PNGs and result.json")
    a = p.parse_args()
    res = bench_quilt(a.size, out=a.out)
    print(json.dumps(res, indent=1))
    if a.out:
        with open(os.path.join(a.out, "result.json"), "w") as fh:
            json.dump(res, fh, indent=1)
