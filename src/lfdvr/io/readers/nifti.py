"""NIfTI-1/2 (.nii, .nii.gz) through nibabel; 3D or 4D (x, y, z, t).

Geometry from nibabel's affine (the sform when its code is set, else the qform, else
pixdim): the affine's 3x3 part is split into direction (unit columns, mirroring kept)
and spacing (column lengths); a sheared affine is refused. NIfTI's world is RAS, which
is lfdvr's. ``oriented`` is True when the sform or qform code is set. The time step
(pixdim[4], in xyzt_units) is the source's ``frame_time`` in seconds.
"""

from __future__ import annotations

import os

import numpy as np

from ._common import (
    FLOAT32_MAX,
    ReadError,
    array_source,
    check_compressed_size,
    check_dims,
    check_regular_file,
    nbytes_of,
    split_axes,
    wrap_errors,
)

WHAT = "NIfTI"
_TIME_UNITS = {8: 1.0, 16: 1e-3, 24: 1e-6}  # NIfTI xyzt_units: sec, msec, usec


def open_nifti(path, dataset=None, **_):
    nib = require_nibabel()
    p = os.fspath(path)
    for hdr_ext in (".hdr", ".hdr.gz"):  # a NIfTI pair: the .img is opened too
        if p.lower().endswith(hdr_ext):
            img_path = p[: -len(hdr_ext)] + hdr_ext.replace("hdr", "img")
            if os.path.exists(img_path):
                check_regular_file(p, WHAT, img_path)
    with wrap_errors(p, WHAT):
        img = nib.load(p)
        hdr = img.header
        shape = tuple(int(s) for s in img.shape)
        dtype = np.dtype(img.get_data_dtype())
        affine = np.asarray(img.affine, dtype=np.float64)
        codes = (int(hdr["sform_code"]), int(hdr["qform_code"]))
        offset = int(getattr(img.dataobj, "offset", 0))
        sizeof_hdr = int(hdr["sizeof_hdr"])
        # nibabel moves the scaling from the header (left NaN) to the data proxy
        slope = float(getattr(img.dataobj, "slope", hdr["scl_slope"]))
        inter = float(getattr(img.dataobj, "inter", hdr["scl_inter"]))
        pixdim4 = float(hdr["pixdim"][4]) if len(shape) > 3 else 0.0
        tunits = int(hdr["xyzt_units"]) & 0x38
    if len(shape) < 3:
        raise ReadError(p, WHAT, f"expected 3D or 4D data, got shape {shape}")
    check_dims(p, WHAT, shape)
    _check_size(p, offset, sizeof_hdr, shape, dtype)
    _check_pixdim(p)
    # NIfTI: slope 0 or NaN means "no scaling"; anything else must give finite values
    if np.isfinite(slope) and slope != 0 and not np.isfinite(inter):
        raise ReadError(p, WHAT, f"scl_inter = {inter} is not finite")
    if np.isinf(slope):
        raise ReadError(p, WHAT, f"scl_slope = {slope} is not finite")
    if not np.all(np.isfinite(affine)):
        raise ReadError(p, WHAT, f"the affine is not finite: {affine.tolist()}")
    spacing, direction = split_axes(p, WHAT, affine[:3, :3])
    proxy = img.dataobj

    scaled = np.isfinite(slope) and slope != 0 and (slope, inter) != (1.0, 0.0)

    class _Checked:
        shape = proxy.shape
        dtype = np.dtype(img.get_data_dtype())
        # what a frame costs: the stored values, and nibabel's float64 copy when scaled
        bytes_per_voxel = dtype.itemsize + (8 if scaled else 0)

        def __getitem__(self, idx):
            if not scaled:
                return np.asarray(proxy[idx])
            out = np.asarray(proxy[idx])
            _check_scaled(p, out, slope, inter, self.dtype)
            return out

    frame_time = pixdim4 * _TIME_UNITS[tunits] if pixdim4 > 0 and tunits in _TIME_UNITS else None
    return array_source(
        p,
        WHAT,
        _Checked(),
        time_axis=-1,
        spacing=spacing,
        origin=tuple(float(o) for o in affine[:3, 3]),
        direction=direction if any(codes) else None,
        xyz=True,
        frame_time=frame_time,
    )


def _check_scaled(p, out, slope, inter, stored):
    """scl_slope/scl_inter must not scale a stored value beyond float32 (as which lfdvr
    renders it): an int16 with scl_slope = 1e38 would be infinite, a blank image."""
    if out.dtype.kind != "f" or out.size == 0:
        return
    with np.errstate(invalid="ignore"):
        lo, hi = float(np.nanmin(out)), float(np.nanmax(out))
    worst = lo if abs(lo) >= abs(hi) else hi
    if abs(worst) > FLOAT32_MAX and (np.isfinite(worst) or stored.kind in "iu"):
        raise ReadError(
            p,
            WHAT,
            f"scl_slope = {slope:.6g}, scl_inter = {inter:.6g} scale the stored {stored} "
            f"values to {worst:.6g}, beyond float32's range (+-{FLOAT32_MAX:.4g}): those "
            "voxels would be infinite",
        )


def require_nibabel():
    from ._common import require

    return require("nibabel", "NIfTI")


def _check_pixdim(p):
    """pixdim[1:4] as stored: nibabel quietly turns 0 into 1; lfdvr refuses it."""
    import gzip
    import struct

    opener = gzip.open if p.endswith(".gz") else open
    with wrap_errors(p, WHAT), opener(p, "rb") as f:
        b = f.read(168)
    if len(b) < 108:
        raise ReadError(p, WHAT, "truncated header")
    for e in "<>":
        size = struct.unpack(e + "i", b[:4])[0]
        if size == 348:
            pix = struct.unpack(e + "8f", b[76:108])
            break
        if size == 540 and len(b) >= 168:
            pix = struct.unpack(e + "8d", b[104:168])
            break
    else:
        return  # not NIfTI-1/2 as far as we can tell: nibabel has already said what it is
    sp = np.asarray(pix[1:4], dtype=np.float64)
    if not np.all(np.isfinite(sp)) or np.any(sp <= 0):
        raise ReadError(p, WHAT, f"voxel sizes pixdim[1:4] = {sp.tolist()} must be finite and > 0")


def _check_size(p, offset, sizeof_hdr, shape, dtype):
    """The header's data offset and size against what the file holds."""
    need = nbytes_of(shape, dtype)
    single = not (p.endswith(".hdr") or p.endswith(".img"))
    if single and offset < sizeof_hdr:
        raise ReadError(
            p, WHAT, f"vox_offset = {offset} points inside the {sizeof_hdr}-byte header"
        )
    have = os.path.getsize(p)
    if p.endswith(".gz"):
        check_compressed_size(p, WHAT, offset + need, have)
    elif have < offset + need:
        raise ReadError(p, WHAT, f"truncated: {have} bytes, the header needs {offset + need}")
