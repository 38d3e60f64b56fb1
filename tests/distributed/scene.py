"""The shared scene of the distributed tests: a dense, uneven volume with an empty slab, and
rigs whose views see the rank boxes in different orders (cameras on both sides of planes)."""

import numpy as np

import lfdvr

BRICK = 8


def volume(empty_below_x: int = 8) -> lfdvr.Volume:
    z, y, x = np.mgrid[0:41, 0:37, 0:45].astype(np.float32)
    data = 0.5 + 0.25 * np.sin(x / 5) * np.cos(y / 4) + 0.25 * np.sin(z / 6 + x / 9)
    data[:, :, : empty_below_x + 1] = 0.0  # TF-transparent: the bricks below x = empty_below_x
    return lfdvr.Volume(data.astype(np.float32), spacing=(1.0, 1.2, 0.9), origin=(-3.0, 2.0, 1.0))


def tf() -> lfdvr.TransferFunction:
    return lfdvr.TransferFunction.preset("fire", (0.3, 1.0))


def rigs() -> list[lfdvr.LightFieldCamera]:
    """A rig in front (baseline across the x planes) and one above at an angle."""
    return [
        lfdvr.LightFieldCamera(
            center=(19.0, 22.0, 80.0),
            look_at=(19.0, 24.0, 19.0),
            views=(4, 3),
            view_size=(40, 32),
            baseline=(14.0, 10.0),
            fov_y=50.0,
        ),
        lfdvr.LightFieldCamera(
            center=(70.0, 60.0, 10.0),
            look_at=(19.0, 24.0, 19.0),
            views=(3, 2),
            view_size=(36, 28),
            baseline=(20.0, 25.0),
            fov_y=45.0,
        ),
    ]


def uneven_boxes():
    """Uneven boxes over the 6 x 5 x 5 brick grid; rank 0's bricks are all TF-empty."""
    from lfdvr.distributed import BrickBox

    return [
        BrickBox((0, 0, 0), (1, 5, 5)),
        BrickBox((1, 0, 0), (3, 5, 5)),
        BrickBox((3, 0, 0), (6, 2, 5)),
        BrickBox((3, 2, 0), (6, 5, 5)),
    ]
