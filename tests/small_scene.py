"""The small scene the tests share: a supernova, an orbit rig framing it and a preset
transfer function, small enough for every backend (the CUDA emulator runs the kernels
serially, lavapipe is a software device) and never empty."""

from __future__ import annotations

import numpy as np

import lfdvr
from lfdvr import scenes


def small_rig(vol, *, step=7, views=(3, 2), view_size=(9, 7), **orbit) -> lfdvr.LightFieldCamera:
    """The orbit rig of `vol` at `step` of 50 (lfdvr.LightFieldCamera.orbit's other keywords
    pass through)."""
    return lfdvr.LightFieldCamera.orbit(vol, step=step, views=views, view_size=view_size, **orbit)


def small_scene(n=(13, 11, 9), *, t=0.3, dtype=np.float32, tf="fire", **rig):
    """(volume, camera, transfer function): scenes.supernova(n, t, dtype) seen by
    small_rig(**rig), with the preset `tf` (a name) or `tf` itself."""
    vol = scenes.supernova(n, t=t, dtype=dtype)
    if isinstance(tf, str):
        tf = lfdvr.TransferFunction.preset(tf)
    return vol, small_rig(vol, **rig), tf
