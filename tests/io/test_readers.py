"""Readers: round trips through each format's reference library, plus error messages."""

import base64
import glob
import os
import zlib

import numpy as np
import pytest

from lfdvr._volume import Volume
from lfdvr.io import probe, read_sequence, read_volume


def vol_data(shape=(5, 6, 7), dtype=np.float32, seed=0):
    """(nz, ny, nx) data whose values encode their index: every axis mix-up shows."""
    nz, ny, nx = shape
    k, j, i = np.meshgrid(np.arange(nz), np.arange(ny), np.arange(nx), indexing="ij")
    a = (100 * k + 10 * j + i).astype(np.float64)
    return a.astype(dtype)


def check(v, data, spacing, origin=None):
    assert isinstance(v, Volume)
    assert v.data.shape == data.shape
    np.testing.assert_array_equal(v.data, data)
    np.testing.assert_allclose(v.spacing, spacing, rtol=1e-6)
    if origin is not None:
        np.testing.assert_allclose(v.origin, origin, rtol=1e-6, atol=1e-9)


def truncate(path, keep=0.5):
    size = os.path.getsize(path)
    with open(path, "r+b") as f:
        f.truncate(int(size * keep))


# ------------------------------------------------------------------ generic behaviour


def test_unknown_extension_lists_formats(tmp_path):
    p = tmp_path / "x.foo"
    p.write_bytes(b"hello")
    with pytest.raises(ValueError, match=r"x\.foo.*supported:.*nifti.*nrrd.*\.mhd.*\.vti"):
        read_volume(p)


def test_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.npy"):
        read_volume(tmp_path / "nope.npy")
    with pytest.raises(FileNotFoundError, match="frame_"):
        read_sequence(str(tmp_path / "frame_%03d.npy"))
    with pytest.raises(FileNotFoundError):
        read_sequence(str(tmp_path / "*.npy"))


def test_missing_library_names_extra(monkeypatch, tmp_path):
    import sys

    p = tmp_path / "a.nii.gz"
    p.write_bytes(b"\x00" * 10)
    monkeypatch.setitem(sys.modules, "nibabel", None)  # import nibabel -> ImportError
    with pytest.raises(ImportError, match=r"lfdvr\[nifti\]"):
        read_volume(p)


# ------------------------------------------------------------------ NumPy


def test_npy_and_npz(tmp_path):
    d = vol_data(dtype=np.uint16)
    np.save(tmp_path / "a.npy", d)
    check(read_volume(tmp_path / "a.npy"), d, (1, 1, 1), (0, 0, 0))
    np.savez(tmp_path / "b.npz", data=d, spacing=[0.5, 0.25, 2.0], origin=[1, 2, 3])
    check(read_volume(tmp_path / "b.npz"), d, (0.5, 0.25, 2.0), (1, 2, 3))
    np.savez(tmp_path / "c.npz", a=d, b=d)
    with pytest.raises(ValueError, match="dataset="):
        read_volume(tmp_path / "c.npz")
    check(read_volume(tmp_path / "c.npz", dataset="b"), d, (1, 1, 1))


def test_npy_4d_time_first_keeps_int16(tmp_path):
    d = np.stack([vol_data() + 1000 * t for t in range(3)]).astype(np.int16)
    np.save(tmp_path / "s.npy", d)
    frames = list(read_sequence(tmp_path / "s.npy"))
    assert len(frames) == 3
    for t, v in enumerate(frames):
        assert v.data.dtype == np.int16  # CT's native type: the kernels read it as is
        np.testing.assert_array_equal(v.data, d[t])
    np.testing.assert_array_equal(read_volume(tmp_path / "s.npy", time=2).data, d[2])
    np.testing.assert_array_equal(read_volume(tmp_path / "s.npy", time=-1).data, d[2])
    with pytest.raises(ValueError, match="3 time steps"):
        read_volume(tmp_path / "s.npy", time=3)
    assert probe(tmp_path / "s.npy")["nframes"] == 3


def test_corrupted_npy(tmp_path):
    p = tmp_path / "a.npy"
    np.save(p, vol_data())
    truncate(p, 0.6)
    with pytest.raises(ValueError, match="a.npy"):
        read_volume(p)
    p.write_bytes(b"not a numpy file at all")
    with pytest.raises(ValueError, match="a.npy"):
        read_volume(p)


# ------------------------------------------------------------------ sequences


def test_sequence_glob_natural_order_and_printf(tmp_path):
    ds = [vol_data() + t for t in range(12)]
    for t, d in enumerate(ds):
        np.save(tmp_path / f"frame_{t}.npy", d)  # frame_10 sorts after frame_9
    got = [v.data for v in read_sequence(str(tmp_path / "frame_*.npy"))]
    assert len(got) == 12
    for a, b in zip(got, ds):
        np.testing.assert_array_equal(a, b)
    for t, d in enumerate(ds[:4]):
        np.save(tmp_path / f"f_{t + 1:03d}.npy", d)  # printf pattern starting at 1
    got = [v.data for v in read_sequence(str(tmp_path / "f_%03d.npy"))]
    assert len(got) == 4
    np.testing.assert_array_equal(got[3], ds[3])


# ------------------------------------------------------------------ MetaImage


def write_mhd(
    path, data, spacing, offset, msb=False, extra="", ndims=3, local=False, compressed=False
):
    dims = list(data.shape[::-1])
    et = {
        np.dtype("u1"): "MET_UCHAR",
        np.dtype("i2"): "MET_SHORT",
        np.dtype("u2"): "MET_USHORT",
        np.dtype("f4"): "MET_FLOAT",
    }[np.dtype(data.dtype.str[1:])]
    raw = data.astype(data.dtype.newbyteorder(">" if msb else "<")).tobytes()
    if compressed:
        raw = zlib.compress(raw)
    datafile = "LOCAL" if local else os.path.basename(path)[:-4] + ".raw"
    hdr = (
        f"ObjectType = Image\nNDims = {ndims}\n"
        f"BinaryData = True\nBinaryDataByteOrderMSB = {msb}\n"
        f"CompressedData = {compressed}\n"
        f"Offset = {' '.join(map(str, offset))}\n"
        f"ElementSpacing = {' '.join(map(str, spacing))}\n"
        f"DimSize = {' '.join(map(str, dims))}\n{extra}"
        f"ElementType = {et}\nElementDataFile = {datafile}\n"
    )
    if local:
        with open(path, "wb") as f:
            f.write(hdr.encode() + raw)
    else:
        with open(path, "w") as f:
            f.write(hdr)
        with open(os.path.join(os.path.dirname(path), datafile), "wb") as f:
            f.write(raw)


@pytest.mark.parametrize("msb", [False, True])
def test_mhd_roundtrip(tmp_path, msb):
    d = vol_data(dtype=np.uint16)
    p = str(tmp_path / "a.mhd")
    write_mhd(p, d, (0.5, 0.75, 2.5), (-1, 2, 3.5), msb=msb)
    v = read_volume(p)
    check(v, d, (0.5, 0.75, 2.5), (-1, 2, 3.5))
    assert v.data.dtype.isnative


def test_mha_local_and_compressed(tmp_path):
    d = vol_data(dtype=np.float32)
    p = str(tmp_path / "a.mha")
    write_mhd(p, d, (1, 2, 3), (0, 0, 0), local=True)
    check(read_volume(p), d, (1, 2, 3))
    p2 = str(tmp_path / "c.mhd")
    write_mhd(p2, d, (1, 2, 3), (0, 0, 0), compressed=True)
    check(read_volume(p2), d, (1, 2, 3))


def test_mhd_4d(tmp_path):
    d = np.stack([vol_data(dtype=np.uint8) + t for t in range(3)])
    p = str(tmp_path / "t.mhd")
    write_mhd(p, d, (1, 1, 2, 1), (0, 0, 0, 0), ndims=4)
    frames = list(read_sequence(p))
    assert len(frames) == 3
    check(frames[2], d[2], (1, 1, 2))


def test_mhd_truncated_and_bad_header(tmp_path):
    d = vol_data(dtype=np.float32)
    p = str(tmp_path / "a.mhd")
    write_mhd(p, d, (1, 1, 1), (0, 0, 0))
    truncate(str(tmp_path / "a.raw"), 0.5)
    with pytest.raises(ValueError, match=r"a\.mhd.*truncated"):
        read_volume(p)
    with open(p, "w") as f:
        f.write("NDims = 3\nDimSize = 2 2\nElementType = MET_FLOAT\nElementDataFile = a.raw\n")
    with pytest.raises(ValueError, match=r"a\.mhd.*DIMSIZE"):
        read_volume(p)
    with open(p, "w") as f:
        f.write("NDims = 3\nDimSize = 2 2 2\nElementType = MET_FLOAT\n")
    with pytest.raises(ValueError, match="ElementDataFile"):
        read_volume(p)


# ------------------------------------------------------------------ VTI


def vti_text(
    d,
    spacing,
    origin,
    body,
    array_attrs,
    header_type="UInt32",
    appended=None,
    compressor=None,
    section="PointData",
    extent=None,
):
    nz, ny, nx = d.shape
    ext = extent or f"0 {nx - 1} 0 {ny - 1} 0 {nz - 1}"
    comp = f' compressor="{compressor}"' if compressor else ""
    s = (
        f'<?xml version="1.0"?>\n<VTKFile type="ImageData" version="1.0" '
        f'byte_order="LittleEndian" header_type="{header_type}"{comp}>\n'
        f'  <ImageData WholeExtent="{ext}" Origin="{" ".join(map(str, origin))}" '
        f'Spacing="{" ".join(map(str, spacing))}" Direction="1 0 0 0 1 0 0 0 1">\n'
        f'    <Piece Extent="{ext}">\n'
        f'      <{section} Scalars="density">\n'
        f'        <DataArray type="Float32" Name="other" format="ascii">'
        f"{' '.join(['0'] * d.size)}</DataArray>\n"
        f'        <DataArray type="Float32" Name="density" {array_attrs}>{body}</DataArray>\n'
        f"      </{section}>\n    </Piece>\n  </ImageData>\n"
    ).encode()
    if appended is not None:
        s += b'  <AppendedData encoding="raw">\n   _' + appended + b"\n  </AppendedData>\n"
    return s + b"</VTKFile>\n"


def test_vti_ascii(tmp_path):
    d = vol_data()
    p = tmp_path / "a.vti"
    p.write_bytes(
        vti_text(d, (0.5, 1, 2), (1, 2, 3), " ".join(map(str, d.ravel())), 'format="ascii"')
    )
    check(read_volume(p), d, (0.5, 1, 2), (1, 2, 3))


@pytest.mark.parametrize("header_type", ["UInt32", "UInt64"])
def test_vti_base64_binary(tmp_path, header_type):
    d = vol_data()
    raw = d.astype("<f4").tobytes()
    hdt = "<u4" if header_type == "UInt32" else "<u8"
    body = base64.b64encode(np.array([len(raw)], hdt).tobytes() + raw).decode()
    p = tmp_path / "b.vti"
    p.write_bytes(vti_text(d, (1, 1, 1), (0, 0, 0), body, 'format="binary"', header_type))
    check(read_volume(p), d, (1, 1, 1))


def test_vti_appended_raw_and_zlib(tmp_path):
    d = vol_data()
    raw = d.astype("<f4").tobytes()
    block = np.array([len(raw)], "<u8").tobytes() + raw
    p = tmp_path / "c.vti"
    p.write_bytes(
        vti_text(
            d, (2, 2, 2), (0, 0, 0), "", 'format="appended" offset="0"', "UInt64", appended=block
        )
    )
    check(read_volume(p), d, (2, 2, 2))
    # zlib, two blocks
    half = len(raw) // 2
    c1, c2 = zlib.compress(raw[:half]), zlib.compress(raw[half:])
    hdr = np.array([2, half, len(raw) - half, len(c1), len(c2)], "<u4").tobytes()
    p2 = tmp_path / "z.vti"
    p2.write_bytes(
        vti_text(
            d,
            (2, 2, 2),
            (0, 0, 0),
            "",
            'format="appended" offset="0"',
            "UInt32",
            appended=hdr + c1 + c2,
            compressor="vtkZLibDataCompressor",
        )
    )
    check(read_volume(p2), d, (2, 2, 2))
    # truncated appended data
    p.write_bytes(
        vti_text(
            d,
            (2, 2, 2),
            (0, 0, 0),
            "",
            'format="appended" offset="0"',
            "UInt64",
            appended=block[: len(block) // 2],
        )
    )
    with pytest.raises(ValueError, match=r"c\.vti.*truncated"):
        read_volume(p)


def test_vti_cell_data_and_dataset_and_corrupt(tmp_path):
    d = vol_data()
    nz, ny, nx = d.shape
    p = tmp_path / "cell.vti"
    p.write_bytes(
        vti_text(
            d,
            (1, 1, 1),
            (0, 0, 0),
            " ".join(map(str, d.ravel())),
            'format="ascii"',
            section="CellData",
            extent=f"0 {nx} 0 {ny} 0 {nz}",
        )
    )
    check(read_volume(p), d, (1, 1, 1), (0.5, 0.5, 0.5))
    np.testing.assert_array_equal(read_volume(p, dataset="other").data, 0)
    p.write_bytes(b'<?xml version="1.0"?><VTKFile type="ImageData"><ImageData WholeExt')
    with pytest.raises(ValueError, match=r"cell\.vti"):
        read_volume(p)


# ------------------------------------------------------------------ NIfTI


def test_nifti_3d_roundtrip(tmp_path):
    nib = pytest.importorskip("nibabel")
    d = vol_data(dtype=np.float32)
    aff = np.diag([0.5, 0.8, 2.0, 1.0])
    aff[:3, 3] = (-10, 5, 2)
    img = nib.Nifti1Image(d.transpose(2, 1, 0), aff)  # NIfTI arrays are (x, y, z)
    p = tmp_path / "a.nii.gz"
    nib.save(img, p)
    check(read_volume(p), d, (0.5, 0.8, 2.0), (-10, 5, 2))


def test_nifti_4d_example_data():
    nib = pytest.importorskip("nibabel")
    path = os.path.join(os.path.dirname(nib.__file__), "tests", "data", "example4d.nii.gz")
    if not os.path.exists(path):
        pytest.skip("nibabel's test data are not installed")
    img = nib.load(path)
    ref = np.asarray(img.dataobj)
    zooms = img.header.get_zooms()[:3]
    frames = list(read_sequence(path))
    assert len(frames) == ref.shape[3] == 2
    for t, v in enumerate(frames):
        assert v.data.shape == ref.shape[2::-1]  # (24, 96, 128)
        np.testing.assert_array_equal(v.data, ref[..., t].transpose(2, 1, 0))
        np.testing.assert_allclose(v.spacing, zooms, rtol=1e-6)
    np.testing.assert_array_equal(read_volume(path, time=1).data, frames[1].data)


def test_nifti_truncated(tmp_path):
    nib = pytest.importorskip("nibabel")
    d = vol_data((8, 9, 10))
    for name in ("t.nii", "t.nii.gz"):
        p = tmp_path / name
        nib.save(nib.Nifti1Image(d.transpose(2, 1, 0), np.eye(4)), p)
        truncate(p, 0.5)
        with pytest.raises(ValueError, match=name.replace(".", r"\.")):
            read_volume(p)


# ------------------------------------------------------------------ NRRD


def test_nrrd_roundtrip_space_directions(tmp_path):
    nrrd = pytest.importorskip("nrrd")
    d = vol_data(dtype=np.int16)
    hdr = {
        "space": "left-posterior-superior",
        "space directions": np.diag([0.5, 0.75, 3.0]),
        "space origin": np.array([1.0, -2.0, 4.0]),
    }
    p = str(tmp_path / "a.nrrd")
    nrrd.write(p, d, hdr, index_order="C")
    v = read_volume(p)
    # LPS in the file, RAS in lfdvr: x and y of origin and direction are negated
    check(v, d.astype(np.float32), (0.5, 0.75, 3.0), (-1, 2, 4))
    np.testing.assert_allclose(v.direction, np.diag([-1.0, -1.0, 1.0]))
    assert v.oriented


def test_nrrd_spacings_and_4d(tmp_path):
    nrrd = pytest.importorskip("nrrd")
    d = vol_data(dtype=np.uint8)
    p = str(tmp_path / "s.nrrd")
    nrrd.write(p, d, {"spacings": [0.5, 2.0, 4.0]}, index_order="C")
    check(read_volume(p), d, (0.5, 2.0, 4.0))
    d4 = np.stack([d + t for t in range(3)])  # C order (t, z, y, x): file order x y z t
    dirs = np.full((4, 3), np.nan)
    dirs[:3] = np.diag([1.0, 2.0, 3.0])
    hdr = {
        "space": "right-anterior-superior",
        "space directions": dirs,
        "kinds": ["domain", "domain", "domain", "time"],
    }
    p4 = str(tmp_path / "t.nrrd")
    nrrd.write(p4, d4, hdr, index_order="C")
    frames = list(read_sequence(p4))
    assert len(frames) == 3
    check(frames[1], d4[1], (1, 2, 3))


def test_nrrd_truncated(tmp_path):
    nrrd = pytest.importorskip("nrrd")
    p = str(tmp_path / "a.nrrd")
    nrrd.write(p, vol_data((8, 8, 8)), {"encoding": "raw"}, index_order="C")
    truncate(p, 0.6)
    with pytest.raises(ValueError, match=r"a\.nrrd"):
        read_volume(p)


# ------------------------------------------------------------------ HDF5


def test_hdf5_roundtrip_and_ambiguity(tmp_path):
    h5py = pytest.importorskip("h5py")
    d = vol_data()
    p = str(tmp_path / "a.h5")
    with h5py.File(p, "w") as f:
        ds = f.create_dataset("grp/density", data=d)
        ds.attrs["spacing"] = [0.5, 1.0, 2.0]
        ds.attrs["origin"] = [1.0, 2.0, 3.0]
    check(read_volume(p), d, (0.5, 1.0, 2.0), (1, 2, 3))
    with h5py.File(p, "a") as f:
        f.create_dataset("other", data=d * 2).attrs["element_size_um"] = [3.0, 2.0, 1.0]
    with pytest.raises(ValueError, match=r"a\.h5.*several.*grp/density.*dataset="):
        read_volume(p)
    check(read_volume(p, dataset="other"), d * 2, (1.0, 2.0, 3.0))
    with pytest.raises(ValueError, match="no dataset 'missing'"):
        read_volume(p, dataset="missing")


def test_hdf5_4d_and_corrupt(tmp_path):
    h5py = pytest.importorskip("h5py")
    d = np.stack([vol_data() + t for t in range(2)])
    p = str(tmp_path / "t.h5")
    with h5py.File(p, "w") as f:
        f.create_dataset("v", data=d)
    assert [float(v.data[0, 0, 0]) for v in read_sequence(p)] == [0.0, 1.0]
    truncate(p, 0.3)
    with pytest.raises(ValueError, match=r"t\.h5"):
        read_volume(p)


# ------------------------------------------------------------------ Zarr


def test_zarr_array_and_group(tmp_path):
    zarr = pytest.importorskip("zarr")
    d = vol_data()
    p = str(tmp_path / "a.zarr")
    z = zarr.open_array(p, mode="w", shape=d.shape, dtype=d.dtype, chunks=(2, 3, 4))
    z[:] = d
    z.attrs["spacing"] = [0.25, 0.5, 1.0]
    z.attrs["origin"] = [0.0, 1.0, 2.0]
    check(read_volume(p), d, (0.25, 0.5, 1.0), (0, 1, 2))
    g = zarr.open_group(str(tmp_path / "g.zarr"), mode="w")
    g.create_array("a", shape=d.shape, dtype=d.dtype)[:] = d
    g.create_array("b", shape=(2,) + d.shape, dtype=d.dtype)[:] = np.stack([d, d + 1])
    with pytest.raises(ValueError, match="dataset="):
        read_volume(str(tmp_path / "g.zarr"))
    frames = list(read_sequence(str(tmp_path / "g.zarr"), dataset="b"))
    assert len(frames) == 2
    check(frames[1], d + 1, (1, 1, 1))


# ------------------------------------------------------------------ TIFF


def test_tiff_imagej_stack_and_hyperstack(tmp_path):
    tifffile = pytest.importorskip("tifffile")
    d = vol_data(dtype=np.uint16)
    p = str(tmp_path / "a.tif")
    tifffile.imwrite(
        p,
        d,
        imagej=True,
        resolution=(1 / 0.5, 1 / 0.25),
        metadata={"spacing": 2.0, "unit": "um", "axes": "ZYX"},
    )
    check(read_volume(p), d, (0.5, 0.25, 2.0))
    d4 = np.stack([d, d + 1, d + 2])
    p4 = str(tmp_path / "t.tif")
    tifffile.imwrite(p4, d4, imagej=True, metadata={"axes": "TZYX"})
    frames = list(read_sequence(p4))
    assert len(frames) == 3
    check(frames[2], d + 2, (1, 1, 1))
    p3 = str(tmp_path / "plain.tiff")
    tifffile.imwrite(p3, d, photometric="minisblack")  # plain multi-page stack
    check(read_volume(p3), d, (1, 1, 1))


def test_tiff_corrupt(tmp_path):
    tifffile = pytest.importorskip("tifffile")
    p = str(tmp_path / "a.tif")
    tifffile.imwrite(p, vol_data((4, 16, 16), np.uint16), photometric="minisblack")
    truncate(p, 0.4)
    with pytest.raises(ValueError, match=r"a\.tif"):
        read_volume(p)
    with open(p, "wb") as f:
        f.write(b"II*\x00garbage")
    with pytest.raises(ValueError, match=r"a\.tif"):
        read_volume(p)


# ------------------------------------------------------------------ DICOM


def write_dicom_series(
    folder, d, spacing, origin, slope=1.0, intercept=0.0, series_uid=None, prefix="IM"
):
    pydicom = pytest.importorskip("pydicom")
    from pydicom.dataset import FileMetaDataset
    from pydicom.uid import CTImageStorage, ExplicitVRLittleEndian, generate_uid

    series_uid = series_uid or generate_uid()
    os.makedirs(folder, exist_ok=True)
    nz = d.shape[0]
    order = list(range(nz))[::-1]  # written in reverse: the reader must sort
    for n, k in enumerate(order):
        meta = FileMetaDataset()
        meta.MediaStorageSOPClassUID = CTImageStorage
        meta.MediaStorageSOPInstanceUID = generate_uid()
        meta.TransferSyntaxUID = ExplicitVRLittleEndian
        ds = pydicom.Dataset()
        ds.file_meta = meta
        ds.SOPClassUID = CTImageStorage
        ds.SOPInstanceUID = meta.MediaStorageSOPInstanceUID
        ds.SeriesInstanceUID = series_uid
        ds.StudyInstanceUID = "1.2.3"
        ds.Modality = "CT"
        ds.Rows, ds.Columns = d.shape[1], d.shape[2]
        ds.SamplesPerPixel = 1
        ds.PhotometricInterpretation = "MONOCHROME2"
        ds.BitsAllocated, ds.BitsStored, ds.HighBit = 16, 16, 15
        ds.PixelRepresentation = 1
        ds.PixelSpacing = [spacing[1], spacing[0]]  # row spacing (y), column spacing (x)
        ds.ImageOrientationPatient = [1, 0, 0, 0, 1, 0]
        ds.ImagePositionPatient = [origin[0], origin[1], origin[2] + k * spacing[2]]
        ds.InstanceNumber = n + 1
        ds.RescaleSlope, ds.RescaleIntercept = slope, intercept
        ds.PixelData = d[k].astype("<i2").tobytes()
        ds.save_as(os.path.join(folder, f"{prefix}{n:04d}"), enforce_file_format=True)


def test_dicom_series(tmp_path):
    pytest.importorskip("pydicom")
    d = vol_data((4, 6, 5)).astype(np.int16)
    folder = str(tmp_path / "series")
    write_dicom_series(folder, d, (0.7, 0.6, 2.5), (-5.0, 3.0, 10.0), slope=2.0, intercept=-1024.0)
    (tmp_path / "series" / "README.txt").write_text("not dicom")
    v = read_volume(folder)
    # an integer rescale keeps integers (int16: the kernels read it natively)
    check(v, d.astype(np.float32) * 2 - 1024, (0.7, 0.6, 2.5), (5, -3, 10))  # LPS -> RAS
    # a single slice file reads its whole series
    one = min(glob.glob(os.path.join(folder, "IM*")))
    check(read_volume(one, format="dicom"), v.data, (0.7, 0.6, 2.5))
    # two series in one folder: ambiguous
    write_dicom_series(folder, d, (1, 1, 1), (0, 0, 0), series_uid="1.2.3.4.5", prefix="B")
    with pytest.raises(ValueError, match=r"2 DICOM series.*1\.2\.3\.4\.5.*4 slices"):
        read_volume(folder)
    check(read_volume(folder, dataset="1.2.3.4.5"), d.astype(np.float32), (1, 1, 1), (0, 0, 0))


def test_dicom_empty_folder(tmp_path):
    pytest.importorskip("pydicom")
    (tmp_path / "x.txt").write_text("hi")
    with pytest.raises(ValueError, match="no DICOM"):
        read_volume(tmp_path)
