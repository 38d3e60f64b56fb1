"""A seeded corpus of mutated volume files for every reader, and the worker that reads them.

``build(folder, n_per_seed, seed)`` writes valid seed files (one or more per format) and
their mutants (truncations, byte flips, inserted/deleted bytes, header numbers replaced
by hostile values) and returns the mutant paths. ``python fuzz_corpus.py LIMIT_MB FILE...``
reads each file under an address-space limit and prints one JSON line per file:
``{"path", "outcome": "ok" | "ReadError" | "<other exception>", "message"}``.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import sys
import zlib

import numpy as np

HOSTILE = [
    b"0",
    b"-5",
    b"-1",
    b"1e39",
    b"nan",
    b"inf",
    b"99999999999",
    b"2147483648",
    b"4294967297",
    b"3.5",
    b"",
    b"x",
]


def _data(shape=(3, 4, 5), dtype=np.float32):
    return (np.arange(int(np.prod(shape))) % 251).reshape(shape).astype(dtype)


def _seeds(folder):
    """{name: path} of small valid files, one per format/encoding."""
    import h5py
    import nibabel as nib
    import nrrd
    import tifffile
    import zarr

    d = _data()
    out = {}

    def path(name):
        p = os.path.join(folder, "seeds", name)
        os.makedirs(os.path.dirname(p), exist_ok=True)
        out[name] = p
        return p

    np.save(path("a.npy"), d)
    np.savez(path("a.npz"), data=d, spacing=[1, 2, 3])
    hdr = (
        "ObjectType = Image\nNDims = 3\nBinaryData = True\nBinaryDataByteOrderMSB = False\n"
        "TransformMatrix = 1 0 0 0 1 0 0 0 1\nOffset = 0 0 0\nElementSpacing = 1 1 2\n"
        "DimSize = 5 4 3\nElementType = MET_FLOAT\n"
    )
    with open(path("a.mha"), "wb") as f:
        f.write((hdr + "ElementDataFile = LOCAL\n").encode() + d.tobytes())
    with open(path("z.mha"), "wb") as f:
        f.write(
            (
                hdr.replace("ElementType", "CompressedData = True\nElementType")
                + "ElementDataFile = LOCAL\n"
            ).encode()
            + zlib.compress(d.tobytes())
        )
    nrrd.write(
        path("a.nrrd"),
        d,
        {
            "encoding": "raw",
            "space": "left-posterior-superior",
            "space directions": np.diag([1.0, 1, 2]),
            "space origin": [0.0, 0, 0],
        },
        index_order="C",
    )
    nrrd.write(path("g.nrrd"), d, {"encoding": "gzip", "spacings": [1.0, 1, 2]}, index_order="C")
    nrrd.write(path("t.nrrd"), d, {"encoding": "ascii"}, index_order="C")
    img = nib.Nifti1Image(d.transpose(2, 1, 0), np.diag([1.0, 1, 2, 1]))
    nib.save(img, path("a.nii"))
    nib.save(img, path("a.nii.gz"))
    with h5py.File(path("a.h5"), "w") as f:
        f.create_dataset("v", data=d).attrs["spacing"] = [1, 1, 2]
    tifffile.imwrite(path("a.tif"), d.astype(np.uint16), photometric="minisblack")
    raw = d.tobytes()
    body = np.array([1, len(raw), len(raw)], "<u4").tobytes()
    comp = zlib.compress(raw)
    vti = (
        (
            b'<?xml version="1.0"?><VTKFile type="ImageData" version="1.0" '
            b'byte_order="LittleEndian" header_type="UInt32" compressor="vtkZLibDataCompressor">'
            b'<ImageData WholeExtent="0 4 0 3 0 2" Origin="0 0 0" Spacing="1 1 2">'
            b'<Piece Extent="0 4 0 3 0 2"><PointData Scalars="v">'
            b'<DataArray type="Float32" Name="v" format="appended" offset="0"/>'
            b'</PointData></Piece></ImageData><AppendedData encoding="raw">_'
        )
        + body
        + np.array([len(comp)], "<u4").tobytes()
        + comp
        + b"</AppendedData></VTKFile>"
    )
    with open(path("z.vti"), "wb") as f:
        f.write(vti)
    text = (
        '<?xml version="1.0"?><VTKFile type="ImageData" version="1.0" byte_order="LittleEndian">'
        '<ImageData WholeExtent="0 4 0 3 0 2" Origin="0 0 0" Spacing="1 1 2">'
        '<Piece Extent="0 4 0 3 0 2"><PointData Scalars="v">'
        f'<DataArray type="Float32" Name="v" format="ascii">{" ".join(map(str, d.ravel()))}'
        "</DataArray></PointData></Piece></ImageData></VTKFile>"
    )
    with open(path("t.vti"), "w") as f:
        f.write(text)
    z = zarr.open_array(
        os.path.join(folder, "seeds", "a.zarr"),
        mode="w",
        shape=d.shape,
        chunks=(2, 2, 5),
        dtype=d.dtype,
    )
    z[:] = d + 1
    out["a.zarr"] = os.path.join(folder, "seeds", "a.zarr")
    out["series"] = _dicom_series(os.path.join(folder, "seeds", "series"), d.astype(np.int16))
    return out


def _dicom_series(folder, d):
    import pydicom
    from pydicom.dataset import FileMetaDataset
    from pydicom.uid import CTImageStorage, ExplicitVRLittleEndian

    os.makedirs(folder, exist_ok=True)
    for k in range(d.shape[0]):
        meta = FileMetaDataset()
        meta.MediaStorageSOPClassUID = CTImageStorage
        meta.MediaStorageSOPInstanceUID = f"1.2.3.4.{k + 1}"
        meta.TransferSyntaxUID = ExplicitVRLittleEndian
        ds = pydicom.Dataset()
        ds.file_meta = meta
        ds.SOPClassUID, ds.SOPInstanceUID = CTImageStorage, meta.MediaStorageSOPInstanceUID
        ds.SeriesInstanceUID, ds.Modality = "1.2.3.9", "CT"
        ds.Rows, ds.Columns = d.shape[1], d.shape[2]
        ds.SamplesPerPixel, ds.PhotometricInterpretation = 1, "MONOCHROME2"
        ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 16, 16, 15, 1
        ds.PixelSpacing = [1.0, 1.0]
        ds.ImageOrientationPatient = [1, 0, 0, 0, 1, 0]
        ds.ImagePositionPatient = [0.0, 0.0, 2.0 * k]
        ds.RescaleSlope, ds.RescaleIntercept = 1, -10
        ds.PixelData = d[k].astype("<i2").tobytes()
        ds.save_as(os.path.join(folder, f"IM{k}.dcm"), enforce_file_format=True)
    return folder


def _mutate(raw: bytes, rng) -> bytes:
    kind = rng.integers(5)
    n = len(raw)
    if kind == 0 and n > 1:  # truncation
        return raw[: int(rng.integers(0, n))]
    if kind == 1:  # byte flips
        b = bytearray(raw)
        for _ in range(int(rng.integers(1, 9))):
            i = int(rng.integers(n))
            b[i] ^= 1 << int(rng.integers(8))
        return bytes(b)
    if kind == 2:  # insert or delete a run of bytes
        i = int(rng.integers(n))
        if rng.integers(2):
            return (
                raw[:i] + bytes(rng.integers(0, 256, int(rng.integers(1, 64)), np.uint8)) + raw[i:]
            )
        return raw[:i] + raw[i + int(rng.integers(1, 64)) :]
    # a number in the (text part of the) header replaced by a hostile value
    head = raw[:4096]
    nums = [m for m in re.finditer(rb"-?\d+(\.\d+)?(e[-+]?\d+)?", head)]
    if not nums:
        return raw[: n // 2]
    m = nums[int(rng.integers(len(nums)))]
    return raw[: m.start()] + HOSTILE[int(rng.integers(len(HOSTILE)))] + raw[m.end() :]


def build(folder, n_per_seed=24, seed=20261216) -> list[str]:
    """Mutants of every seed; a folder seed (Zarr, DICOM) gets one of its files mutated."""
    rng = np.random.default_rng(seed)
    paths = []
    for name, src in _seeds(folder).items():
        for m in range(n_per_seed):
            dst = os.path.join(folder, "mutants", f"{m:03d}_{name}")
            if os.path.isdir(src):
                shutil.copytree(src, dst)
                files = sorted(os.path.join(r, f) for r, _, fs in os.walk(dst) for f in fs)
                target = files[int(rng.integers(len(files)))]
            else:
                os.makedirs(os.path.dirname(dst), exist_ok=True)
                target = dst
                shutil.copy(src, dst)
            with open(target, "rb") as f:
                raw = f.read()
            with open(target, "wb") as f:
                f.write(_mutate(raw, rng))
            paths.append(dst)
    return paths


def _read_all(path):
    from lfdvr.io import read_sequence

    steps = 0
    for v in read_sequence(path):
        assert np.all(np.isfinite(v.spacing)) and np.all(v.spacing > 0)
        assert np.all(np.isfinite(v.origin))
        steps += 1
    return steps


def main(argv):
    import resource

    limit = int(argv[0]) << 20
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    from lfdvr.io import ReadError

    for path in argv[1:]:
        print(json.dumps({"path": path, "outcome": "start"}), flush=True)
        try:
            steps = _read_all(path)
            rec = {"outcome": "ok", "message": f"{steps} steps"}
        except ReadError as e:
            rec = {"outcome": "ReadError", "message": str(e)}
        except BaseException as e:  # noqa: BLE001  (everything else is a finding)
            import traceback

            rec = {"outcome": type(e).__name__, "message": traceback.format_exc()[-1500:]}
        rec["path"] = path
        print(json.dumps(rec), flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
