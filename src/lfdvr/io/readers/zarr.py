"""Zarr (v2 or v3 stores, a folder ``*.zarr``) through zarr; arrays (z, y, x) or (t, z, y, x).

A group needs ``dataset=`` (the array's path) unless it holds one 3D/4D array, or is
an OME-Zarr image (its first multiscale level is taken). Geometry: OME-Zarr
``coordinateTransformations`` (scale and translation of the level, then of the whole
multiscale) on the axes named by ``axes``; otherwise attributes as for HDF5:
``spacing``/``origin`` (x, y, z) or ``element_size_um`` (z, y, x).

Every chunk must be present: a store with missing chunks (a partial copy) is refused,
because zarr would silently fill them with the fill value. The check lists the files on
disk first, so a tiny header declaring 10^18 chunks is refused at once. zarr 3 leaves out chunks
that equal the fill value by default (``write_empty_chunks=False``); read such a store
with ``allow_missing_chunks=True``.
"""

from __future__ import annotations

import itertools
import os

import numpy as np

from ._common import ReadError, array_source, geometry_vector, require, wrap_errors
from .hdf5 import geometry

WHAT = "Zarr"


def _arrays(group, prefix=""):
    for name, member in group.members():
        p = f"{prefix}{name}"
        if hasattr(member, "members"):
            yield from _arrays(member, p + "/")
        else:
            yield p, member


def _multiscales(attrs):
    ms = attrs.get("multiscales") or attrs.get("ome", {}).get("multiscales")
    return ms[0] if ms else None


def _transform(p, transforms, n):
    scale, shift = np.ones(n), np.zeros(n)
    for t in transforms or []:
        kind = t.get("type")
        if kind == "scale":
            scale = np.asarray(geometry_vector(p, WHAT, "OME scale", t.get("scale"), n=n))
        elif kind == "translation":
            shift = np.asarray(
                geometry_vector(p, WHAT, "OME translation", t.get("translation"), n=n)
            )
        elif kind != "identity":
            raise ReadError(p, WHAT, f"OME coordinateTransformation {kind!r} is not supported")
    return scale, shift


def _ome_geometry(p, ms, level, ndim):
    """(spatial axes, time axis or None, spacing xyz, origin xyz) of an OME-Zarr level."""
    axes = ms.get("axes") or [{"name": n} for n in "tczyx"[-ndim:]]
    names = [str(a.get("name", a) if isinstance(a, dict) else a).lower() for a in axes]
    types = [str(a.get("type", "")).lower() if isinstance(a, dict) else "" for a in axes]
    if len(names) != ndim:
        raise ReadError(p, WHAT, f"OME axes {names} do not match the array's {ndim} dimensions")
    spatial = [i for i, (n, t) in enumerate(zip(names, types)) if t == "space" or n in "zyx"]
    times = [i for i, (n, t) in enumerate(zip(names, types)) if t == "time" or n == "t"]
    if len(spatial) != 3 or len(times) > 1:
        raise ReadError(p, WHAT, f"OME axes {names}: need 3 spatial axes and at most one time")
    s1, t1 = _transform(p, level.get("coordinateTransformations"), ndim)
    s2, t2 = _transform(p, ms.get("coordinateTransformations"), ndim)
    scale, shift = s1 * s2, t1 * s2 + t2
    spacing = geometry_vector(p, WHAT, "OME scale", scale[spatial][::-1], positive=True)
    origin = tuple(float(v) for v in shift[spatial][::-1])
    return spatial, (times[0] if times else None), spacing, origin


class _Axes:
    """An array seen as (t, z, y, x) or (z, y, x): other axes must have size 1."""

    def __init__(self, p, arr, spatial, tax):
        self.arr, self.spatial, self.tax = arr, spatial, tax
        extra = [i for i in range(arr.ndim) if i not in spatial and i != tax]
        big = [i for i in extra if arr.shape[i] != 1]
        if big:
            raise ReadError(
                p,
                WHAT,
                f"axis {big[0]} has {arr.shape[big[0]]} channels; only scalar volumes "
                "are supported (pass one channel's array)",
            )
        keep = ([tax] if tax is not None else []) + spatial
        self.shape = tuple(int(arr.shape[i]) for i in keep)
        self.dtype = arr.dtype
        self.keep = keep

    def __getitem__(self, idx):
        full = [0] * self.arr.ndim
        for axis, sel in zip(self.keep, idx):
            full[axis] = sel
        out = np.asarray(self.arr[tuple(full)])
        return out


def _stored_keys(folder):
    """The keys of the objects stored under an array's folder (chunks or shards), metadata
    left out: as many as the files on disk, whatever the header declares."""
    keys = set()
    for root, dirs, files in os.walk(folder):
        dirs[:] = [d for d in dirs if not d.startswith(".")]
        rel = os.path.relpath(root, folder)
        for name in files:
            if name.startswith(".") or name == "zarr.json":
                continue
            keys.add(name if rel == "." else f"{rel.replace(os.sep, '/')}/{name}")
    return keys


def _check_chunks(p, arr):
    """Every chunk (or shard) present, checked in time proportional to what is on disk.

    zarr's own count walks every key the header declares (10^18 for a 369-byte header
    declaring one-voxel chunks of a 10^6-cube). Here the stored files are listed first:
    fewer than the declared objects means some are missing, without walking the
    declaration; only when there are as many files as objects are the keys compared.
    """
    shape = [int(n) for n in arr.shape]
    outer = [int(c) for c in (arr.shards or arr.chunks)]
    grid = [-(-n // c) for n, c in zip(shape, outer)]
    nobjects = int(np.prod(grid, dtype=object))
    per = int(arr.nchunks) // max(nobjects, 1)  # chunks per shard (1 without sharding)
    total = nobjects * per
    folder = os.path.join(p, *arr.path.split("/")) if arr.path else p
    keys = _stored_keys(folder) if os.path.isdir(folder) else set()
    if len(keys) < nobjects:
        missing = (nobjects - len(keys)) * per
        lead = f"{missing}" if not keys else f"at least {missing}"
    else:  # as many keys as objects: compare them (len(keys) of them at most)
        absent = sum(
            arr.metadata.encode_chunk_key(c) not in keys
            for c in itertools.product(*(range(g) for g in grid))
        )
        missing, lead = absent * per, f"{absent * per}"
    if missing:
        raise ReadError(
            p,
            WHAT,
            f"{lead} of {total} chunks are missing (a partial copy?); zarr would fill them "
            "with the fill value. If they were left out on purpose (zarr 3's "
            "write_empty_chunks=False), pass allow_missing_chunks=True",
        )


def open_zarr(path, dataset=None, allow_missing_chunks=False, **_):
    zarr = require("zarr", "Zarr")
    p = os.fspath(path)
    with wrap_errors(p, WHAT):
        node = zarr.open(p, mode="r")
        group_attrs, ms, level = {}, None, None
        if hasattr(node, "members"):  # a group
            group_attrs = dict(node.attrs)
            ms = _multiscales(group_attrs)
            if dataset is None and ms:
                level = ms["datasets"][0]
                dataset = level["path"]
            elif ms:
                level = next((d for d in ms["datasets"] if d.get("path") == dataset), None)
            if dataset is None:
                found = [q for q, a in _arrays(node) if a.ndim in (3, 4)]
                if len(found) != 1:
                    what = "no 3D/4D array" if not found else f"several arrays {found}"
                    raise ReadError(
                        p, WHAT, f"the store holds {what}; pass dataset='path/in/store'"
                    )
                dataset = found[0]
            try:
                arr = node[dataset]
            except KeyError:
                raise ReadError(p, WHAT, f"the store has no array {dataset!r}") from None
            if hasattr(arr, "members"):
                raise ReadError(p, WHAT, f"{dataset!r} is a group, not an array")
        else:
            arr = node
        if arr.dtype.kind not in "uifb":
            raise ReadError(p, WHAT, f"the array has type {arr.dtype}, not numbers")
        if not allow_missing_chunks:
            _check_chunks(p, arr)
        if level is not None:
            spatial, tax, spacing, origin = _ome_geometry(p, ms, level, arr.ndim)
            view = _Axes(p, arr, spatial, tax)
            direction = None
        else:
            spacing, origin, direction = geometry(p, WHAT, [dict(arr.attrs), group_attrs])
            view = arr

    return array_source(
        p, WHAT, view, time_axis=0, spacing=spacing, origin=origin, direction=direction
    )
