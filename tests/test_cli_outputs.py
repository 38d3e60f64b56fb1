"""What `lfdvr render` and `lfdvr demo` write and where: names from the input, no file
replaced without --overwrite (refused before any voxel is read), several INPUT paths as
a sequence, and a calibration's display as the rig."""

import os

import numpy as np
import pytest
from calibration import write_calibration

import lfdvr.cli.render as rc
from lfdvr import outputs
from lfdvr.cli import main

SMALL = ["--view-size", "8x8"]


@pytest.mark.parametrize(
    "inputs, stem",
    [
        ("scan.nii.gz", "scan"),
        ("data/scan.NII", "scan"),
        ("ct.nrrd", "ct"),
        ("head.mhd", "head"),
        ("sim.h5", "sim"),
        ("store.zarr/", "store"),
        ("series_dir", "series_dir"),
        ("frames/*.nrrd", "frames"),
        ("frames/step_*.nrrd", "step"),
        ("step_%03d.nrrd", "step"),
        ("run/%04d.vti", "run"),
        (["a/t_000.npy", "a/t_001.npy", "a/t_002.npy"], "t"),
        (["a/0.npy", "a/1.npy"], "a"),
        ("odd name (1).npy", "odd_name_1"),
        (".npy", "npy"),
    ],
)
def test_the_stem_is_the_inputs_name(inputs, stem):
    assert outputs.input_stem(inputs) == stem


def test_the_stem_of_a_scene_is_its_name():
    assert outputs.input_stem(None, scene="heart") == "heart"


def test_steps_are_numbered_only_when_there_are_several():
    assert outputs.step_stem("scan", 0, 1) == "scan"
    assert outputs.step_stem("scan", 3, 20) == "scan_0003"
    assert outputs.step_stem("scan", 0, None) == "scan_0000"


def _volume(path, steps=None):
    rng = np.random.default_rng(0)
    shape = (8, 8, 8) if steps is None else (steps, 8, 8, 8)
    np.save(path, rng.random(shape, dtype=np.float32))


def test_a_file_renders_under_its_own_name(tmp_path, capsys):
    _volume(tmp_path / "scan.npy")
    out = tmp_path / "out"
    argv = ["render", str(tmp_path / "scan.npy"), "--quilt", "2x2", *SMALL, "--out", str(out)]
    assert main(argv + ["--formats", "quilt,grid,npy,views"]) == 0
    assert sorted(os.listdir(out)) == [
        "scan.npy",
        "scan_grid.png",
        "scan_qs2x2a1.png",
        "scan_views",
    ]
    assert sorted(os.listdir(out / "scan_views")) == [f"view_0_{i}.png" for i in range(4)]
    assert "as scan*" in capsys.readouterr().out


def test_an_existing_output_is_refused_before_anything_is_read(tmp_path, capsys, monkeypatch):
    _volume(tmp_path / "scan.npy", steps=3)
    out = tmp_path / "out"
    out.mkdir()
    (out / "scan_0002_qs2x2a1.png").write_bytes(b"an earlier render")
    argv = ["render", str(tmp_path / "scan.npy"), "--quilt", "2x2", *SMALL, "--out", str(out)]
    read = []
    monkeypatch.setattr(rc, "_first_step", lambda *a: read.append(a) or pytest.fail("read"))
    assert main(argv + ["--formats", "quilt"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (
        f"lfdvr render: error: {out}/scan_0002_qs2x2a1.png exists; --overwrite replaces it, "
        "or give another --out or --name (see lfdvr render --help)"
    )
    assert not read and (out / "scan_0002_qs2x2a1.png").read_bytes() == b"an earlier render"
    assert sorted(os.listdir(out)) == ["scan_0002_qs2x2a1.png"]  # nothing else written
    monkeypatch.undo()
    assert main(argv + ["--formats", "quilt", "--overwrite"]) == 0
    assert sorted(os.listdir(out)) == [f"scan_{i:04d}_qs2x2a1.png" for i in range(3)]
    assert (out / "scan_0002_qs2x2a1.png").read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize(
    "formats, taken",
    [
        ("mp4", "heart_qs2x2a1.mp4"),
        ("grid", "heart_grid.png"),
        ("views", "heart_views/view_0_3.png"),
        ("exr,npy", "heart.npy"),
    ],
)
def test_every_format_is_checked(formats, taken, tmp_path, capsys):
    if "exr" in formats:
        pytest.importorskip("OpenEXR")
    if "mp4" in formats:
        pytest.importorskip("imageio_ffmpeg")
    out = tmp_path / "out"
    (out / taken).parent.mkdir(parents=True, exist_ok=True)
    (out / taken).symlink_to(tmp_path / "nowhere")  # a dangling link is taken too
    argv = ["render", "--scene", "heart", "--size", "12", "--quilt", "2x2", *SMALL]
    assert main(argv + ["--formats", formats, "--out", str(out)]) == 2
    assert f"{out}/{taken} exists" in capsys.readouterr().err


def test_a_preview_writes_beside_the_real_outputs_and_replaces_an_earlier_preview(tmp_path):
    argv = ["render", "--scene", "heart", "--quilt", "2x2", "--formats", "quilt", "--out"]
    argv.append(str(tmp_path))
    assert main(argv) == 0
    real = (tmp_path / "heart_qs2x2a0.75.png").read_bytes()
    assert main(argv + ["--preview"]) == 0
    assert main(argv + ["--preview"]) == 0  # again: the earlier preview is replaced
    assert sorted(os.listdir(tmp_path)) == ["heart_preview_qs2x2a0.75.png", "heart_qs2x2a0.75.png"]
    assert (tmp_path / "heart_qs2x2a0.75.png").read_bytes() == real
    assert main(argv) == 2  # the real one is still refused


def test_name_overrides_the_stem(tmp_path):
    argv = ["render", "--scene", "heart", "--size", "12", "--quilt", "2x2", *SMALL]
    assert main(argv + ["--formats", "grid", "--name", "mine", "--out", str(tmp_path)]) == 0
    assert os.listdir(tmp_path) == ["mine_grid.png"]


def test_several_input_paths_are_a_sequence(tmp_path):
    for i in range(3):
        _volume(tmp_path / f"t_{i:03d}.npy")
    files = [str(tmp_path / f"t_{i:03d}.npy") for i in range(3)]  # as the shell expands a glob
    out = tmp_path / "out"
    argv = ["render", *files, "--views", "2x2", *SMALL, "--formats", "npy", "--out", str(out)]
    assert main(argv) == 0
    assert sorted(os.listdir(out)) == [f"t_{i:04d}.npy" for i in range(3)]


def test_a_missing_one_of_several_inputs_is_refused(tmp_path, capsys):
    _volume(tmp_path / "a.npy")
    argv = ["render", str(tmp_path / "a.npy"), str(tmp_path / "b.npy"), "--out", str(tmp_path)]
    assert main(argv) == 2
    assert "no such file or folder" in capsys.readouterr().err


def test_demo_refuses_an_earlier_demo_unless_overwrite(tmp_path, capsys):
    pytest.importorskip("imageio_ffmpeg")
    from lfdvr.cli.demo import demo_outputs

    (tmp_path / "supernova_grid_5x5.png").write_bytes(b"earlier")
    argv = ["demo", "--size", "12", "--steps", "1", "--out", str(tmp_path)]
    assert main(argv) == 2
    assert f"{tmp_path}/supernova_grid_5x5.png exists; --overwrite" in capsys.readouterr().err
    assert os.listdir(tmp_path) == ["supernova_grid_5x5.png"]
    assert main(argv + ["--overwrite"]) == 0
    assert sorted(os.listdir(tmp_path)) == sorted(os.path.basename(p) for p in demo_outputs())


# --- a calibration's display ------------------------------------------------------------------


@pytest.fixture
def seen_rig(monkeypatch):
    seen = {}
    real = rc._rig

    def spy(args, formats, error):
        seen["rig"] = real(args, formats, error)
        seen["device"] = args.device
        return seen["rig"]

    monkeypatch.setattr(rc, "_rig", spy)
    return seen


@pytest.mark.parametrize(
    "serial, device, layout",
    [
        ("LKG-P03996", "portrait", (8, 6)),
        ("LKG-E00123", "go", (11, 6)),
        ("LKG-H1", "16-spatial", (11, 6)),
    ],
)
def test_render_calibration_implies_its_display(serial, device, layout, tmp_path, seen_rig):
    cal = write_calibration(tmp_path / "visual.json", serial)
    argv = ["render", "--scene", "heart", "--calibration", cal, "--formats", "quilt", "--preview"]
    assert main(argv + ["--out", str(tmp_path)]) == 0
    assert seen_rig["device"] == device and seen_rig["rig"].layout == layout
    [quilt] = tmp_path.glob("*_qs*.png")
    assert f"_qs{layout[0]}x{layout[1]}" in quilt.name


def test_render_calibration_and_the_same_display_agree(tmp_path, seen_rig):
    cal = write_calibration(tmp_path / "visual.json", "LKG-H0042")
    argv = ["render", "--scene", "heart", "--calibration", cal, "--device", "16-spatial-portrait"]
    assert main(argv + ["--formats", "quilt", "--preview", "--out", str(tmp_path)]) == 0
    assert seen_rig["rig"].layout == (11, 6)


def test_render_calibration_and_another_device_is_refused(tmp_path, capsys):
    cal = write_calibration(tmp_path / "visual.json", "LKG-P03996")
    argv = ["render", "--scene", "heart", "--calibration", cal, "--device", "go"]
    assert main(argv + ["--formats", "quilt", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(
        f"lfdvr render: error: --calibration {cal} is of a Looking Glass Portrait (serial "
        "LKG-P03996), --device go is a Looking Glass Go: give the display's own --device "
        "portrait, or leave --device out"
    )
    assert not list(tmp_path.glob("*.png"))


def test_render_explicit_quilt_wins_over_thewrite_calibration(tmp_path, seen_rig):
    cal = write_calibration(tmp_path / "visual.json", "LKG-P03996")
    argv = ["render", "--scene", "heart", "--calibration", cal, "--quilt", "4x2"]
    assert main(argv + ["--formats", "quilt", "--preview", "--out", str(tmp_path)]) == 0
    assert seen_rig["device"] is None and seen_rig["rig"].layout == (4, 2)


def test_render_calibration_of_an_unknown_display_says_so(tmp_path, capsys, seen_rig):
    cal = write_calibration(tmp_path / "visual.json", None)
    argv = ["render", "--scene", "heart", "--calibration", cal, "--quilt", "2x2"]
    assert main(argv + ["--formats", "quilt", "--preview", "--out", str(tmp_path)]) == 0
    assert f"lfdvr: {cal}: it has no serial; --device or --quilt" in capsys.readouterr().err
    assert seen_rig["rig"].layout == (2, 2)


def test_render_a_broken_calibration_is_one_line(tmp_path, capsys):
    bad = tmp_path / "visual.json"
    bad.write_text("{not json")
    assert main(["render", "--scene", "heart", "--calibration", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(bad) in err[0]
