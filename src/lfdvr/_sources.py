"""Sources of time steps: whatever a user has, turned into an iterator of Volumes."""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator

import numpy as np

from ._volume import Volume
from .io.readers import read_sequence


def iter_volumes(
    source, *, spacing=(1.0, 1.0, 1.0), origin=(0.0, 0.0, 0.0), dataset=None, copy: bool = True
) -> Iterator[Volume]:
    """Volumes from a Volume, a 3D array, a 4D array (time first), a path (a 3D or
    4D file, a glob like "frames/*.nrrd" or a printf pattern like "f_%03d.mhd"),
    or any iterable (a generator of a simulation in flight) of Volumes or 3D arrays.
    Arrays take `spacing` and `origin`; files carry their own.

    `copy=True` gives each step its own copy of the voxels, taken when the step
    is pulled from the source (before a generator resumes), so that a source may
    refill one buffer for every step (`buf[:] = ...; yield buf`). With
    `copy=False` the caller promises not to change an array once it is yielded.
    Steps read from files, and from the stream sources of lfdvr.sources (their
    `fresh_arrays`), are the reader's own arrays and are never copied.
    """
    if isinstance(source, Volume):
        return _owned(iter([source]), copy)
    if isinstance(source, np.ndarray):
        if source.ndim == 3:
            return _owned(iter([Volume(source, spacing, origin)]), copy)
        if source.ndim == 4:
            frames = (Volume(source[t], spacing, origin) for t in range(source.shape[0]))
            return _owned(frames, copy)
        raise ValueError(f"source array must be 3D or 4D (time first), got shape {source.shape}")
    if isinstance(source, (str, os.PathLike)):
        return read_sequence(source, dataset=dataset)
    if getattr(source, "fresh_arrays", False) is True:
        # A stream source (lfdvr.sources) reads every step into an array of its own.
        return _coerce(iter(source), spacing, origin, False)
    if isinstance(source, Iterable):
        return _coerce(iter(source), spacing, origin, copy)
    raise TypeError(
        f"source must be a Volume, an array, a path or an iterable, got {type(source).__name__}"
    )


def copy_volume(volume: Volume) -> Volume:
    """A Volume with its own copy of `volume`'s voxels and the same geometry."""
    geometry = {"spacing": volume.spacing, "origin": volume.origin}
    direction = getattr(volume, "direction", None)  # only Volumes that carry one
    if direction is not None:
        geometry["direction"] = direction
    return Volume(np.array(volume.data, copy=True), **geometry)


def _owned(volumes: Iterator[Volume], copy: bool) -> Iterator[Volume]:
    for volume in volumes:
        yield copy_volume(volume) if copy else volume


def _coerce(items: Iterator, spacing, origin, copy: bool) -> Iterator[Volume]:
    # The copy is taken here, inside next(), so before the source's generator resumes.
    for index, item in enumerate(items):
        if isinstance(item, Volume):
            yield copy_volume(item) if copy else item
        elif isinstance(item, np.ndarray) and item.ndim == 3:
            volume = Volume(item, spacing, origin)
            # Volume() may already have converted (float64, strided): copy only a shared buffer.
            if copy and np.may_share_memory(volume.data, item):
                volume = copy_volume(volume)
            yield volume
        else:
            raise TypeError(
                f"step {index} of the source is a {type(item).__name__}, not a Volume or a 3D array"
            )
