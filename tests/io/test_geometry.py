"""World geometry: the same image stored RAS, LAS (mirrored), permuted and oblique, written
by each format's reference library, reads back with every voxel at the same world (RAS)
position; spacing of Enhanced DICOM, RT dose, OME-Zarr and OME-TIFF; DICOM refusals."""

import os
import shutil

import numpy as np
import pytest

from lfdvr._volume import Volume
from lfdvr.io import ReadError, probe, read_volume

LPS = np.diag([-1.0, -1.0, 1.0])
SPACING = (0.5, 0.8, 2.0)
ORIGIN = (-10.0, 5.0, 2.0)


def nums(a):
    return " ".join(repr(float(x)) for x in np.asarray(a).ravel())


def rotation(axis, deg):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    a = np.radians(deg)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(a) * k + (1 - np.cos(a)) * k @ k


def base_data(shape=(4, 5, 6)):
    nz, ny, nx = shape
    k, j, i = np.meshgrid(np.arange(nz), np.arange(ny), np.arange(nx), indexing="ij")
    return (100 * k + 10 * j + i).astype(np.int16)


def copies():
    """(name, data (z, y, x), spacing, origin, direction RAS, world rotation) of one image."""
    d = base_data()
    nx = d.shape[2]
    sp, o = np.asarray(SPACING), np.asarray(ORIGIN)
    las_dir = np.diag([-1.0, 1.0, 1.0])
    las_origin = o + (nx - 1) * sp[0] * np.array([1.0, 0, 0])
    # permuted: the file's i axis runs along world y, j along world x (mirror), k along z
    perm = np.array([[0.0, 1, 0], [1, 0, 0], [0, 0, 1]])
    r = rotation((1, 2, 3), 30)
    return [
        ("ras", d, sp, o, np.eye(3), np.eye(3)),
        ("las", d[:, :, ::-1], sp, las_origin, las_dir, np.eye(3)),
        ("perm", d.transpose(0, 2, 1), sp[[1, 0, 2]], o, perm, np.eye(3)),
        ("oblique", d, sp, r @ o, r, r),
    ]


def voxel_world(v: Volume):
    nz, ny, nx = v.shape
    k, j, i = np.meshgrid(np.arange(nz), np.arange(ny), np.arange(nx), indexing="ij")
    ijk1 = np.stack([i.ravel(), j.ravel(), k.ravel(), np.ones(i.size)])
    return (v.index_to_world @ ijk1)[:3].T, v.data.ravel()


def assert_same_world(v: Volume, rot=None):
    """Every voxel of v sits where the RAS reference's voxel of the same value sits
    (after the world rotation `rot` of an oblique copy; none by default)."""
    rot = np.eye(3) if rot is None else rot
    d = base_data().astype(np.float64)
    ref = Volume(d, SPACING, ORIGIN)
    pos, val = voxel_world(v)
    ref_pos, ref_val = voxel_world(ref)
    lookup = {float(a): p for a, p in zip(ref_val, ref_pos)}
    assert v.data.size == ref.data.size
    expect = np.array([rot @ lookup[float(a)] for a in val])
    np.testing.assert_allclose(pos, expect, atol=1e-4)


# ------------------------------------------------------------------ writers


def write_nifti(path, d, sp, o, direction):
    nib = pytest.importorskip("nibabel")
    aff = np.eye(4)
    aff[:3, :3] = direction * sp
    aff[:3, 3] = o
    img = nib.Nifti1Image(d.transpose(2, 1, 0), aff)
    img.set_qform(aff, code=1)
    img.set_sform(aff, code=1)
    nib.save(img, path)


def write_nrrd(path, d, sp, o, direction, space="left-posterior-superior"):
    nrrd = pytest.importorskip("nrrd")
    flip = LPS if space.startswith("left-posterior") else np.eye(3)
    axes = flip @ direction * sp  # columns: world steps of i, j, k in the file's space
    hdr = {"space": space, "space directions": axes.T, "space origin": flip @ o}
    nrrd.write(path, d, hdr, index_order="C")


def write_mha(path, d, sp, o, direction):
    lps = LPS @ direction
    hdr = (
        "ObjectType = Image\nNDims = 3\nBinaryData = True\nBinaryDataByteOrderMSB = False\n"
        f"TransformMatrix = {nums(lps.T.ravel())}\n"
        f"Offset = {nums(LPS @ o)}\n"
        f"ElementSpacing = {nums(sp)}\n"
        f"DimSize = {' '.join(map(str, d.shape[::-1]))}\n"
        "ElementType = MET_SHORT\nElementDataFile = LOCAL\n"
    )
    with open(path, "wb") as f:
        f.write(hdr.encode() + d.astype("<i2").tobytes())


def write_vti(path, d, sp, o, direction):
    nz, ny, nx = d.shape
    ext = f"0 {nx - 1} 0 {ny - 1} 0 {nz - 1}"
    text = (
        '<?xml version="1.0"?>\n<VTKFile type="ImageData" version="1.0" '
        'byte_order="LittleEndian" header_type="UInt32">\n'
        f'<ImageData WholeExtent="{ext}" Origin="{nums(o)}" '
        f'Spacing="{nums(sp)}" '
        f'Direction="{nums(direction.ravel())}">\n'
        f'<Piece Extent="{ext}"><PointData Scalars="v">'
        f'<DataArray type="Int16" Name="v" format="ascii">{" ".join(map(str, d.ravel()))}'
        "</DataArray></PointData></Piece></ImageData></VTKFile>\n"
    )
    with open(path, "w") as f:
        f.write(text)


def write_hdf5(path, d, sp, o, direction):
    h5py = pytest.importorskip("h5py")
    with h5py.File(path, "w") as f:
        ds = f.create_dataset("v", data=d)
        ds.attrs["spacing"], ds.attrs["origin"] = sp, o
        ds.attrs["direction"] = direction.ravel()


def write_dicom(folder, d, sp, o, direction, prefix="IM", series_uid=None, iop=None):
    """One slice file per k, from the top down, with LPS positions and orientation."""
    pydicom = pytest.importorskip("pydicom")
    from pydicom.dataset import FileMetaDataset
    from pydicom.uid import ExplicitVRLittleEndian, MRImageStorage, generate_uid

    os.makedirs(folder, exist_ok=True)
    lps = LPS @ direction
    series_uid = series_uid or generate_uid()
    for n, k in enumerate(range(d.shape[0])[::-1]):
        meta = FileMetaDataset()
        meta.MediaStorageSOPClassUID = MRImageStorage
        meta.MediaStorageSOPInstanceUID = generate_uid()
        meta.TransferSyntaxUID = ExplicitVRLittleEndian
        ds = pydicom.Dataset()
        ds.file_meta = meta
        ds.SOPClassUID, ds.SOPInstanceUID = MRImageStorage, meta.MediaStorageSOPInstanceUID
        ds.SeriesInstanceUID, ds.StudyInstanceUID, ds.Modality = series_uid, "1.2.3", "MR"
        ds.SeriesDescription = f"series {prefix}"
        ds.Rows, ds.Columns = d.shape[1], d.shape[2]
        ds.SamplesPerPixel, ds.PhotometricInterpretation = 1, "MONOCHROME2"
        ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 16, 16, 15, 1
        ds.PixelSpacing = [float(sp[1]), float(sp[0])]
        o_k = iop(k) if iop else list(lps[:, 0]) + list(lps[:, 1])
        ds.ImageOrientationPatient = [float(v) for v in o_k]
        ds.ImagePositionPatient = [float(v) for v in LPS @ (o + direction[:, 2] * k * sp[2])]
        ds.InstanceNumber = n + 1
        ds.PixelData = d[k].astype("<i2").tobytes()
        ds.save_as(os.path.join(folder, f"{prefix}{n:04d}.dcm"), enforce_file_format=True)


WRITERS = {
    "nifti": ("a.nii.gz", write_nifti),
    "nrrd": ("a.nrrd", write_nrrd),
    "nrrd-ras": ("a.nrrd", lambda p, *a: write_nrrd(p, *a, space="right-anterior-superior")),
    "metaimage": ("a.mha", write_mha),
    "vti": ("a.vti", write_vti),
    "hdf5": ("a.h5", write_hdf5),
    "dicom": ("series", write_dicom),
}


@pytest.mark.parametrize("fmt", sorted(WRITERS))
@pytest.mark.parametrize("copy", ["ras", "las", "perm", "oblique"])
def test_same_world_geometry(tmp_path, fmt, copy):
    name, writer = WRITERS[fmt]
    _, d, sp, o, direction, rot = next(c for c in copies() if c[0] == copy)
    path = str(tmp_path / name)
    writer(path, d, sp, o, direction)
    v = read_volume(path)
    assert_same_world(v, rot)
    assert v.oriented
    assert np.all(v.spacing > 0)
    info = probe(path)
    np.testing.assert_allclose(info["direction"], v.direction, atol=1e-6)
    assert info["oriented"] is True


def test_mirrored_nifti_keeps_mirror_in_direction(tmp_path):
    p = str(tmp_path / "las.nii")
    _, d, sp, o, direction, _ = copies()[1]
    write_nifti(p, d, sp, o, direction)
    v = read_volume(p)
    assert np.linalg.det(v.direction) < 0
    np.testing.assert_allclose(v.spacing, SPACING)


def test_unoriented_files_keep_their_frame(tmp_path):
    np.save(tmp_path / "a.npy", base_data())
    v = read_volume(tmp_path / "a.npy")
    assert not v.oriented
    np.testing.assert_array_equal(v.direction, np.eye(3))


# ------------------------------------------------------------------ real files


def nibabel_data(name):
    nib = pytest.importorskip("nibabel")
    p = os.path.join(os.path.dirname(nib.__file__), "tests", "data", name)
    if not os.path.exists(p):
        pytest.skip(f"nibabel's test data ({name}) are not installed")
    return p


@pytest.mark.parametrize("name", ["example4d.nii.gz", "functional.nii"])
def test_nibabel_files_match_their_affine(name):
    nib = pytest.importorskip("nibabel")
    p = nibabel_data(name)
    img = nib.load(p)
    v = read_volume(p)
    np.testing.assert_allclose(v.index_to_world, img.affine, atol=1e-4)
    # the voxel at index (i, j, k) holds nibabel's value there
    ref = np.asarray(img.dataobj)[..., 0]
    np.testing.assert_allclose(v.data, ref.transpose(2, 1, 0))
    info = probe(p)
    assert info["nframes"] == img.shape[3]


def pydicom_file(name):
    pydicom = pytest.importorskip("pydicom")
    p = pydicom.data.get_testdata_file(name, download=False)
    if p is None:
        pytest.skip(f"pydicom's test file {name} is not installed")
    return p


@pytest.mark.parametrize("name", ["CT_small.dcm", "MR_small.dcm"])
def test_pydicom_slice_stacked(tmp_path, name):
    """pydicom's slice, copied into a 3-slice series along its normal: its geometry."""
    pydicom = pytest.importorskip("pydicom")
    from pydicom.uid import generate_uid

    ds = pydicom.dcmread(pydicom_file(name))
    iop = np.asarray(ds.ImageOrientationPatient, float)
    normal = np.cross(iop[:3], iop[3:])
    ipp = np.asarray(ds.ImagePositionPatient, float)
    for k in range(3):
        ds.SOPInstanceUID = generate_uid()
        ds.ImagePositionPatient = [float(x) for x in ipp + 2.5 * k * normal]
        ds.save_as(str(tmp_path / f"s{k}.dcm"))
    v = read_volume(tmp_path)
    ps = [float(x) for x in ds.PixelSpacing]
    np.testing.assert_allclose(v.spacing, (ps[1], ps[0], 2.5), rtol=1e-6)
    np.testing.assert_allclose(
        v.direction, LPS @ np.column_stack([iop[:3], iop[3:], normal]), atol=1e-6
    )
    np.testing.assert_allclose(v.origin, LPS @ ipp, atol=1e-6)
    raw = ds.pixel_array.astype(np.float64) * float(getattr(ds, "RescaleSlope", 1)) + float(
        getattr(ds, "RescaleIntercept", 0)
    )
    np.testing.assert_allclose(v.data[1], raw)


def test_pydicom_warnings_of_values_off_the_standard_are_not_shown(tmp_path):
    """A UID that breaks the standard's rules (a component with a leading zero): pydicom
    warns of it in every slice, lfdvr reads the series without a word."""
    import warnings

    pydicom = pytest.importorskip("pydicom")
    from pydicom.uid import generate_uid

    ds = pydicom.dcmread(pydicom_file("CT_small.dcm"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds.FrameOfReferenceUID = "1.2.0123"
    for k in range(2):
        ds.SOPInstanceUID = generate_uid()
        ds.ImagePositionPatient = [0.0, 0.0, 2.0 * k]
        ds.save_as(str(tmp_path / f"s{k}.dcm"))
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        for _ in pydicom.dcmread(tmp_path / "s0.dcm").iterall():  # every value decoded
            pass
        assert seen, "pydicom no longer warns of this file: the test shows nothing"
        seen.clear()
        assert read_volume(tmp_path).shape[0] == 2
    assert not [w for w in seen if "pydicom" in w.filename], [str(w.message) for w in seen]


def test_rtdose_grid_frame_offsets():
    pydicom = pytest.importorskip("pydicom")
    p = pydicom_file("rtdose.dcm")
    ds = pydicom.dcmread(p)
    off = np.asarray(ds.GridFrameOffsetVector, float)
    v = read_volume(p)
    assert v.shape[0] == int(ds.NumberOfFrames)
    assert v.spacing[2] == pytest.approx(abs(off[1] - off[0]))
    scale = float(ds.DoseGridScaling)
    np.testing.assert_allclose(v.data[0], ds.pixel_array[0] * scale, rtol=1e-6)


def test_enhanced_multiframe_functional_groups(tmp_path):
    """An Enhanced MR file written with pydicom: spacing, positions and orientation from
    the shared and per-frame functional groups, frames stored out of order."""
    pytest.importorskip("pydicom")
    from pydicom.dataset import Dataset, FileMetaDataset
    from pydicom.sequence import Sequence
    from pydicom.uid import EnhancedMRImageStorage, ExplicitVRLittleEndian, generate_uid

    d = base_data((5, 4, 3))
    meta = FileMetaDataset()
    meta.MediaStorageSOPClassUID = EnhancedMRImageStorage
    meta.MediaStorageSOPInstanceUID = generate_uid()
    meta.TransferSyntaxUID = ExplicitVRLittleEndian
    ds = Dataset()
    ds.file_meta = meta
    ds.SOPClassUID, ds.SOPInstanceUID = EnhancedMRImageStorage, meta.MediaStorageSOPInstanceUID
    ds.SeriesInstanceUID, ds.Modality = generate_uid(), "MR"
    ds.Rows, ds.Columns, ds.NumberOfFrames = 4, 3, 5
    ds.SamplesPerPixel, ds.PhotometricInterpretation = 1, "MONOCHROME2"
    ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 16, 16, 15, 1
    measures, orient = Dataset(), Dataset()
    measures.PixelSpacing, measures.SliceThickness = [0.9, 0.7], 3.0
    orient.ImageOrientationPatient = [0, 1, 0, 0, 0, -1]  # sagittal
    shared = Dataset()
    shared.PixelMeasuresSequence = Sequence([measures])
    shared.PlaneOrientationSequence = Sequence([orient])
    ds.SharedFunctionalGroupsSequence = Sequence([shared])
    order = [2, 0, 4, 1, 3]
    frames = []
    for k in order:
        pos, item = Dataset(), Dataset()
        pos.ImagePositionPatient = [10.0 - 2.5 * k, -3.0, 7.0]  # normal: row x col = -x
        item.PlanePositionSequence = Sequence([pos])
        frames.append(item)
    ds.PerFrameFunctionalGroupsSequence = Sequence(frames)
    ds.PixelData = d[order].astype("<i2").tobytes()
    p = str(tmp_path / "enhanced.dcm")
    ds.save_as(p, enforce_file_format=True)
    v = read_volume(p)
    np.testing.assert_allclose(v.spacing, (0.7, 0.9, 2.5))
    np.testing.assert_array_equal(v.data, d)
    lps = np.array([[0.0, 0, -1], [1, 0, 0], [0, -1, 0]])  # columns: row, col, normal
    np.testing.assert_allclose(v.direction, LPS @ lps, atol=1e-9)
    np.testing.assert_allclose(v.origin, LPS @ [10.0, -3.0, 7.0])


# ------------------------------------------------------------------ DICOM refusals


@pytest.mark.parametrize("name", ["SC_rgb_small_odd.dcm", "examples_ybr_color.dcm"])
def test_dicom_colour_refused(tmp_path, name):
    shutil.copy(pydicom_file(name), tmp_path / "c.dcm")
    with pytest.raises(ReadError, match=r"colour pixel data.*grey"):
        read_volume(tmp_path / "c.dcm")


def test_dicom_missing_codec_named(tmp_path):
    pydicom = pytest.importorskip("pydicom")
    ds = pydicom.dcmread(pydicom_file("MR_small_jpeg_ls_lossless.dcm"))
    try:
        _ = ds.pixel_array
        pytest.skip("a JPEG-LS decoder is installed")
    except Exception:  # noqa: BLE001
        pass
    from pydicom.uid import generate_uid

    ipp = np.asarray(ds.ImagePositionPatient, float)
    for k in range(2):
        ds.SOPInstanceUID = generate_uid()
        ds.ImagePositionPatient = [float(x) for x in ipp + [0, 0, k]]
        ds.save_as(str(tmp_path / f"s{k}.dcm"))
    with pytest.raises(ReadError, match=r"JPEG-LS.*no decoder.*pip install pylibjpeg"):
        read_volume(tmp_path)


def test_dicom_mixed_orientations_refused(tmp_path):
    d = base_data()
    write_dicom(
        str(tmp_path),
        d,
        SPACING,
        ORIGIN,
        np.eye(3),
        iop=lambda k: [1, 0, 0, 0, 1, 0] if k else [1, 0, 0, 0, 0, -1],
    )
    with pytest.raises(ReadError, match="different orientations"):
        read_volume(tmp_path)


def test_dicom_irregular_gaps_listed(tmp_path):
    d = base_data()
    write_dicom(str(tmp_path), d, SPACING, ORIGIN, np.eye(3))
    os.remove(tmp_path / "IM0001.dcm")  # an inner slice lost: a 4 mm gap among 2 mm ones
    with pytest.raises(ReadError, match=r"irregular slice gaps \(2 mm x1, 4 mm x1\)"):
        read_volume(tmp_path)


def test_dicom_several_series_listed_with_descriptions(tmp_path):
    d = base_data()
    write_dicom(str(tmp_path), d, SPACING, ORIGIN, np.eye(3), prefix="A", series_uid="1.2.7")
    write_dicom(str(tmp_path), d[:2], SPACING, ORIGIN, np.eye(3), prefix="B", series_uid="1.2.8")
    with pytest.raises(
        ReadError,
        match=r"1\.2\.7 \('series A', 4 slices\); 1\.2\.8 \('series B', "
        r"2 slices\)",
    ):
        read_volume(tmp_path)
    assert read_volume(tmp_path, dataset="1.2.8").shape == (2, 5, 6)


@pytest.mark.parametrize("damage", ["empty", "truncated", "garbage"])
def test_dicom_bad_slice_named(tmp_path, damage):
    d = base_data()
    write_dicom(str(tmp_path), d, SPACING, ORIGIN, np.eye(3))
    bad = tmp_path / "IM0002.dcm"
    raw = bad.read_bytes()
    bad.write_bytes(
        {
            "empty": b"",
            "truncated": raw[: len(raw) - 20],
            "garbage": raw[:140] + bytes(range(256)) * 2,
        }[damage]
    )
    with pytest.raises(ReadError, match="IM0002"):
        read_volume(tmp_path)


def test_dicom_bad_rescale_refused(tmp_path):
    pydicom = pytest.importorskip("pydicom")
    write_dicom(str(tmp_path), base_data(), SPACING, ORIGIN, np.eye(3))
    for value, match in (("NaN", "RescaleSlope"), ("1e39", "give values")):
        f = str(tmp_path / "IM0000.dcm")
        ds = pydicom.dcmread(f)
        ds.RescaleSlope, ds.RescaleIntercept = ("NaN", 0) if value == "NaN" else (1, value)
        ds.save_as(f)
        with pytest.raises(ReadError, match=match):
            read_volume(tmp_path)


# ------------------------------------------------------------------ OME spacing


def test_ome_zarr_coordinate_transformations(tmp_path):
    zarr = pytest.importorskip("zarr")
    d = base_data()
    g = zarr.open_group(str(tmp_path / "img.zarr"), mode="w")
    g.create_array("0", shape=(1,) + d.shape, dtype=d.dtype)[:] = d[None]
    g.attrs["multiscales"] = [
        {
            "version": "0.4",
            "axes": [
                {"name": "c", "type": "channel"},
                {"name": "z", "type": "space"},
                {"name": "y", "type": "space"},
                {"name": "x", "type": "space"},
            ],
            "datasets": [
                {
                    "path": "0",
                    "coordinateTransformations": [
                        {"type": "scale", "scale": [1.0, 2.0, 0.8, 0.5]},
                        {"type": "translation", "translation": [0.0, 3.0, 2.0, 1.0]},
                    ],
                }
            ],
        }
    ]
    v = read_volume(tmp_path / "img.zarr")
    np.testing.assert_allclose(v.spacing, (0.5, 0.8, 2.0))
    np.testing.assert_allclose(v.origin, (1.0, 2.0, 3.0))
    np.testing.assert_array_equal(v.data, d)


def test_ome_tiff_physical_size(tmp_path):
    tifffile = pytest.importorskip("tifffile")
    d = base_data().astype(np.uint16)
    p = str(tmp_path / "a.ome.tif")
    tifffile.imwrite(
        p,
        d,
        metadata={"axes": "ZYX", "PhysicalSizeX": 0.5, "PhysicalSizeY": 0.8, "PhysicalSizeZ": 2.0},
    )
    v = read_volume(p)
    np.testing.assert_allclose(v.spacing, (0.5, 0.8, 2.0))
    np.testing.assert_array_equal(v.data, d)
