"""HDF5 (.h5, .hdf5, .hdf) through h5py; arrays (z, y, x) or (t, z, y, x).

``dataset=`` is the path of the array inside the file; it may be left out when the
file holds exactly one 3D/4D dataset. Geometry comes from attributes of the
dataset (or, failing that, of the file's root):
``spacing`` and ``origin`` in (x, y, z) order, or ``element_size_um`` in (z, y, x)
order (the ImageJ / ilastik convention); optionally ``direction`` (3x3, columns the
world directions of x, y, z). Spacing must be finite and > 0.

A file must not make the reader open other files, nor return a plausible picture of data
it does not hold. So external links (to a dataset in another HDF5 file, directly or
through a soft link), virtual datasets and external raw storage are followed only with
``allow_external=True`` (and then only into files inside the HDF5 file's folder) or
``allow_external="/a/folder"`` (inside that folder); the path's links are checked one by
one before any is followed, and every other file must be a regular file (never a FIFO or
a device). External and virtual file names resolve against the folder of the file that
holds the dataset, never the working directory. A virtual dataset's sources must exist
and cover it; external raw files must hold every byte the dataset needs (HDF5 would read
zeros past their end). A dataset whose chunks were not all written (or a contiguous one
never written) is refused, since HDF5 reads the missing parts as the fill value; pass
``allow_missing_chunks=True`` when that is intended. Every frame is asked of the memory
guard before it is read.
"""

from __future__ import annotations

import os

import numpy as np

from ._common import (
    ReadError,
    allowed_folders,
    array_source,
    check_dims,
    check_regular_file,
    geometry_vector,
    inside_any,
    nbytes_of,
    require,
    wrap_errors,
)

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


#: Soft links followed on one path before it is taken to loop.
MAX_LINKS = 40
_HOW = (
    "pass allow_external=True to follow it into files in this file's folder, or "
    "allow_external='/a/folder' for another folder"
)


def _no_env_prefix(p, var):
    """HDF5 looks for other files in the folders of these variables first: the files it
    would open are then not the ones checked here."""
    if os.environ.get(var):
        raise ReadError(
            p,
            WHAT,
            f"{var} is set ({os.environ[var]!r}): HDF5 would look for the file's other files "
            "there, not where lfdvr checks them; unset it to read this file",
        )


def _outside(p, folders, role, name, target):
    where = "the HDF5 file's folder" if folders else "the allowed folders"
    if folders and len(folders) == 1 and folders[0] != os.path.dirname(os.path.realpath(p)):
        where = f"the allowed folder {folders[0]!r}"
    raise ReadError(
        p,
        WHAT,
        f"{role} {name!r} reads {target!r}, outside {where}; pass allow_external='/a/folder' "
        "naming a folder that holds it, if that is intended",
    )


def _resolve(h5py, p, f, dataset, allow_external):
    """The dataset at `dataset`, its path walked link by link before any link is followed.

    Hard and soft links inside the file are walked; an external link (to another file) is
    refused unless `allow_external`, and then followed only into a regular file inside the
    allowed folders (checked again once HDF5 has opened it). Returns the h5py Dataset.
    """
    folders = allowed_folders(p, allow_external, default_own=False)
    parts = [x for x in dataset.split("/") if x not in ("", ".")]
    group, i, hops = f, 0, 0
    while i < len(parts):
        name, here = parts[i], "/" + "/".join(parts[: i + 1])
        if not isinstance(group, h5py.Group):
            raise ReadError(
                p, WHAT, f"the file has no dataset {dataset!r} ({here!r} is not a group)"
            )
        link = group.get(name, getlink=True)
        if link is None:
            raise ReadError(p, WHAT, f"the file has no dataset {dataset!r}")
        if isinstance(link, h5py.SoftLink):
            hops += 1
            if hops > MAX_LINKS:
                raise ReadError(p, WHAT, f"soft links on {dataset!r} loop (more than {MAX_LINKS})")
            target = [x for x in str(link.path).split("/") if x not in ("", ".")]
            parts = (target if str(link.path).startswith("/") else parts[:i] + target) + parts[
                i + 1 :
            ]
            group, i = f, 0  # walk the new path from the root
            continue
        if isinstance(link, h5py.ExternalLink):
            fname, obj = os.fsdecode(link.filename), link.path
            role = f"{here!r}, a link to {obj!r} in the file {fname!r},"
            if not allow_external:
                raise ReadError(
                    p,
                    WHAT,
                    f"{role} points into another file; links to other files are not followed "
                    f"({_HOW})",
                )
            holder = os.path.dirname(os.path.realpath(group.file.filename))
            target = fname if os.path.isabs(fname) else os.path.join(holder, fname)
            if not inside_any(target, folders):
                _outside(p, folders, "external link", here, fname)
            _no_env_prefix(p, "HDF5_EXT_PREFIX")
            check_regular_file(p, WHAT, target, role=f"the external link {here!r} target")
        elif not isinstance(link, h5py.HardLink):
            raise ReadError(p, WHAT, f"{here!r} is a {type(link).__name__}, not followed")
        last = i == len(parts) - 1
        # the dataset itself is opened once, with external and virtual files resolving
        # against the folder of the file that holds it (HDF5 cannot reopen it otherwise)
        nxt = _open_dataset(h5py, p, group, name, dataset) if last else group[name]
        if isinstance(link, h5py.ExternalLink):  # HDF5 has opened the other file now
            opened = os.path.realpath(nxt.file.filename)
            if not inside_any(opened, folders) or not os.path.samefile(opened, target):
                _outside(p, folders, "external link", here, opened)
        group = nxt
        i += 1
    if not isinstance(group, h5py.Dataset):
        raise ReadError(p, WHAT, f"{dataset!r} is a group, not a dataset")
    return group


def _open_dataset(h5py, p, group, name, dataset):
    if group.get(name, getclass=True) is not h5py.Dataset:
        raise ReadError(p, WHAT, f"{dataset!r} is a group, not a dataset")
    dapl = h5py.h5p.create(h5py.h5p.DATASET_ACCESS)
    dapl.set_efile_prefix(b"${ORIGIN}")
    dapl.set_virtual_prefix(b"${ORIGIN}")
    return h5py.Dataset(h5py.h5d.open(group.id, name.encode(), dapl=dapl))


def _find(h5py, p, f):
    """The one 3D/4D dataset of the file, reached by hard links only."""
    found, links = [], []

    def visit(name, obj):
        if isinstance(obj, h5py.Dataset) and obj.ndim in (3, 4):
            found.append(name)

    f.visititems(visit)
    if len(found) == 1:
        return found[0]
    if hasattr(f, "visititems_links"):
        f.visititems_links(
            lambda name, link: (
                links.append(name) if isinstance(link, (h5py.ExternalLink, h5py.SoftLink)) else None
            )
        )
    what = "no 3D/4D dataset" if not found else f"several datasets {found}"
    also = ""
    if links:
        also = f" (links are not searched: {', '.join(repr(n) for n in links[:5])})"
    raise ReadError(p, WHAT, f"the file holds {what}{also}; pass dataset='/path/in/file'")


def _check_external_storage(p, ds, dataset, allow_external):
    """External raw files: allowed, regular, inside the folders, holding every byte."""
    segments = ds.external or []
    names = [os.fsdecode(e[0]) for e in segments]
    if not allow_external:
        raise ReadError(
            p,
            WHAT,
            f"dataset {dataset!r} keeps its data in external raw files "
            f"({', '.join(repr(n) for n in names[:3])}); {_HOW}",
        )
    folders = allowed_folders(p, allow_external, default_own=False)
    holder = os.path.dirname(os.path.realpath(ds.file.filename))
    need = nbytes_of(ds.shape, ds.dtype)
    for (_, offset, size), name in zip(segments, names):
        if need <= 0:
            break
        target = name if os.path.isabs(name) else os.path.join(holder, name)
        if not inside_any(target, folders):
            _outside(p, folders, "the external storage of dataset", dataset, name)
        _no_env_prefix(p, "HDF5_EXTFILE_PREFIX")
        have = check_regular_file(p, WHAT, target, role="its external raw file").st_size
        take = need if size in (None, UNLIMITED) else min(int(size), need)
        if have < int(offset) + take:
            raise ReadError(
                p,
                WHAT,
                f"external raw file {name!r} is truncated: {have} bytes, dataset "
                f"{dataset!r} needs {int(offset) + take} (HDF5 would read zeros past its end)",
            )
        need -= take


#: h5py's H5F_UNLIMITED: an external segment that runs to the end of its file.
UNLIMITED = 2**64 - 1


def _check_virtual(h5py, p, ds, dataset, allow_external):
    """A virtual dataset's sources: allowed, regular, present, inside the folders, and
    together mapping every voxel (HDF5 fills what is missing with the fill value)."""
    sources = ds.virtual_sources()
    files = sorted({os.fsdecode(v.file_name) for v in sources} - {"."})
    if not allow_external:
        listed = ", ".join(repr(n) for n in files[:3]) or "this file"
        raise ReadError(
            p, WHAT, f"dataset {dataset!r} is a virtual dataset reading {listed}; {_HOW}"
        )
    folders = allowed_folders(p, allow_external, default_own=False)
    holder_path = ds.file.filename
    holder = os.path.dirname(os.path.realpath(holder_path))
    mapped = 0
    for v in sources:
        fname = os.fsdecode(v.file_name)
        mapped += int(v.vspace.get_select_npoints())
        if fname == ".":
            target = holder_path
        else:
            target = fname if os.path.isabs(fname) else os.path.join(holder, fname)
            if not inside_any(target, folders):
                _outside(p, folders, "virtual dataset", dataset, fname)
            _no_env_prefix(p, "HDF5_VDS_PREFIX")
            check_regular_file(p, WHAT, target, role=f"the virtual dataset {dataset!r} source")
        role = f"virtual dataset {dataset!r}: source {v.dset_name!r} in {fname!r}"
        with h5py.File(target, "r") as sf:
            link = sf.get(v.dset_name, getlink=True)
            src = sf.get(v.dset_name) if isinstance(link, h5py.HardLink) else None
            if not isinstance(src, h5py.Dataset):
                raise ReadError(p, WHAT, f"{role} is missing (HDF5 would read the fill value)")
            if src.is_virtual or src.external:
                raise ReadError(p, WHAT, f"{role} is itself virtual or external: not followed")
            _check_written(p, src, f"{v.dset_name} in {fname}", False)
            space, shape = v.src_space, tuple(int(n) for n in src.shape)
            if space.get_select_type() in (h5py.h5s.SEL_HYPERSLABS, h5py.h5s.SEL_POINTS):
                hi = tuple(int(h) for h in space.get_select_bounds()[1])
                short = len(hi) != len(shape) or any(h >= n for h, n in zip(hi, shape))
                reads = f"reads up to index {hi}"
            else:  # the whole source
                n = int(v.vspace.get_select_npoints())
                short = int(np.prod(shape, dtype=object)) < n
                reads = f"reads {n} values"
            if short:
                raise ReadError(p, WHAT, f"{role} has shape {shape}; the mapping {reads}")
    total = int(np.prod([int(n) for n in ds.shape], dtype=object))
    if mapped < total:
        raise ReadError(
            p,
            WHAT,
            f"virtual dataset {dataset!r} maps {mapped} of its {total} voxels to sources; "
            "HDF5 would fill the rest with the fill value",
        )


def _check_written(p, ds, name, allow_missing_chunks):
    """Refuses a dataset whose chunks were not all written, or a contiguous one never
    written: HDF5 reads what is missing as the fill value. Costs the written chunks."""
    if allow_missing_chunks:
        return
    h5py = require("h5py", "HDF5")
    layout = ds.id.get_create_plist().get_layout()
    fill = ds.fillvalue
    if layout == h5py.h5d.CHUNKED and ds.chunks:
        expected = 1
        for n, c in zip(ds.shape, ds.chunks):
            expected *= -(-int(n) // int(c))
        have = int(ds.id.get_num_chunks())
        if have < expected:
            raise ReadError(
                p,
                WHAT,
                f"{expected - have} of {expected} chunks of {name!r} were never written (a "
                f"partial or unfinished file?); HDF5 would read them as the fill value "
                f"{fill}. If that is intended, pass allow_missing_chunks=True",
            )
    elif layout == h5py.h5d.CONTIGUOUS and nbytes_of(ds.shape, ds.dtype) > 0:
        if int(ds.id.get_storage_size()) == 0:
            raise ReadError(
                p,
                WHAT,
                f"{name!r} was never written (no storage allocated); HDF5 would read the "
                f"fill value {fill} everywhere. If that is intended, pass "
                "allow_missing_chunks=True",
            )


def open_hdf5(path, dataset=None, allow_external=False, allow_missing_chunks=False, **_):
    h5py = require("h5py", "HDF5")
    p = os.fspath(path)
    with wrap_errors(p, WHAT):
        f = h5py.File(p, "r")
    try:
        with wrap_errors(p, WHAT):
            if dataset is None:
                dataset = _find(h5py, p, f)
            # every link on the path checked before it is followed
            ds = _resolve(h5py, p, f, str(dataset), allow_external)
            shape, dtype = ds.shape, ds.dtype
            if dtype.kind not in "uifb":
                raise ReadError(p, WHAT, f"dataset {dataset!r} has type {dtype}, not numbers")
            check_dims(p, WHAT, shape)
            if ds.is_virtual:
                _check_virtual(h5py, p, ds, dataset, allow_external)
            elif ds.external:
                _check_external_storage(p, ds, dataset, allow_external)
            else:
                _check_written(p, ds, dataset, allow_missing_chunks)
            spacing, origin, direction = geometry(p, WHAT, [ds.attrs, f.attrs])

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
