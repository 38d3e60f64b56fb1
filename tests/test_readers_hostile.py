"""Hostile files that used to hang a reader, exhaust its memory or return a wrong picture
without an error (issue 29). Each is built here, then read in its own process under an
address-space limit (RLIMIT_AS) with the read bounded to a few seconds: the only outcome
allowed is a ReadError whose message says what is wrong. FIFOs prove the "no hang" part:
opening one for reading blocks until a writer comes, which none does."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from lfdvr.io import ReadError, read_volume

#: Address space a child may use: the libraries take about 0.5 GiB of it, and every
#: hostile file here declares more data than the rest.
LIMIT = 3 << 29  # 1.5 GiB
#: Seconds a read may take in the child (imports not counted); past that it is killed.
READ_S = 5

_CHILD = r"""
import faulthandler, json, resource, sys, time
limit, read_s, cases = int(sys.argv[1]), float(sys.argv[2]), json.loads(sys.argv[3])
resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
import h5py, nibabel, nrrd, pydicom, zarr  # imported before any clock starts
from lfdvr.io import ReadError, read_volume
for path, options in cases:
    faulthandler.dump_traceback_later(read_s, exit=True)  # a hang ends the child
    t0 = time.perf_counter()
    try:
        v = read_volume(path, **options)
        out = {"outcome": "ok", "message": f"{v.data.shape} {v.data.dtype}"}
    except ReadError as e:
        out = {"outcome": "ReadError", "message": str(e)}
    except BaseException as e:
        out = {"outcome": type(e).__name__, "message": str(e)[:2000]}
    faulthandler.cancel_dump_traceback_later()
    out["seconds"] = time.perf_counter() - t0
    print(json.dumps(out), flush=True)
"""


class Refusals:
    """Cases gathered by `refused`, then read one after the other in one fresh, limited
    process (each read under its own READ_S watchdog); every one must be a ReadError whose
    message holds the words given. Use as ``with Refusals() as r: r.refused(...)``."""

    def __init__(self):
        self.cases = []

    def refused(self, path, *words, **options):
        self.cases.append((str(path), words, options))

    def __enter__(self):
        return self

    def __exit__(self, kind, *_):
        if kind is None and self.cases:
            check_refused(self.cases)


def check_refused(cases):
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", PYTHONWARNINGS="ignore")
    todo = json.dumps([(path, options) for path, _, options in cases])
    cmd = [sys.executable, "-c", _CHILD, str(LIMIT), str(READ_S), todo]
    try:
        proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)
        out, err, rc = proc.stdout, proc.stderr, proc.returncode
    except subprocess.TimeoutExpired as e:
        out = e.stdout.decode() if isinstance(e.stdout, bytes) else (e.stdout or "")
        err, rc = "", "timeout (120 s, startup included)"
    results = [json.loads(ln) for ln in out.splitlines() if ln.startswith("{")]
    for (path, words, options), r in zip(cases, results):
        what = f"{os.path.basename(path)} {options or ''}"
        assert r["outcome"] == "ReadError", f"{what}: {r['outcome']}: {r['message']}"
        for w in words:
            assert w.lower() in r["message"].lower(), f"{what}: {w!r} not in: {r['message']}"
        assert r["seconds"] < READ_S
    if len(results) < len(cases):
        path, _, options = cases[len(results)]
        pytest.fail(
            f"reading {path} {options or ''} died (rc={rc}: a hang past {READ_S} s, or an "
            f"out-of-memory kill): {err[-1500:]}"
        )


def fifo(path):
    os.mkfifo(path)
    return path


# ------------------------------------------------------------------ HDF5


@pytest.fixture
def h5py():
    return pytest.importorskip("h5py")


def _h5(path):
    """A 4x4x4 float32 dataset "data" holding 0..63."""
    import h5py

    with h5py.File(path, "w") as f:
        f.create_dataset("data", data=np.arange(64, dtype="f4").reshape(4, 4, 4))
    return path


def test_hdf5_external_links(tmp_path, h5py):
    (tmp_path / "sub").mkdir()
    other = _h5(tmp_path / "other.h5")  # a file elsewhere on disk
    _h5(tmp_path / "sub" / "near.h5")
    fifo(tmp_path / "sub" / "pipe.h5")
    p = tmp_path / "sub" / "link.h5"
    with h5py.File(p, "w") as f:
        f["abs"] = h5py.ExternalLink(str(other), "/data")
        f["rel"] = h5py.ExternalLink("../other.h5", "/data")
        f["grp"] = h5py.ExternalLink(str(other), "/")
        f["soft"] = h5py.SoftLink("/grp/data")  # through a link into the other file
        f["near"] = h5py.ExternalLink("near.h5", "/data")
        f["pipe"] = h5py.ExternalLink("pipe.h5", "/data")
    with Refusals() as r:
        for name in ("abs", "rel", "soft", "near"):
            r.refused(p, "link", "allow_external", dataset=name)
        for name in ("abs", "rel", "soft"):  # allowed: inside the file's folder only
            r.refused(p, "outside", "other.h5", dataset=name, allow_external=True)
        r.refused(p, "fifo", "pipe.h5", dataset="pipe", allow_external=True)
        r.refused(p, "no 3d/4d dataset", "links are not searched")
    v = read_volume(p, dataset="near", allow_external=True)
    np.testing.assert_array_equal(v.data.ravel(), np.arange(64))
    v = read_volume(p, dataset="soft", allow_external=str(tmp_path))  # a folder named
    np.testing.assert_array_equal(v.data.ravel(), np.arange(64))


def test_hdf5_virtual_dataset_needs_its_sources(tmp_path, h5py):
    _h5(tmp_path / "src.h5")
    fifo(tmp_path / "fifo.h5")
    for name, source, part in (
        ("vds", "src.h5", slice(None)),
        ("gone", "absent.h5", slice(None)),  # HDF5 would read the fill value for it
        ("pipe", "fifo.h5", slice(None)),
        ("half", "src.h5", slice(0, 2)),  # half the voxels mapped to nothing
    ):
        layout = h5py.VirtualLayout(shape=(4, 4, 4), dtype="f4")
        layout[part] = h5py.VirtualSource(source, "data", shape=(4, 4, 4))[part]
        with h5py.File(tmp_path / f"{name}.h5", "w") as f:
            f.create_virtual_dataset("v", layout, fillvalue=0)
    with Refusals() as r:
        r.refused(tmp_path / "vds.h5", "virtual", "src.h5", "allow_external")
        r.refused(tmp_path / "gone.h5", "virtual", "absent.h5", "missing", allow_external=True)
        r.refused(tmp_path / "pipe.h5", "fifo", "fifo.h5", allow_external=True)
        r.refused(tmp_path / "half.h5", "maps 32 of its 64 voxels", allow_external=True)
    v = read_volume(tmp_path / "vds.h5", allow_external=True)
    np.testing.assert_array_equal(v.data.ravel(), np.arange(64))


def test_hdf5_external_raw_storage(tmp_path, h5py):
    np.arange(64, dtype="<f4").tofile(tmp_path / "full.bin")
    np.arange(8, dtype="<f4").tofile(tmp_path / "short.bin")  # 32 of 256 bytes
    fifo(tmp_path / "pipe.bin")
    for name in ("full", "short", "pipe"):
        with h5py.File(tmp_path / f"{name}.h5", "w") as f:
            f.create_dataset("v", shape=(4, 4, 4), dtype="<f4", external=[(f"{name}.bin", 0, 256)])
    with Refusals() as r:
        r.refused(tmp_path / "full.h5", "external", "full.bin", "allow_external")
        r.refused(tmp_path / "short.h5", "truncated", "short.bin", "32", allow_external=True)
        r.refused(tmp_path / "pipe.h5", "fifo", "pipe.bin", allow_external=True)
    v = read_volume(tmp_path / "full.h5", allow_external=True)
    np.testing.assert_array_equal(v.data.ravel(), np.arange(64))


def test_hdf5_prefix_variables_are_refused_when_following(tmp_path, h5py, monkeypatch):
    """HDF5 searches these folders first: the files it would open are not the ones checked."""
    np.arange(64, dtype="<f4").tofile(tmp_path / "full.bin")
    with h5py.File(tmp_path / "full.h5", "w") as f:
        f.create_dataset("v", shape=(4, 4, 4), dtype="<f4", external=[("full.bin", 0, 256)])
    monkeypatch.setenv("HDF5_EXTFILE_PREFIX", str(tmp_path / "elsewhere"))
    with pytest.raises(ReadError, match="HDF5_EXTFILE_PREFIX is set"):
        read_volume(tmp_path / "full.h5", allow_external=True)


def test_hdf5_unwritten_chunks_are_refused_before_allocating(tmp_path, h5py):
    with h5py.File(tmp_path / "sparse.h5", "w") as f:  # 1024^3 float32 (4 GiB), 1 chunk
        d = f.create_dataset("v", shape=(1024,) * 3, dtype="f4", chunks=(64,) * 3)
        d[:64, :64, :64] = 1.0
    with h5py.File(tmp_path / "empty.h5", "w") as f:  # nothing written: a few KB
        f.create_dataset("v", shape=(1024,) * 3, dtype="f4", chunks=(64,) * 3)
    assert os.path.getsize(tmp_path / "empty.h5") < 4096
    with h5py.File(tmp_path / "contig.h5", "w") as f:  # contiguous, never written
        f.create_dataset("v", shape=(4, 4, 4), dtype="f4")
    with Refusals() as r:
        r.refused(tmp_path / "sparse.h5", "4095 of 4096 chunks", "never written", "allow_missing")
        r.refused(tmp_path / "empty.h5", "4096 of 4096 chunks")
        # asked for: the fill values, but only what memory allows (4 GiB > 1.5 GiB)
        r.refused(tmp_path / "empty.h5", "memory", "4.00 GiB", allow_missing_chunks=True)
        r.refused(tmp_path / "contig.h5", "never written")
    assert read_volume(tmp_path / "contig.h5", allow_missing_chunks=True).shape == (4, 4, 4)


# ------------------------------------------------------------------ NIfTI, float64


def test_nifti_scaling_beyond_float32_and_float64_beyond_float32(tmp_path):
    nib = pytest.importorskip("nibabel")
    a = np.arange(1, 9, dtype=np.int16).reshape(2, 2, 2)
    img = nib.Nifti1Image(a, np.eye(4))
    img.header.set_slope_inter(1e38, 0)  # every voxel but the smallest three infinite
    nib.save(img, tmp_path / "slope.nii")
    img.header.set_slope_inter(-1e38, -3e38)
    nib.save(img, tmp_path / "inter.nii")
    img.header.set_slope_inter(2.0, 1.0)  # an ordinary rescale
    nib.save(img, tmp_path / "fine.nii")
    big = np.ones((2, 2, 2))
    big[1, 1, 1] = -1e300
    np.save(tmp_path / "big.npy", big)
    nib.save(nib.Nifti1Image(big, np.eye(4)), tmp_path / "big.nii")
    with Refusals() as r:
        r.refused(tmp_path / "slope.nii", "scl_slope = 1e+38", "scl_inter = 0", "float32")
        r.refused(tmp_path / "inter.nii", "scl_slope = -1e+38", "scl_inter = -3e+38", "float32")
        r.refused(tmp_path / "big.npy", "-1e+300", "float32")
        r.refused(tmp_path / "big.nii", "-1e+300", "float32")
    v = read_volume(tmp_path / "fine.nii")
    np.testing.assert_array_equal(v.data, 2.0 * a.transpose(2, 1, 0) + 1.0)
    big[1, 1, 1] = np.inf  # infinite already: kept, not a conversion loss
    np.save(tmp_path / "inf.npy", big)
    assert read_volume(tmp_path / "inf.npy").data.dtype == np.float32


# ------------------------------------------------------------------ NRRD, MetaImage


_NHDR = "NRRD0004\ntype: float\ndimension: 3\nsizes: 2 2 2\nencoding: raw\nendian: little\n"
_MHD = "NDims = 3\nDimSize = 4 4 4\nElementType = MET_FLOAT\n"


def test_data_files_that_are_the_header_or_not_files(tmp_path):
    nib = pytest.importorskip("nibabel")
    nib.save(nib.Nifti1Pair(np.zeros((2, 2, 2), np.float32), np.eye(4)), tmp_path / "pair.hdr")
    os.remove(tmp_path / "pair.img")
    fifo(tmp_path / "pair.img")  # the NIfTI pair's data
    fifo(tmp_path / "pipe.raw")
    (tmp_path / "self.nhdr").write_text(_NHDR + "data file: self.nhdr\n")
    (tmp_path / "pipe.nhdr").write_text(_NHDR + "data file: pipe.raw\n")
    (tmp_path / "dev.nhdr").write_text(_NHDR + "data file: /dev/zero\n")
    (tmp_path / "self.mhd").write_text(_MHD + "ElementDataFile = self.mhd\n")
    (tmp_path / "pipe.mhd").write_text(_MHD + "ElementDataFile = pipe.raw\n")
    with Refusals() as r:
        r.refused(tmp_path / "self.nhdr", "header itself")
        r.refused(tmp_path / "pipe.nhdr", "fifo", "pipe.raw")
        r.refused(tmp_path / "dev.nhdr", "outside the header's folder")
        r.refused(tmp_path / "dev.nhdr", "character device", allow_external=True)
        r.refused(fifo(tmp_path / "a.nrrd"), "fifo")  # the header itself a FIFO
        r.refused(tmp_path / "self.mhd", "header itself")
        r.refused(tmp_path / "pipe.mhd", "fifo", "pipe.raw")
        r.refused(fifo(tmp_path / "a.mha"), "fifo")
        r.refused(tmp_path / "pair.hdr", "fifo", "pair.img", format="nifti")


def test_nrrd_and_metaimage_skips_bounded_by_the_file(tmp_path):
    p = tmp_path / "lines.nrrd"
    p.write_bytes((_NHDR + "line skip: 2000000000\n\n").encode() + bytes(32))
    assert os.path.getsize(p) < 200
    raw_skip = _NHDR + "byte skip: 9000000000000\n\n"
    (tmp_path / "bytes.nrrd").write_bytes(raw_skip.encode() + bytes(32))
    (tmp_path / "gz.nrrd").write_bytes(raw_skip.replace("raw", "gzip").encode())
    (tmp_path / "short.raw").write_bytes(bytes(16))  # 16 of 256 bytes
    (tmp_path / "end.mhd").write_text(_MHD + "HeaderSize = -1\nElementDataFile = short.raw\n")
    big = "HeaderSize = 1000000000000\nElementDataFile = short.raw\n"
    (tmp_path / "big.mhd").write_text(_MHD + big)
    (tmp_path / "z.mhd").write_text(_MHD + "CompressedData = True\n" + big)
    with Refusals() as r:
        r.refused(p, "line skip", "2000000000")
        r.refused(tmp_path / "bytes.nrrd", "byte skip", "9000000000000")
        r.refused(tmp_path / "gz.nrrd", "byte skip", "9000000000000")
        r.refused(tmp_path / "end.mhd", "truncated", "16", "256")  # was an OverflowError
        r.refused(tmp_path / "big.mhd", "HeaderSize = 1000000000000", "16-byte")
        r.refused(tmp_path / "z.mhd", "HeaderSize = 1000000000000")


# ------------------------------------------------------------------ Zarr, DICOM


def test_zarr_v3_10e18_chunks_fails_fast(tmp_path):
    pytest.importorskip("zarr")
    meta = {
        "zarr_format": 3,
        "node_type": "array",
        "shape": [10**6] * 3,
        "data_type": "uint8",
        "chunk_grid": {"name": "regular", "configuration": {"chunk_shape": [1, 1, 1]}},
        "chunk_key_encoding": {"name": "default", "configuration": {"separator": "/"}},
        "fill_value": 0,
        "codecs": [{"name": "bytes"}],
        "attributes": {},
    }
    for name in ("empty.zarr", "one.zarr"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "zarr.json").write_text(json.dumps(meta))
    assert os.path.getsize(tmp_path / "empty.zarr" / "zarr.json") < 400
    (tmp_path / "one.zarr" / "c" / "0" / "0").mkdir(parents=True)  # one chunk on disk
    (tmp_path / "one.zarr" / "c" / "0" / "0" / "0").write_bytes(b"\x07")
    with Refusals() as r:
        r.refused(tmp_path / "empty.zarr", "1000000000000000000 of 1000000000000000000 chunks")
        r.refused(tmp_path / "one.zarr", "at least 999999999999999999 of", "missing")
        # asked for: fill values, but a 10^18-byte frame is refused by the memory guard
        r.refused(tmp_path / "empty.zarr", "memory", allow_missing_chunks=True)


def _dicom_frames(path, nframes, pixel_bytes):
    import pydicom
    from pydicom.dataset import Dataset, FileMetaDataset
    from pydicom.uid import ExplicitVRLittleEndian, generate_uid

    meta = FileMetaDataset()
    meta.MediaStorageSOPClassUID = "1.2.840.10008.5.1.4.1.1.7.3"  # multi-frame grayscale
    meta.MediaStorageSOPInstanceUID = generate_uid()
    meta.TransferSyntaxUID = ExplicitVRLittleEndian
    ds = Dataset()
    ds.file_meta = meta
    ds.SOPClassUID = meta.MediaStorageSOPClassUID
    ds.SOPInstanceUID = meta.MediaStorageSOPInstanceUID
    ds.SeriesInstanceUID = generate_uid()
    ds.Rows, ds.Columns, ds.NumberOfFrames = 2, 2, nframes
    ds.SamplesPerPixel, ds.PhotometricInterpretation = 1, "MONOCHROME2"
    ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 16, 16, 15, 0
    ds.PixelData = bytes(pixel_bytes)
    pydicom.dcmwrite(path, ds, enforce_file_format=True)
    return path


def test_dicom_billion_frames_in_a_tiny_file(tmp_path):
    pytest.importorskip("pydicom")
    p = _dicom_frames(tmp_path / "frames.dcm", 10**9, 16)  # two frames' worth
    assert os.path.getsize(p) < 1000
    with Refusals() as r:
        r.refused(p, "NumberOfFrames = 1000000000", "needs 8000000000 bytes", "holds 16 bytes")
    v = read_volume(_dicom_frames(tmp_path / "two.dcm", 2, 16))
    assert v.shape == (2, 2, 2)


def test_read_errors_in_process_are_read_errors(tmp_path):
    """The same refusals reach a caller in this process as ReadError (not OverflowError)."""
    (tmp_path / "short.raw").write_bytes(bytes(16))
    p = tmp_path / "end.mhd"
    p.write_text(_MHD + "HeaderSize = -1\nElementDataFile = short.raw\n")
    with pytest.raises(ReadError, match="end.mhd.*truncated"):
        read_volume(p)
