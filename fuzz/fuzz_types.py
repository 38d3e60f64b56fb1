"""Coverage-guided fuzzing of the public constructors and of render's arguments (atheris).

    python fuzz/fuzz_types.py -max_total_time=600 -rss_limit_mb=2048

Volume, TransferFunction and LightFieldCamera (direct and orbit) built from fuzzed
numbers, shapes and dtypes, then a tiny render: the only acceptable outcomes are a
light field of finite premultiplied pixels, or TypeError / ValueError (MemoryError for
a render that would not fit). Anything else, a crash or a hang is a finding.
"""

from __future__ import annotations

import sys

import atheris

with atheris.instrument_imports():
    import numpy as np

    import lfdvr

DTYPES = [
    np.uint8,
    np.uint16,
    np.int8,
    np.int16,
    np.float16,
    np.float32,
    np.float64,
    np.int32,
    np.bool_,
]
SPECIAL = [
    0.0,
    -0.0,
    1.0,
    -1.0,
    1e-300,
    1e-30,
    1e30,
    1e300,
    float("nan"),
    float("inf"),
    -float("inf"),
    0.5,
]


def _float(fdp) -> float:
    if fdp.ConsumeBool():
        return SPECIAL[fdp.ConsumeIntInRange(0, len(SPECIAL) - 1)]
    return fdp.ConsumeRegularFloat()


def _vec(fdp, n):
    return [_float(fdp) for _ in range(n)]


def one_input(data: bytes) -> None:
    fdp = atheris.FuzzedDataProvider(data)
    try:
        shape = tuple(fdp.ConsumeIntInRange(0, 9) for _ in range(3))
        dtype = DTYPES[fdp.ConsumeIntInRange(0, len(DTYPES) - 1)]
        raw = fdp.ConsumeBytes(int(np.prod(shape)) * np.dtype(dtype).itemsize)
        arr = np.frombuffer(raw.ljust(int(np.prod(shape)) * np.dtype(dtype).itemsize, b"\0"), dtype)
        arr = arr.reshape(shape)
        direction = None if fdp.ConsumeBool() else np.array(_vec(fdp, 9)).reshape(3, 3)
        vol = lfdvr.Volume(arr, spacing=_vec(fdp, 3), origin=_vec(fdp, 3), direction=direction)
        n = fdp.ConsumeIntInRange(0, 6)
        table = np.array(_vec(fdp, 4 * n)).reshape(n, 4) if n else np.zeros((0, 4))
        tf = lfdvr.TransferFunction(table, (_float(fdp), _float(fdp)))
        views = (fdp.ConsumeIntInRange(-1, 4), fdp.ConsumeIntInRange(-1, 4))
        size = (fdp.ConsumeIntInRange(-1, 6), fdp.ConsumeIntInRange(-1, 6))
        if fdp.ConsumeBool():
            cam = lfdvr.LightFieldCamera.orbit(
                vol,
                step=fdp.ConsumeIntInRange(-3, 60),
                views=views,
                view_size=size,
                elevation=_float(fdp),
            )
        else:
            cam = lfdvr.LightFieldCamera(
                _vec(fdp, 3),
                _vec(fdp, 3),
                up=_vec(fdp, 3),
                views=views,
                view_size=size,
                fov_y=_float(fdp),
                baseline=_vec(fdp, 2),
            )
        method = ["naive", "octree", "bricked"][fdp.ConsumeIntInRange(0, 2)]
        lf = lfdvr.render(
            vol,
            cam,
            tf,
            method=method,
            brick_size=fdp.ConsumeIntInRange(1, 12),
            shading=fdp.ConsumeBool() or None,
            ert=fdp.ConsumeFloatInRange(0.01, 1.0),
            jitter=fdp.ConsumeBool(),
        )
    except (TypeError, ValueError, MemoryError):
        return
    img = lf.images
    assert np.isfinite(img).all(), "a non-finite pixel"
    assert (img >= -1e-6).all() and (img[..., 3] <= 1 + 1e-5).all(), "alpha out of [0, 1]"
    assert (img[..., :3] <= img[..., 3:] + 1e-5).all(), "colour above alpha (not premultiplied)"


def main(argv) -> None:
    atheris.Setup(argv, one_input)
    atheris.Fuzz()


if __name__ == "__main__":
    main(sys.argv)
