"""The `lfdvr` command line: real runs to files, and one-line errors with exit code 2."""

import numpy as np
import pytest

from lfdvr.cli import main


def test_render_scene_writes_grid_and_quilt(tmp_path, capsys):
    rc = main(
        [
            "render",
            "--scene",
            "supernova",
            "--size",
            "24",
            "--views",
            "4x1",
            "--view-size",
            "24x32",
            "--formats",
            "grid,quilt,npy",
            "--out",
            str(tmp_path),
            "--name",
            "sn",
        ]
    )
    assert rc == 0
    files = sorted(p.name for p in tmp_path.iterdir())
    assert any(f.endswith(".npy") for f in files) and any("_qs2x2a0.75" in f for f in files), (
        files
    )  # 4 views: a 2x2 quilt
    lf = np.load(next(tmp_path.glob("*.npy")))
    assert lf.shape == (1, 4, 32, 24, 4) and lf[..., 3].max() > 0
    assert "rendered 1 step(s)" in capsys.readouterr().out


def test_render_4d_file_renders_every_step(tmp_path, capsys):
    path = tmp_path / "seq.npy"
    np.save(path, np.random.default_rng(0).random((3, 12, 12, 12), dtype=np.float32))
    assert (
        main(
            [
                "render",
                str(path),
                "--views",
                "2x2",
                "--view-size",
                "8x8",
                "--formats",
                "npy",
                "--out",
                str(tmp_path / "out"),
            ]
        )
        == 0
    )
    assert len(list((tmp_path / "out").glob("*.npy"))) == 3


@pytest.mark.parametrize(
    "argv, words",
    [
        (["render"], "INPUT"),
        (
            [
                "render",
                "--scene",
                "supernova",
                "--size",
                "16",
                "--sampling",
                "hardware",
                "--backend",
                "cpu",
            ],
            "needs backend='cuda'",
        ),
        (
            ["render", "--scene", "supernova", "--size", "16", "--formats", "gif"],
            "unknown output formats",
        ),
        (["render", "/no/such/file.nii.gz"], "file.nii.gz"),
    ],
)
def test_user_mistakes_are_one_line_and_exit_2(argv, words, tmp_path, capsys):
    assert main(argv + ["--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert words in err and len(err.splitlines()) == 1, err


def test_info_names_backends_and_brick_size(capsys):
    assert main(["info"]) == 0
    out = capsys.readouterr().out
    assert "cpu backend" in out and "cuda backend" in out and "default brick size" in out


# --- checked before anything is read or rendered --------------------------------------------

SCENE = ["render", "--scene", "heart", "--size", "16"]


@pytest.mark.parametrize(
    "argv, words",
    [
        (SCENE + ["--frames", "0"], "--frames"),
        (SCENE + ["--frames", "-2"], "--frames"),
        (SCENE + ["--fps", "-3", "--quilt", "2x1", "--formats", "mp4"], "--fps"),
        (SCENE + ["--fps", "0", "--quilt", "2x1", "--formats", "mp4"], "--fps"),
        (SCENE + ["--fps", "-5"], "--fps"),
        (["render", "--scene", "heart", "--size", "100000"], "GiB"),
        (["render", "--scene", "heart", "--size", "0"], "--size"),
        (["bench", "--size", "0"], "--size"),
        (["bench", "--steps", "-1"], "--steps"),
        (SCENE + ["--quilt", "8"], "8x6"),
        (SCENE + ["--quilt", "0x6"], "positive"),
        (SCENE + ["--device", "nosuch"], "portrait"),
        (SCENE + ["--device", "go", "--quilt", "8x6"], "not allowed"),
        (SCENE + ["--frames", "20", "--formats", "mp4"], "horizontal-only"),
        (SCENE + ["--views", "8x6", "--formats", "quilt,grid"], "--quilt 8x6"),
        (SCENE + ["--quilt", "2x1", "--formats", "mp4", "--background", "none"], "transparent"),
        (SCENE + ["--tf", "nosuch"], "--tf"),
        (SCENE + ["--tf", "missing.json"], "does not exist"),
        (SCENE + ["--range", "1", "1"], "LO < HI"),
        (SCENE + ["--background", "purpleish"], "colour"),
        (SCENE + ["--view-cone", "200"], "--view-cone"),
        (SCENE + ["--view-cone", "30", "--baseline", "1"], "not both"),
        (SCENE + ["--elevation", "95"], "-90 and 90"),
        (SCENE + ["--fov", "0"], "--fov"),
        (SCENE + ["--up", "0,0,0"], "up"),
        (SCENE + ["--views", "100x100", "--view-size", "4000x4000"], "GiB"),
        (SCENE + ["--ert", "2"], "--ert"),
        (SCENE + ["--total", "100x100", "--views", "3x3"], "divisible"),
        (["render", "--scene", "nosuch"], "heart"),
        (["render", "frames/*.nrrd"], "no file matches"),
        (["render", "x.nii.gz", "--size", "16"], "--scene only"),
    ],
)
def test_cli_mistakes_are_refused_before_any_work(argv, words, tmp_path, capsys, monkeypatch):
    import lfdvr.cli.render

    def no_work(*a, **k):
        raise AssertionError("read or rendered before refusing")

    monkeypatch.setattr(lfdvr.cli.render, "_first_step", no_work)
    monkeypatch.chdir(tmp_path)
    assert main(argv + ["--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert words in err and len(err.splitlines()) == 1, err


def test_geometry_mistakes_are_one_line_before_rendering(tmp_path, capsys):
    assert main(SCENE + ["--distance", "0.1", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert "bounding sphere" in err and len(err.splitlines()) == 1
    assert not list(tmp_path.iterdir())


def test_version(capsys):
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"lfdvr {lfdvr.__version__}"


# --- Looking Glass from the command line ------------------------------------------------------

import lfdvr  # noqa: E402
from lfdvr.io import read_quilt_metadata  # noqa: E402


@pytest.mark.parametrize(
    "argv, name, views",
    [
        (["--quilt", "4x3", "--view-size", "12x16"], "_qs4x3a0.75.png", 12),
        (["--device", "portrait", "--preview"], "_qs8x6a0.75.png", 48),
        (["--device", "16", "--preview"], "_qs5x9a1.7778.png", 45),
        (["--views", "6x1", "--view-size", "12x16"], "_qs3x2a0.75.png", 6),
    ],
)
def test_quilt_stills_from_quilt_and_device(argv, name, views, tmp_path):
    assert main(SCENE + argv + ["--formats", "quilt", "--out", str(tmp_path)]) == 0
    [path] = tmp_path.glob("*_qs*.png")
    assert path.name == ("heart_preview" if "--preview" in argv else "heart") + name
    meta = read_quilt_metadata(path)
    assert meta["LKGNumViews"] == views and meta["LKGType"] == "quilt"
    from PIL import Image

    with Image.open(path) as img:
        assert img.mode == "RGB"  # on black, as the displays show it


def test_device_sets_tile_size_and_view_cone(monkeypatch, tmp_path):
    import lfdvr.cli.render as rc

    seen = {}
    real = rc._camera

    def spy(args, rig, volume, tf=None):
        seen["cam"] = real(args, rig, volume, tf)
        return seen["cam"]

    monkeypatch.setattr(rc, "_camera", spy)
    assert main(SCENE + ["--device", "go", "--formats", "npy", "--out", str(tmp_path)]) == 0
    cam = seen["cam"]
    assert cam.views == (66, 1) and cam.view_size == (372, 682)
    assert cam.view_cone[0] == pytest.approx(40.0)


def _video_info(path):
    import imageio_ffmpeg

    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    frames = sum(1 for _ in reader)
    return meta, frames


def test_quilt_video_is_named_like_a_still_and_streams_every_step(tmp_path, capsys):
    assert (
        main(
            SCENE
            + [
                "--frames",
                "3",
                "--quilt",
                "3x2",
                "--view-size",
                "12x16",
                "--fps",
                "5",
                "--formats",
                "mp4",
                "--out",
                str(tmp_path),
            ]
        )
        == 0
    )
    [video] = tmp_path.glob("*.mp4")
    assert video.name == "heart_qs3x2a0.75.mp4"
    meta, frames = _video_info(video)
    assert frames == 3 and meta["fps"] == 5 and tuple(meta["size"]) == (36, 32)
    err = capsys.readouterr().err
    assert "render+encode 3/3" in err  # stderr is not a terminal here: plain log lines


def _nifti_4d(path, frame_time, units="sec"):
    nib = pytest.importorskip("nibabel")
    data = np.random.default_rng(0).random((10, 10, 10, 2)).astype(np.float32)
    img = nib.Nifti1Image(data, np.eye(4))
    img.header.set_xyzt_units("mm", units)
    img.header["pixdim"][4] = frame_time
    nib.save(img, str(path))


def test_video_fps_comes_from_the_files_frame_time_unless_given(tmp_path, capsys):
    path = tmp_path / "seq.nii.gz"
    _nifti_4d(path, 250.0, "msec")  # 4 steps a second
    common = ["render", str(path), "--quilt", "2x1", "--view-size", "8x8", "--formats", "mp4"]
    assert main(common + ["--out", str(tmp_path / "a")]) == 0
    assert _video_info(tmp_path / "a" / "seq_qs2x1a1.mp4")[0]["fps"] == 4
    assert main(common + ["--fps", "12", "--out", str(tmp_path / "b")]) == 0
    assert _video_info(tmp_path / "b" / "seq_qs2x1a1.mp4")[0]["fps"] == 12
    _nifti_4d(path, 2000.0)  # 2000 s a step: not a rate to watch; the default, and a note
    capsys.readouterr()
    assert main(common + ["--out", str(tmp_path / "c")]) == 0
    assert _video_info(tmp_path / "c" / "seq_qs2x1a1.mp4")[0]["fps"] == 10
    assert "frame time, 2000 s" in capsys.readouterr().err
    np.save(tmp_path / "plain.npy", np.zeros((2, 6, 6, 6), np.float32))  # no time: 10 fps
    common[1] = str(tmp_path / "plain.npy")
    assert main(common + ["--out", str(tmp_path / "d")]) == 0
    assert _video_info(tmp_path / "d" / "plain_qs2x1a1.mp4")[0]["fps"] == 10


# --- inputs, transfer functions, backgrounds --------------------------------------------------


def test_glob_and_printf_patterns_render_every_file(tmp_path):
    rng = np.random.default_rng(0)
    for i in range(3):
        np.save(tmp_path / f"step_{i:03d}.npy", rng.random((8, 8, 8), dtype=np.float32))
    for pattern in ("step_*.npy", "step_%03d.npy"):
        out = tmp_path / pattern.replace("*", "glob").replace("%", "p")
        assert (
            main(
                [
                    "render",
                    str(tmp_path / pattern),
                    "--views",
                    "2x1",
                    "--view-size",
                    "8x8",
                    "--formats",
                    "npy",
                    "--out",
                    str(out),
                ]
            )
            == 0
        )
        assert len(list(out.glob("*.npy"))) == 3


def test_json_range_is_respected(tmp_path):
    tf = tmp_path / "tf.json"
    tf.write_text('{"table": [[1, 1, 1, 0], [1, 1, 1, 1]], "range": [10, 20]}')
    data = tmp_path / "v.npy"
    np.save(data, np.random.default_rng(0).random((10, 10, 10), dtype=np.float32))
    base = ["render", str(data), "--views", "2x1", "--view-size", "8x8", "--formats", "npy"]
    assert main(base + ["--tf", str(tf), "--out", str(tmp_path / "own")]) == 0
    assert np.load(next((tmp_path / "own").glob("*.npy")))[..., 3].max() == 0  # all below 10
    assert main(base + ["--tf", str(tf), "--range", "0", "1", "--out", str(tmp_path / "r")]) == 0
    assert np.load(next((tmp_path / "r").glob("*.npy")))[..., 3].max() > 0


@pytest.mark.parametrize("tf", ["gray", "viridis", "ct-bone", "mr-default", "ultrasound"])
def test_every_kind_of_tf_name_renders(tf, tmp_path):
    if tf == "viridis":
        pytest.importorskip("matplotlib")
    assert (
        main(
            SCENE
            + [
                "--tf",
                tf,
                "--views",
                "2x1",
                "--view-size",
                "8x8",
                "--formats",
                "npy",
                "--out",
                str(tmp_path),
            ]
        )
        == 0
    )


def test_background_composites_grids(tmp_path):
    from PIL import Image

    grid = SCENE + ["--views", "2x2", "--view-size", "12x12", "--formats", "grid"]
    assert main(grid + ["--background", "white", "--out", str(tmp_path)]) == 0
    with Image.open(next(tmp_path.glob("*_grid.png"))) as img:
        assert img.mode == "RGB" and img.getpixel((0, 0)) == (255, 255, 255)
    assert main(grid + ["--out", str(tmp_path / "alpha")]) == 0
    with Image.open(next((tmp_path / "alpha").glob("*_grid.png"))) as img:
        assert img.mode == "RGBA" and img.getpixel((0, 0))[3] == 0  # transparent by default


def test_a_module_can_register_a_subcommand(monkeypatch, capsys):
    import sys
    import types

    from lfdvr.cli import commands

    mod = types.ModuleType("lfdvr_test_subcommand")

    def add_parser(sub):
        p = sub.add_parser("hello")
        p.set_defaults(func=lambda args: print("hello") or 0)

    mod.add_parser = add_parser
    monkeypatch.setitem(sys.modules, mod.__name__, mod)
    monkeypatch.setattr(
        commands,
        "SUBCOMMAND_MODULES",
        commands.SUBCOMMAND_MODULES + (mod.__name__, "lfdvr_no_such_module"),
    )
    assert main(["hello"]) == 0 and capsys.readouterr().out.strip() == "hello"
