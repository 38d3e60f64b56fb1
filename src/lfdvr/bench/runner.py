"""Runs the studies of a preset: every renderer at every configuration, interleaved.

At each configuration (orbit position, views, total resolution, shading)
the renderers run one after another, and the repetitions go round all of
them again, so a slow drift of the machine (turbo, a neighbour) touches all
renderers alike. Each run is one row; `report.summarise` takes the medians.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np
from tqdm import tqdm

from .. import _core, scenes
from .._camera import LightFieldCamera
from .._render import render
from .._transfer import TransferFunction
from .._volume import Volume
from ..io import read_volume
from .presets import BRICKED, RENDERERS, Study

#: Stage timings every row carries (the paper's Figure 3 stages).
STAGES = ("t_ess", "t_order", "t_lists", "t_minimise", "t_transfer", "t_render", "t_composite")
COUNTS = ("samples", "bricks", "nonempty_bricks", "sub_buffers", "sub_buffer_bytes", "pool_bytes")
#: What the CUDA backend adds (docs/cuda.md, "Stats"): rows carry them where a render has them.
DEVICE_STAGES = ("t_pack", "t_upload", "t_download", "t_compile")
DEVICE_COUNTS = ("launches", "device_bytes")
#: Per-row costs, None where they do not apply: core-nanoseconds per sample (render time x
#: threads / samples; CPU only), and each memory-bound stage's bytes read plus written per
#: second, comparable with machine_info's copy bandwidth.
COSTS = ("core_ns_per_sample", "ess_gbs", "transfer_gbs", "composite_gbs")


class VolumeSource:
    """The volume of each study: a built-in scene of the study's size, or one file for all."""

    def __init__(
        self,
        scene: str = "supernova",
        t: float = 0.5,
        path: str | None = None,
        dataset: str | None = None,
        size: int | None = None,
    ):
        self.scene, self.t, self.path, self.dataset, self.size = scene, t, path, dataset, size
        self._cache: dict = {}

    def name(self) -> str:
        return self.path if self.path else self.scene

    def get(self, study: Study | None = None) -> Volume:
        """The volume of `study` (without one: of this source's own size)."""
        size = self.size or (study.size if study is not None else None)
        if not (self.path or size):
            raise ValueError(
                "a built-in scene needs a size: give VolumeSource(size=...) or a study"
            )
        key = self.path or (self.scene, size)
        if key not in self._cache:
            self._cache.clear()  # one volume at a time: 512^3 float32 is 512 MiB
            if self.path:
                self._cache[key] = read_volume(self.path, dataset=self.dataset)
            else:
                kw = {"t": self.t} if self.scene in ("supernova", "heart", "vortex") else {}
                self._cache[key] = scenes.get(self.scene, size=size, **kw)
        return self._cache[key]


def transfer_function(volume: Volume) -> TransferFunction:
    """The fire preset over the finite data range (the supernova's is [0, 1])."""
    return TransferFunction.preset("fire", volume.finite_range())


def save_volume(volume: Volume, path: str) -> str:
    """The volume as an .npz with its spacing and origin, which VolumeSource(path=...) reads back:
    the profiling drivers build a volume once and hand it to their child processes so."""
    np.savez(
        path, data=volume.data, spacing=np.asarray(volume.spacing), origin=np.asarray(volume.origin)
    )
    return path


def rig(volume: Volume, position: int, views, total) -> LightFieldCamera:
    """The rig at `position` of the 50-step orbit; `total` is square (N) or (W, H).

    The benchmark's rig is pinned, not orbit's defaults (which frame for a
    display and may change): 2.2 domain radii away, 15 degrees up, a 30 degree
    window, the cameras spread over half a radius, +y up, as for every figure
    recorded in docs/benchmarks.md."""
    total = (total, total) if isinstance(total, (int, np.integer)) else tuple(total)
    nu, nv = views
    radius = 0.5 * float(np.linalg.norm(volume.extent))
    spread = 0.5 * radius
    return LightFieldCamera.orbit(
        volume,
        step=position,
        steps=50,
        views=views,
        total=total,
        distance=2.2 * radius,
        elevation=15.0,
        fov_y=30.0,
        up=(0.0, 1.0, 0.0),
        baseline=(spread / max(nu - 1, 1), spread / max(nv - 1, 1)),
    )


def run_studies(
    studies,
    source: VolumeSource,
    backend: str = "cpu",
    progress: bool = True,
    log: Callable[[str], None] = print,
    rows: list[dict] | None = None,
) -> list[dict]:
    """Every run of every study as a row (errors are rows too, with `error` set), appended to
    `rows` as they finish, so that a caller keeps them when the run is interrupted."""
    rows = [] if rows is None else rows
    bar = tqdm(
        total=sum(s.run_count() for s in studies), unit="render", disable=not progress or None
    )
    try:
        for study in studies:
            t0 = time.perf_counter()
            volume = source.get(study)
            tf = transfer_function(volume)
            bar.set_description(f"{study.name} {'x'.join(map(str, volume.dims))}")
            log_volume = time.perf_counter() - t0
            warm = set()
            for position in study.orbit_positions():
                for views, total, shading in study.points():
                    camera = rig(volume, position, views, total)
                    _warm_up(study, volume, tf, camera, backend, shading, warm)
                    for rep in range(study.repeats):
                        for renderer, brick in study.renderer_runs():
                            rows.append(
                                _one(
                                    study,
                                    source,
                                    volume,
                                    tf,
                                    camera,
                                    backend,
                                    position,
                                    views,
                                    total,
                                    shading,
                                    renderer,
                                    brick,
                                    rep,
                                )
                            )
                            bar.update(1)
            if log_volume > 5:
                log(f"{study.name}: volume ready in {log_volume:.1f} s")
    finally:
        bar.close()
    return rows


def _warm_up(study, volume, tf, camera, backend, shading, done: set):
    """One untimed render per brick renderer and configuration shape: the brick
    renderer keeps its sub-buffer pages for the next render (as a stream does),
    and the first render of a process pays their page faults. VTK's peer run
    gets the same warm-up."""
    for renderer, brick in study.renderer_runs():
        key = (renderer, brick, camera.views, camera.view_size, shading)
        if renderer in BRICKED and key not in done:
            done.add(key)
            try:
                render_one(volume, camera, tf, backend, shading, renderer, brick)
            except (MemoryError, ValueError, RuntimeError):
                pass  # the timed run reports it


def render_kwargs(renderer: str, brick=None) -> dict:
    """lfdvr.render's keywords for a named renderer; brick "auto" (or None) is the default size."""
    if renderer not in RENDERERS:
        raise ValueError(f"unknown renderer {renderer!r}; choose from {sorted(RENDERERS)}")
    kw = dict(RENDERERS[renderer])
    if kw["method"] == "bricked":
        kw["brick_size"] = None if brick == "auto" else brick
    return kw


def render_one(volume, camera, tf, backend, shading, renderer, brick):
    """One render of a named renderer."""
    return render(
        volume,
        camera,
        tf,
        backend=backend,
        shading=True if shading else None,
        **render_kwargs(renderer, brick),
    )


def _one(
    study,
    source,
    volume,
    tf,
    camera,
    backend,
    position,
    views,
    total,
    shading,
    renderer,
    brick,
    rep,
) -> dict:
    nu, nv = views
    W, H = camera.view_size
    row = {
        "study": study.name,
        "volume": source.name(),
        "dims": "x".join(map(str, volume.dims)),
        "dtype": volume.data.dtype.name,
        "voxels": int(np.prod(volume.dims)),
        "orbit_step": position,
        "views": f"{nu}x{nv}",
        "view_count": nu * nv,
        "total": total,
        "view_size": f"{W}x{H}",
        "shading": bool(shading),
        "renderer": renderer,
        "brick_request": brick,
        "rep": rep,
    }
    try:
        lf = render_one(volume, camera, tf, backend, shading, renderer, brick)
    except (MemoryError, ValueError, RuntimeError) as exc:
        row["error"] = f"{type(exc).__name__}: {exc}"
        return row
    s = lf.stats
    row.update(
        backend=s.get("backend"),
        device=s.get("device", "cpu"),
        brick=s.get("brick_size"),
        t_total=s["t_total"],
    )
    for k in STAGES:
        row[k] = float(s.get(k, 0.0))
    for k in COUNTS:
        row[k] = int(s.get(k, 0))
    row.update({k: float(s[k]) for k in DEVICE_STAGES if k in s})
    row.update({k: int(s[k]) for k in DEVICE_COUNTS if k in s})
    row["samples_per_s"] = row["samples"] / s["t_total"] if s["t_total"] > 0 else math.nan
    row["samples_per_voxel"] = row["samples"] / row["voxels"]
    row["pixels"] = nu * nv * W * H
    row["threads"] = _core.max_threads() if row["backend"] == "cpu" else None
    row.update(costs(row, volume.data.itemsize))
    return row


def _rate(nbytes: float, seconds: float) -> float | None:
    return nbytes / seconds / 1e9 if nbytes > 0 and seconds > 0 else None


def costs(row: dict, itemsize: int) -> dict:
    """COSTS of one run. ESS reads every voxel once; the pool copy reads and writes the pool
    (t_transfer: on a GPU the host packing plus the upload); the composite reads the
    sub-buffers and writes the light field (16 bytes a pixel)."""
    threads, samples = row.get("threads"), row["samples"]
    return {
        "core_ns_per_sample": (
            row["t_render"] * threads * 1e9 / samples if threads and samples else None
        ),
        "ess_gbs": _rate(row["voxels"] * itemsize, row["t_ess"]),
        "transfer_gbs": _rate(2 * row["pool_bytes"], row["t_transfer"]),
        "composite_gbs": (
            _rate(row["sub_buffer_bytes"] + 16 * row["pixels"], row["t_composite"])
            if row["sub_buffer_bytes"]
            else None
        ),
    }
