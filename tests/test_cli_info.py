"""`lfdvr info FILE`: what a file holds, the statistics in bounded memory, a suggestion;
`lfdvr info` alone is unchanged."""

import tracemalloc

import numpy as np
import pytest

from lfdvr import file_info
from lfdvr.cli import main


def _nifti(path, affine, frame_time=None, frames=3, dtype=np.int16, values=None):
    nib = pytest.importorskip("nibabel")
    shape = (12, 10, 8) if frames is None else (12, 10, 8, frames)
    data = np.arange(np.prod(shape)).reshape(shape) % 1000 if values is None else values
    img = nib.Nifti1Image(data.astype(dtype), affine)
    if frame_time is not None:
        img.header.set_xyzt_units("mm", "sec")
        img.header["pixdim"][4] = frame_time
    nib.save(img, str(path))


def test_info_of_a_4d_nifti(tmp_path, capsys):
    path = tmp_path / "scan.nii.gz"
    _nifti(path, np.diag([-2.0, -2.0, 3.0, 1.0]), frame_time=0.05)
    assert main(["info", str(path)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == f"{path}: NIfTI"
    facts = {line.split(":")[0].strip(): line.split(":", 1)[1].strip() for line in out[1:]}
    assert facts["shape"] == "12 x 10 x 8 voxels (x, y, z)"
    assert facts["dtype"] == "int16"
    assert facts["spacing"] == "2 x 2 x 3 (world units per voxel)"
    assert facts["orientation"].startswith("LPS (the index axes")
    assert facts["time steps"] == "3, frame time 0.05 s (20 fps)"
    first = (np.arange(12 * 10 * 8 * 3).reshape(12, 10, 8, 3) % 1000)[..., 0]
    assert facts["value range of the first step"] == f"{first.min()} to {first.max()}"
    p1, p50, p99 = np.percentile(first, [1, 50, 99])
    assert facts["percentiles"] == f"1%: {p1:.6g}, 50%: {p50:.6g}, 99%: {p99:.6g}"
    assert facts["suggested"].startswith(f"--tf mr-default --range {p1:.6g} {p99:.6g}")
    assert facts["try"] == (
        f"lfdvr render {path} --tf mr-default --range {p1:.6g} {p99:.6g} --device portrait "
        "--formats quilt"
    )


def test_the_suggested_command_runs(tmp_path, capsys):
    path = tmp_path / "scan.nii.gz"
    _nifti(path, np.diag([2.0, 2.0, 2.0, 1.0]), frames=None)
    assert main(["info", str(path)]) == 0
    [cmd] = [line for line in capsys.readouterr().out.splitlines() if "try:" in line]
    argv = cmd.split("try:")[1].split()[1:]
    assert main(argv + ["--preview", "--out", str(tmp_path / "out")]) == 0


def test_a_ct_is_suggested_a_ct_preset_in_its_own_units(tmp_path, capsys):
    rng = np.random.default_rng(0)
    path = tmp_path / "ct.nii.gz"
    values = rng.integers(-1024, 2500, (12, 10, 8))
    _nifti(path, np.diag([1.0, 1.0, 1.0, 1.0]), frames=None, values=values)
    assert main(["info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "time steps:  1, no frame time in the file" in out
    assert f"suggested:   --tf ct-soft-tissue: values from {values.min()} to {values.max()}" in out


def test_an_mr_with_a_few_negative_voxels_is_not_taken_for_a_ct(capsys):
    # nibabel's own T1 MR: values from -610 to 30393, 1st percentile about 1200.
    nib = pytest.importorskip("nibabel")
    from nibabel.testing import data_path

    path = f"{data_path}/anatomical.nii"
    assert nib.load(path).get_fdata().min() < -500
    assert main(["info", path]) == 0
    out = capsys.readouterr().out
    assert "suggested:   --tf mr-default --range " in out
    assert "MR-like" in out


def test_a_sequence_of_files_and_an_unoriented_array(tmp_path, capsys):
    for i in range(4):
        np.save(tmp_path / f"t_{i}.npy", np.full((4, 5, 6), i, np.float32))
    assert main(["info", str(tmp_path / "t_*.npy")]) == 0
    out = capsys.readouterr().out
    assert "files:       4" in out and "time steps:  4, no frame time" in out
    assert "shape:       6 x 5 x 4 voxels" in out
    assert "orientation: none in the file" in out
    assert "value range of the first step: 0 to 0" in out
    files = [str(tmp_path / f"t_{i}.npy") for i in range(4)]  # as the shell expands a glob
    assert main(["info", *files]) == 0
    assert "files:       4" in capsys.readouterr().out


def test_nan_voxels_are_counted_and_left_out(tmp_path, capsys):
    a = np.linspace(0, 1, 1000, dtype=np.float32).reshape(10, 10, 10)
    a[0, 0, :3] = np.nan
    a[1, 1, 1] = np.inf
    np.save(tmp_path / "v.npy", a)
    assert main(["info", str(tmp_path / "v.npy")]) == 0
    out = capsys.readouterr().out
    assert "non-finite:  4 voxels" in out and "value range: 0.003003 to 1" in out


def test_oblique_axes_are_named_and_measured():
    c, s = np.cos(np.radians(10)), np.sin(np.radians(10))
    d = np.array([[-1.0, 0, 0], [0, c, -s], [0, s, c]])
    assert file_info.axis_codes(d) == "LAS"
    assert file_info.obliquity(d) == pytest.approx(10.0)
    assert file_info.axis_codes(np.diag([1.0, -1.0, -1.0])) == "RPI"
    assert file_info.axis_codes([[0, 0, 1.0], [1.0, 0, 0], [0, 1.0, 0]]) == "ASR"


def test_statistics_take_bounded_memory():
    a = np.random.default_rng(0).random(1 << 26, dtype=np.float32).reshape(256, 512, 512)
    a[::97, 3, 5] = np.nan  # non-finite voxels: the slabs are filtered one at a time
    tracemalloc.start()
    try:
        stats = file_info.value_stats(a)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < a.nbytes / 2, f"{peak / 2**20:.0f} MiB for a {a.nbytes / 2**20:.0f} MiB volume"
    assert stats["nonfinite"] == len(range(0, 256, 97))
    assert 0 <= stats["min"] < 1e-6 and 1 - 1e-6 < stats["max"] < 1
    assert stats["percentiles"][50.0] == pytest.approx(0.5, abs=0.01)


def test_info_without_a_file_is_unchanged(capsys):
    assert main(["info"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("lfdvr ") and "cpu backend" in out and "default brick size" in out


def test_info_of_a_missing_file_is_one_line(tmp_path, capsys):
    assert main(["info", str(tmp_path / "nope.nii.gz")]) == 2
    assert capsys.readouterr().err.strip() == (
        f"lfdvr: error: no such file or folder: '{tmp_path / 'nope.nii.gz'}'"
    )
