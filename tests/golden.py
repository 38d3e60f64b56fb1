"""Small renders whose images and sample counts are stored in tests/data/golden.npz.

A refactor of the kernels or the host code must leave them bitwise equal;
`python tests/golden.py` rewrites the file (only when a change of the images
is intended, and said so in the commit). The file holds the float32 volume
the renders start from as well: the scene is made with numpy's exp, whose
last bits differ between numpy builds and CPUs, and the renders must not.
"""

from __future__ import annotations

import pathlib

import numpy as np
from strategies import RENDERERS as STRATEGY_RENDERERS

import lfdvr
from lfdvr import scenes

PATH = pathlib.Path(__file__).parent / "data" / "golden.npz"

DTYPES = {"float32": np.float32, "uint8": np.uint8, "uint16": np.uint16, "float16": np.float16}
RENDERERS = {name: dict(kw, brick_size=8) for name, kw in STRATEGY_RENDERERS.items()}


def _scene() -> np.ndarray:
    """The float32 volume of every case: as stored, or (no file yet) made anew."""
    if PATH.exists():
        with np.load(PATH) as stored:
            if "input:float32" in stored:
                return stored["input:float32"]
    return scenes.supernova((20, 17, 23), t=0.4).data


def _volume(dtype: str) -> lfdvr.Volume:
    data = _scene()
    if dtype in ("uint8", "uint16"):
        scale = 255 if dtype == "uint8" else 4000
        data = np.round(np.clip(data, 0, 1) * scale)
    return lfdvr.Volume(data.astype(DTYPES[dtype]), spacing=(0.9, 1.1, 1.3), origin=(-9, -8, -15))


def cases():
    """(name, render kwargs) of every stored render."""
    for dtype in DTYPES:
        for shading in (False, True):
            for ert in (1.0, 0.9):
                for name, kw in RENDERERS.items():
                    yield (
                        f"{dtype}-{'shaded' if shading else 'flat'}-ert{ert}-{name}",
                        dtype,
                        dict(kw, shading=shading or None, ert=ert),
                    )


def render_case(dtype: str, kwargs: dict):
    vol = _volume(dtype)
    scale = {"uint8": 255, "uint16": 4000}.get(dtype, 1.0)
    # Spelled out rather than from presets and orbit(), whose defaults may change.
    u = np.linspace(0.0, 1.0, 64)
    table = np.stack(
        [
            np.clip(3 * u, 0, 1),
            np.clip(3 * u - 1, 0, 1),
            np.clip(3 * u - 2, 0, 1),
            np.clip((u - 0.15) / 0.85, 0, 1) ** 1.5 * 0.6,
        ],
        1,
    )
    tf = lfdvr.TransferFunction(table, value_range=(0.05 * scale, 0.9 * scale))
    cam = lfdvr.LightFieldCamera(
        center=(30.0, 12.0, 25.0),
        look_at=(0.5, -0.5, -0.3),
        up=(0, 1, 0),
        views=(3, 2),
        view_size=(13, 11),
        fov_y=35.0,
        baseline=(2.5, 1.5),
    )
    lf = lfdvr.render(vol, cam, tf, **kwargs)
    return lf.images, int(lf.stats["samples"])


def main():
    out = {"input:float32": _scene()}
    for name, dtype, kw in cases():
        images, samples = render_case(dtype, kw)
        out[name] = images
        out[name + ":samples"] = np.array(samples)
    PATH.parent.mkdir(exist_ok=True)
    np.savez_compressed(PATH, **out)
    print(f"wrote {(len(out) - 1) // 2} renders and their volume to {PATH}")


if __name__ == "__main__":
    main()
