"""HDF5 (.h5, .hdf5, .hdf) through h5py; arrays (z, y, x) or (t, z, y, x).

``dataset=`` is the path of the array inside the file; it may be left out when the
file holds exactly one 3D/4D dataset. Geometry comes from attributes of the
dataset (or, failing that, of the file's root):
``spacing`` and ``origin`` in (x, y, z) order, or ``element_size_um`` in (z, y, x)
order (the ImageJ / ilastik convention); optionally ``direction`` (3x3, columns the
world directions of x, y, z). Spacing must be finite and > 0.

External storage (raw files that a dataset points to) and virtual datasets are read
only when their files lie in the HDF5 file's own folder, unless ``allow_external=True``:
a file must not make the reader open arbitrary files. External file names are resolved
relative to the HDF5 file's folder.
"""

from __future__ import annotations

import os

import numpy as np

from ._common import ReadError, array_source, geometry_vector, inside_folder, require, wrap_errors

WHAT = "HDF5"


def geometry(path, what, attr_sources):
    """(spacing, origin, direction or None) from the first attribute mappings that carry them."""
    spacing, origin, direction = (1.0, 1.0, 1.0), (0.0, 0.0, 0.0), None
    for attrs in reversed(attr_sources):  # the first source wins
        if "spacing" in attrs:
            spacing = geometry_vector(path, what, "spacing", attrs["spacing"], positive=True)
        elif "element_size_um" in attrs:
            zyx = geometry_vector(
                path, what, "element_size_um", attrs["element_size_um"], positive=True
            )
            spacing = zyx[::-1]
        if "origin" in attrs:
            origin = geometry_vector(path, what, "origin", attrs["origin"])
        if "direction" in attrs:
            d = np.asarray(geometry_vector(path, what, "direction", attrs["direction"], n=9))
            direction = d.reshape(3, 3)
    return spacing, origin, direction


def _external_files(path, ds):
    """File names a dataset reads besides its own file: external raw files, virtual sources."""
    names = [os.fsdecode(e[0]) for e in (ds.external or [])]
    if ds.is_virtual:
        names += [os.fsdecode(v.file_name) for v in ds.virtual_sources() if v.file_name != "."]
    return names


def open_hdf5(path, dataset=None, allow_external=False, **_):
    h5py = require("h5py", "HDF5")
    p = os.fspath(path)
    with wrap_errors(p, WHAT):
        f = h5py.File(p, "r")
    try:
        with wrap_errors(p, WHAT):
            if dataset is None:
                found = []

                def visit(name, obj):
                    if isinstance(obj, h5py.Dataset) and obj.ndim in (3, 4):
                        found.append(name)

                f.visititems(visit)
                if len(found) != 1:
                    what = "no 3D/4D dataset" if not found else f"several datasets {found}"
                    raise ReadError(p, WHAT, f"the file holds {what}; pass dataset='/path/in/file'")
                dataset = found[0]
            if dataset not in f or f.get(dataset, getclass=True) is not h5py.Dataset:
                raise ReadError(p, WHAT, f"the file has no dataset {dataset!r}")
            # opened once, with external and virtual files resolved against the file's folder
            ds = _open_relative(h5py, f, dataset)
            others = _external_files(p, ds)
            if others:
                folder = os.path.dirname(os.path.realpath(p))
                outside = [n for n in others if not inside_folder(p, os.path.join(folder, n))]
                if outside and not allow_external:
                    raise ReadError(
                        p,
                        WHAT,
                        f"dataset {dataset!r} reads files outside the HDF5 file's folder "
                        f"({', '.join(repr(n) for n in outside[:3])}); pass "
                        "allow_external=True if that is intended",
                    )
            spacing, origin, direction = geometry(p, WHAT, [ds.attrs, f.attrs])
            shape, dtype = ds.shape, ds.dtype
            if dtype.kind not in "uifb":
                raise ReadError(p, WHAT, f"dataset {dataset!r} has type {dtype}, not numbers")

        class _Checked:
            def __init__(self):
                self.shape, self.dtype = shape, dtype

            def __getitem__(self, idx):
                return ds[idx]

        return array_source(
            p,
            WHAT,
            _Checked(),
            time_axis=0,
            spacing=spacing,
            origin=origin,
            direction=direction,
            close=f.close,
        )
    except BaseException:
        f.close()
        raise


def _open_relative(h5py, f, dataset):
    """The dataset opened so that external/virtual files resolve against the file's folder."""
    dapl = h5py.h5p.create(h5py.h5p.DATASET_ACCESS)
    dapl.set_efile_prefix(b"${ORIGIN}")
    dapl.set_virtual_prefix(b"${ORIGIN}")
    dsid = h5py.h5d.open(f.id, dataset.encode(), dapl=dapl)
    return h5py.Dataset(dsid)
