"""Files whose headers lie, decompression bombs, library errors: one ReadError each, naming
the file and the problem; also the Volume contract (frozen, direction) and the inputs."""

import os
import struct
import zlib

import numpy as np
import pytest
from test_readers import vol_data, write_mhd

import lfdvr
from lfdvr._volume import Volume
from lfdvr.io import ReadError, probe, read_sequence, read_volume


def peak_mb():
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


# ------------------------------------------------------------------ Volume


def test_volume_is_frozen_and_read_only():
    a = np.zeros((2, 3, 4), np.float32)
    v = Volume(a)
    for name in ("data", "spacing", "origin", "direction", "oriented"):
        with pytest.raises(AttributeError, match=f"Volume.{name} is read-only"):
            setattr(v, name, getattr(v, name))
    with pytest.raises(ValueError):
        v.data[0, 0, 0] = 1
    with pytest.raises(ValueError):
        v.spacing[0] = 0
    assert np.shares_memory(v.data, a)  # a view, not a copy
    assert a.flags.writeable  # the caller's array is left alone


def test_volume_direction_validation():
    r = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])
    v = Volume(np.zeros((2, 2, 2), np.uint8), (1, 2, 3), (1, 1, 1), r)
    assert v.oriented
    np.testing.assert_allclose(v.index_to_world[:3, :3], r * [1, 2, 3])
    np.testing.assert_allclose(v.center, [1 - 1.0, 1 + 0.5, 1 + 1.5])
    assert v.radius == pytest.approx(0.5 * np.sqrt(1 + 4 + 9))
    lo, hi = v.bounds
    np.testing.assert_allclose(hi - lo, [1, 2, 3])
    near = r + 1e-6
    np.testing.assert_allclose(
        Volume(v.data, direction=near).direction.T @ Volume(v.data, direction=near).direction,
        np.eye(3),
        atol=1e-12,
    )
    with pytest.raises(ValueError, match="orthonormal"):
        Volume(v.data, direction=np.diag([1.0, 2.0, 1.0]))
    with pytest.raises(ValueError, match="finite"):
        Volume(v.data, direction=np.full((3, 3), np.nan))
    with pytest.raises(ValueError, match="3x3"):
        Volume(v.data, direction=np.eye(2))


def test_volume_dtypes():
    be = np.arange(8, dtype=">f4").reshape(2, 2, 2)
    v = Volume(be)
    assert v.data.dtype.isnative and v.data.dtype == np.float32
    np.testing.assert_array_equal(v.data, be)
    assert (
        Volume(np.zeros((2, 2, 2), np.int16)).data.dtype == np.int16
    )  # CT: kept, the kernels read it
    assert Volume(np.zeros((2, 2, 2), np.int8)).data.dtype == np.int8
    with pytest.raises(TypeError, match="dtype"):
        Volume(np.zeros((2, 2, 2), np.int32))


def test_import_lfdvr_gives_io():
    assert lfdvr.io.read_volume is read_volume
    assert issubclass(lfdvr.io.ReadError, ValueError)


# ------------------------------------------------------------------ inputs


def test_folder_of_nrrd_is_a_sequence_and_patterns(tmp_path):
    nrrd = pytest.importorskip("nrrd")
    for t in range(3):
        nrrd.write(str(tmp_path / f"step_{t:03d}.nrrd"), vol_data() + t, index_order="C")
    (tmp_path / "notes.txt").write_text("not data")
    for src in (tmp_path, str(tmp_path / "*.nrrd"), str(tmp_path / "step_%03d.nrrd")):
        frames = list(read_sequence(src))
        assert [float(f.data[0, 0, 0]) for f in frames] == [0.0, 1.0, 2.0]
        assert probe(src)["nframes"] == 3
    assert float(read_volume(str(tmp_path / "*.nrrd"), time=-1).data[0, 0, 0]) == 2.0


def test_dataset_not_ignored_for_single_array_formats(tmp_path):
    np.save(tmp_path / "a.npy", vol_data())
    with pytest.raises(ValueError, match="dataset='x' does not apply"):
        read_volume(tmp_path / "a.npy", dataset="x")


def test_unknown_option_refused(tmp_path):
    np.save(tmp_path / "a.npy", vol_data())
    with pytest.raises(TypeError, match="allow_everything"):
        read_volume(tmp_path / "a.npy", allow_everything=True)


# ------------------------------------------------------------------ MetaImage lies


def mhd_text(dims, etype="MET_FLOAT", extra=""):
    return f"NDims = 3\nDimSize = {dims}\nElementType = {etype}\n{extra}ElementDataFile = a.raw\n"


@pytest.mark.parametrize(
    "header, match",
    [
        (mhd_text("7 6 4"), "larger than the header declares"),  # DimSize smaller than data
        (mhd_text("7 6 5", "MET_DOUBLE"), "truncated"),  # ElementType vs raw size
        (mhd_text("7 6 5", "MET_UCHAR"), "larger than the header declares"),
        (mhd_text("7 6 5", extra="HeaderSize = -5\n"), "HeaderSize = -5"),
        (mhd_text("7 6 -5"), "every size must be >= 1"),
        (mhd_text("7 6 5", extra="ElementSpacing = 1 0 1\n"), "must be > 0"),
        (mhd_text("7 6 5", extra="ElementSpacing = 1 nan 1\n"), "must be finite"),
        (mhd_text("7 6 5", extra="TransformMatrix = 1 0 0 1 1 0 0 0 1\n"), "sheared"),
        (mhd_text("99999999999999999999 6 5"), "sizes|truncated"),
    ],
)
def test_metaimage_lies(tmp_path, header, match):
    write_mhd(str(tmp_path / "a.mhd"), vol_data(), (1, 1, 1), (0, 0, 0))
    (tmp_path / "a.mhd").write_text(header)
    with pytest.raises(ReadError, match=match) as e:
        read_volume(tmp_path / "a.mhd")
    assert "a.mhd" in str(e.value) and "MetaImage" in str(e.value)


def test_metaimage_external_data_file(tmp_path):
    (tmp_path / "sub").mkdir()
    np.zeros(8, "<f4").tofile(tmp_path / "outside.raw")
    (tmp_path / "sub" / "a.mhd").write_text(
        "NDims = 3\nDimSize = 2 2 2\nElementType = MET_FLOAT\nElementDataFile = ../outside.raw\n"
    )
    with pytest.raises(ReadError, match="outside the header's folder.*allow_external"):
        read_volume(tmp_path / "sub" / "a.mhd")
    assert read_volume(tmp_path / "sub" / "a.mhd", allow_external=True).shape == (2, 2, 2)


# ------------------------------------------------------------------ decompression bombs


def bomb():
    """About 1.5 MB of zlib stream that inflates to 1.5 GB (built from one flushed 1 MB
    block repeated; the checksum at its end is never reached)."""
    c = zlib.compressobj(9)
    chunk = bytes(1 << 20)
    head = c.compress(chunk) + c.flush(zlib.Z_FULL_FLUSH)
    mid = c.compress(chunk) + c.flush(zlib.Z_FULL_FLUSH)
    return head + mid * 1499 + c.flush()


def test_metaimage_zlib_bomb_stops_at_declared_size(tmp_path):
    b = bomb()
    p = tmp_path / "b.mha"
    hdr = (
        "NDims = 3\nDimSize = 4 4 4\nElementType = MET_UCHAR\nCompressedData = True\n"
        "ElementDataFile = LOCAL\n"
    )
    p.write_bytes(hdr.encode() + b)
    before = peak_mb()
    with pytest.raises(ReadError, match="more than the 64 bytes declared"):
        read_volume(p)
    assert peak_mb() - before < 200  # nowhere near the 1.5 GB the stream would give


def test_vti_zlib_bomb_and_block_size_lie(tmp_path):
    from test_readers import vti_text

    d = vol_data((4, 4, 4))
    b = bomb()
    hdr = np.array([1, 256, 256, len(b)], "<u4").tobytes()
    p = tmp_path / "b.vti"
    p.write_bytes(
        vti_text(
            d,
            (1, 1, 1),
            (0, 0, 0),
            "",
            'format="appended" offset="0"',
            appended=hdr + b,
            compressor="vtkZLibDataCompressor",
        )
    )
    before = peak_mb()
    with pytest.raises(ReadError, match="more than the 256 bytes declared"):
        read_volume(p)
    assert peak_mb() - before < 200
    # a Float32 array whose block holds Float64's worth of bytes
    raw = d.astype("<f8").tobytes()
    p.write_bytes(
        vti_text(
            d,
            (1, 1, 1),
            (0, 0, 0),
            "",
            'format="appended" offset="0"',
            appended=np.array([len(raw)], "<u4").tobytes() + raw,
        )
    )
    with pytest.raises(ReadError, match="declares 512 bytes.*need 256"):
        read_volume(p)


def test_nrrd_gzip_bomb_and_ascii_truncated(tmp_path):
    pytest.importorskip("nrrd")
    import gzip

    p = tmp_path / "b.nrrd"
    payload = gzip.compress(bytes(50 << 20), 9)
    p.write_bytes(
        b"NRRD0004\ntype: uint8\ndimension: 3\nsizes: 4 4 4\nencoding: gzip\n\n" + payload
    )
    before = peak_mb()
    with pytest.raises(ReadError, match="more than the 64 bytes declared"):
        read_volume(p)
    assert peak_mb() - before < 40
    p.write_bytes(
        b"NRRD0004\ntype: float\ndimension: 3\nsizes: 2 2 2\nencoding: ascii\n\n1 2 3 4 5 6 7 8.5"
    )  # the last number cut: 8.5 of 8.25?
    with pytest.raises(ReadError, match="middle of a number"):
        read_volume(p)
    p.write_bytes(
        b"NRRD0004\ntype: float\ndimension: 3\nsizes: 2 2 2\nencoding: ascii\n\n1 2 3 4 5 6 7\n"
    )
    with pytest.raises(ReadError, match="7 numbers, the header declares 8"):
        read_volume(p)
    p.write_bytes(
        b"NRRD0004\ntype: float\ndimension: 3\nsizes: 2 2 2\nencoding: ascii\n"
        b"space dimension: 3\nspace directions: (1,0,0) (0,1,0)\n\n1 2 3 4 5 6 7 8\n"
    )
    with pytest.raises(ReadError, match="space directions"):
        read_volume(p)


def test_nifti_lies(tmp_path):
    nib = pytest.importorskip("nibabel")
    p = tmp_path / "a.nii"
    nib.save(nib.Nifti1Image(vol_data().transpose(2, 1, 0), np.eye(4)), p)
    raw = bytearray(p.read_bytes())
    raw[108:112] = struct.pack("<f", 0.0)  # vox_offset = 0: the header read as voxels
    p.write_bytes(bytes(raw))
    with pytest.raises(ReadError, match="vox_offset = 0"):
        read_volume(p)
    # a 54-byte-ish .nii.gz declaring 2000^3 float32
    import gzip

    hdr = nib.Nifti1Header()
    hdr.set_data_shape((2000, 2000, 2000))
    hdr.set_data_dtype(np.float32)
    hdr.set_data_offset(352)
    g = tmp_path / "big.nii.gz"
    g.write_bytes(gzip.compress(hdr.binaryblock + b"\0" * 4))
    with pytest.raises(ReadError, match="more than zlib/gzip can expand"):
        read_volume(g)
    # zero spacing is refused, not replaced by 1
    nib.save(nib.Nifti1Image(vol_data().transpose(2, 1, 0), np.eye(4)), p)
    raw = bytearray(p.read_bytes())
    raw[84:88] = struct.pack("<f", 0.0)  # pixdim[2] = 0 ...
    raw[252:256] = b"\0\0\0\0"  # ... with no qform/sform: the affine comes from pixdim
    p.write_bytes(bytes(raw))
    with pytest.raises(ReadError, match=r"pixdim\[1:4\] = \[1.0, 0.0, 1.0\]"):
        read_volume(p)


def test_tiff_strip_offsets_zero(tmp_path):
    tifffile = pytest.importorskip("tifffile")
    p = tmp_path / "a.tif"
    tifffile.imwrite(p, vol_data((2, 8, 8), np.uint16), photometric="minisblack")
    with tifffile.TiffFile(p) as tif:
        tag = tif.pages[0].tags["StripOffsets"]
        where, count = tag.valueoffset, tag.count
    raw = bytearray(p.read_bytes())
    if count == 1:
        raw[where : where + 4] = b"\0\0\0\0"
    else:
        off = struct.unpack("<I", raw[where : where + 4])[0]
        raw[off : off + 4] = b"\0\0\0\0"
    p.write_bytes(bytes(raw))
    with pytest.raises(ReadError, match="StripOffsets"):
        read_volume(p)


def test_zarr_missing_chunks(tmp_path):
    zarr = pytest.importorskip("zarr")
    p = str(tmp_path / "a.zarr")
    z = zarr.open_array(p, mode="w", shape=(4, 4, 4), chunks=(2, 2, 2), dtype="f4")
    z[:] = 1.0
    chunk = next(
        f
        for f in (tmp_path / "a.zarr").rglob("*")
        if f.is_file() and f.name not in ("zarr.json", ".zarray", ".zattrs")
    )
    chunk.unlink()
    with pytest.raises(ReadError, match="1 of 8 chunks are missing"):
        read_volume(p)
    assert read_volume(p, allow_missing_chunks=True).shape == (4, 4, 4)
    big = zarr.open_array(
        str(tmp_path / "big.zarr"), mode="w", shape=(1000,) * 3, chunks=(100,) * 3, dtype="f4"
    )
    assert big.nchunks == 1000
    with pytest.raises(ReadError, match="1000 of 1000 chunks are missing"):
        read_volume(tmp_path / "big.zarr")


def test_hdf5_external_storage_outside_folder(tmp_path):
    h5py = pytest.importorskip("h5py")
    (tmp_path / "sub").mkdir()
    np.arange(8, dtype="<f4").tofile(tmp_path / "outside.bin")
    np.arange(8, dtype="<f4").tofile(tmp_path / "sub" / "inside.bin")
    for name, ext in (("bad.h5", "../outside.bin"), ("good.h5", "inside.bin")):
        with h5py.File(tmp_path / "sub" / name, "w") as f:
            f.create_dataset("v", shape=(2, 2, 2), dtype="<f4", external=[(ext, 0, 32)])
    for name in ("bad.h5", "good.h5"):  # never followed unless asked for
        with pytest.raises(ReadError, match="external raw files.*allow_external"):
            read_volume(tmp_path / "sub" / name)
    with pytest.raises(ReadError, match="outside the HDF5 file's folder.*allow_external"):
        read_volume(tmp_path / "sub" / "bad.h5", allow_external=True)
    cwd = os.getcwd()
    try:
        os.chdir(tmp_path)  # external names resolve against the file's folder, not here
        v = read_volume(tmp_path / "sub" / "good.h5", allow_external=True)
        np.testing.assert_array_equal(v.data.ravel(), np.arange(8))
        v = read_volume(tmp_path / "sub" / "bad.h5", allow_external=str(tmp_path))
        np.testing.assert_array_equal(v.data.ravel(), np.arange(8))
    finally:
        os.chdir(cwd)


def test_npy_header_lies(tmp_path):
    p = tmp_path / "a.npy"
    np.save(p, vol_data())
    p.write_bytes(p.read_bytes() + b"\0" * 100)
    with pytest.raises(ReadError, match="larger than its header declares"):
        read_volume(p)


def test_a_tiff_whose_pages_loop_is_refused_not_followed_for_ever():
    # Found by coverage-guided fuzzing (fuzz/fuzz_readers.py): the second page's
    # "next IFD" points to itself, and tifffile walked the chain without end.
    import pathlib

    path = pathlib.Path(__file__).resolve().parents[1] / "data" / "looping_ifd.tif"
    with pytest.raises(ReadError, match="chain of image file directories loops"):
        read_volume(path)


def test_a_tiff_declaring_far_more_pixels_than_it_stores_is_refused_before_allocating():
    # Found by coverage-guided fuzzing: 307 bytes declaring 5 x 852 million pixels were
    # allocated (8.5 GB) and the process was killed.
    import pathlib

    path = pathlib.Path(__file__).resolve().parents[1] / "data" / "tiff_852m_rows.tif"
    with pytest.raises(ReadError, match="declare .* bytes of pixels"):
        read_volume(path)
