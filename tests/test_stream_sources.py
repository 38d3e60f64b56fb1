"""The stream sources (lfdvr.sources): an ADIOS2 writer and an OpenIGTLink sender each run
as a process of their own on loopback, bounded in time; lfdvr reads in this process.

- a lossless SST stream renders as the same arrays rendered from memory, step by step;
- "latest" never holds back a writer that runs faster than the renders;
- bad input (no such variable, 2D, complex, truncated BP5 and BP4 files, a dead SST contact file,
  no writer at all) is one SourceError naming the path and the problem, and one line of
  `lfdvr render`;
- under mpirun each rank reads only its slab of a BP5 file's steps, and the light fields
  (with the value range and framing the ranks find together) are one process's;
- OpenIGTLink images are placed by their IJK-to-world matrix (LPS) exactly as a Volume
  built from that matrix, the stream survives the sender's restart, and an image that
  fails its CRC-64 is an error.
"""

from __future__ import annotations

import importlib.util
import os
import pathlib
import re
import socket
import subprocess
import sys
import time

import numpy as np
import pytest
from mpi_run import MPIRUN, mpi_env, needs_mpi
from stream_peers import ORIGIN, SPACING, step_array

import lfdvr
from lfdvr.sources import SourceError

ROOT = pathlib.Path(__file__).resolve().parents[1]
PEERS = str(ROOT / "tests" / "stream_peers.py")
SENDER = str(ROOT / "examples" / "igtl_sender.py")

pytestmark = pytest.mark.timeout(120)

needs_adios2 = pytest.mark.skipif(
    importlib.util.find_spec("adios2") is None,
    reason="adios2 is not installed (pip install 'lfdvr[streams]')",
)
needs_pyigtl = pytest.mark.skipif(
    importlib.util.find_spec("pyigtl") is None,
    reason="pyigtl is not installed (pip install 'lfdvr[streams]')",
)


class Peer:
    """A writer or sender process, stopped (killed if need be) when the test ends."""

    def __init__(self, args, cwd):
        self.log = pathlib.Path(cwd) / f"peer-{time.monotonic_ns()}.log"
        with open(self.log, "w") as out:
            self.proc = subprocess.Popen(
                [sys.executable, *args], cwd=cwd, stdout=out, stderr=subprocess.STDOUT
            )

    def wait(self, timeout=60) -> str:
        self.proc.wait(timeout=timeout)
        return self.log.read_text()

    def stop(self):
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()


@pytest.fixture
def peers(tmp_path):
    started = []

    def start(*args):
        peer = Peer(args, tmp_path)
        started.append(peer)
        return peer

    yield start
    for peer in started:
        peer.stop()


def _camera_tf(volume):
    cam = lfdvr.LightFieldCamera.orbit(volume, views=(3, 2), view_size=(24, 20))
    return cam, lfdvr.TransferFunction.preset("fire", (0.2, 1.0))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# --- ADIOS2 -----------------------------------------------------------------------------------


@needs_adios2
def test_sst_lossless_stream_equals_rendering_from_memory(tmp_path, peers):
    steps = 4
    writer = peers(PEERS, "adios2", "gs.bp", "--steps", str(steps), "--param", "QueueLimit=1")
    path = tmp_path / "gs.bp"
    source = lfdvr.sources.adios2(path, "U", engine="SST", timeout=30)
    reference = lfdvr.Volume(step_array(0), SPACING, ORIGIN)
    cam, tf = _camera_tf(reference)
    renderer = lfdvr.Renderer(cam, tf, backend="cpu")
    frames = list(renderer.stream(source))
    assert [f.index for f in frames] == list(range(steps))
    for k, frame in enumerate(frames):
        expected = renderer.render(lfdvr.Volume(step_array(k), SPACING, ORIGIN))
        np.testing.assert_array_equal(frame.images, expected.images, err_msg=f"step {k}")
    assert source.times == [0.25 * k for k in range(steps)]
    assert source.steps == list(range(steps))
    assert source.end_reason == "end of stream"
    assert "wrote 4" in writer.wait()


@needs_adios2
def test_sst_stream_volume_is_not_copied(tmp_path, peers):
    peers(PEERS, "adios2", "gs.bp", "--steps", "1")
    source = lfdvr.sources.adios2(tmp_path / "gs.bp", "U", timeout=30)
    read, made = source._next_volume, []
    source._next_volume = lambda: made.append(read()) or made[-1]
    volume = next(lfdvr.iter_volumes(source))  # what Renderer.stream and lfdvr.view take
    assert volume is made[0][0] and volume.data.dtype == np.float32
    np.testing.assert_array_equal(volume.data, step_array(0))
    np.testing.assert_array_equal(volume.spacing, SPACING)
    np.testing.assert_array_equal(volume.origin, ORIGIN)
    source.close()


@needs_adios2
def test_latest_mode_never_blocks_a_writer_faster_than_the_render(tmp_path, peers):
    # The writer's queue holds one step and blocks when it is full: only a reader that
    # keeps taking steps lets it run at its own pace.
    steps = 40
    writer = peers(
        PEERS,
        "adios2",
        "gs.bp",
        "--steps",
        str(steps),
        "--shape",
        "16",
        "16",
        "16",
        "--sleep",
        "0.01",
        "--param",
        "QueueLimit=1",
        "--param",
        "QueueFullPolicy=Block",
    )
    source = lfdvr.sources.adios2(tmp_path / "gs.bp", "U", timeout=30, mode="latest")
    first = lfdvr.Volume(step_array(0, (16, 16, 16)), SPACING, ORIGIN)
    cam, tf = _camera_tf(first)
    shown = []
    with lfdvr.Renderer(cam, tf, backend="cpu").stream(source, mode="latest") as frames:
        for frame in frames:
            shown.append(frame.index)
            time.sleep(0.25)  # a render far slower than the writer
    out = writer.wait()
    took = float(out.split(" in ")[1].split()[0])
    assert took < 0.25 * steps / 2, out  # a blocked writer would take ~0.25 s a step
    assert len(shown) < steps / 2
    # The last step always arrives: the newest one is kept, older ones are dropped.
    assert source.steps[shown[-1]] == steps - 1


@needs_adios2
@pytest.mark.parametrize("engine", ["BP5", "BP4"])
def test_a_bp_file_is_read_while_it_is_written(tmp_path, peers, engine):
    peers(PEERS, "adios2", "sim.bp", "--engine", engine, "--steps", "5", "--sleep", "0.2")
    source = lfdvr.sources.adios2(tmp_path / "sim.bp", "U", engine=engine, timeout=30)
    got = [v.data.copy() for v in source]
    assert len(got) == 5 and source.end_reason == "end of stream"
    for k, data in enumerate(got):
        np.testing.assert_array_equal(data, step_array(k))


def _bp5(path, engine="BP5", **variables):
    import adios2

    ad = adios2.Adios()
    io = ad.declare_io(f"w{time.monotonic_ns()}")
    io.set_engine(engine)
    with adios2.Stream(io, str(path), "w") as out:
        for k in range(3):
            out.begin_step()
            for name, value in variables.items():
                out.write(name, value(k) if callable(value) else value)
            out.end_step()
    return str(path)


@needs_adios2
def test_openpmd_mesh_geometry_and_time(tmp_path):
    import adios2

    io = adios2.Adios().declare_io("openpmd")
    io.set_engine("BP5")
    data = step_array(0)  # (z, y, x) = (10, 12, 14)
    with adios2.Stream(io, str(tmp_path / "pmd.bp"), "w") as out:
        for iteration in (9, 10):  # one iteration a step, as openPMD-api writes them
            out.begin_step()
            mesh = f"/data/{iteration}/meshes/rho"
            out.write(mesh, data + iteration)
            out.write_attribute("gridSpacing", np.array([3.0, 2.0, 1.0]), mesh)  # z, y, x
            out.write_attribute("gridGlobalOffset", np.array([30.0, 20.0, 10.0]), mesh)
            out.write_attribute("gridUnitSI", np.array([1e-3]), mesh)
            out.write_attribute("axisLabels", ["z", "y", "x"], mesh)
            out.write_attribute("dataOrder", "C", mesh)
            out.write_attribute(f"/data/{iteration}/time", np.array([0.5 * iteration]))
            out.write_attribute(f"/data/{iteration}/timeUnitSI", np.array([2.0]))
            out.end_step()
    source = lfdvr.sources.adios2(tmp_path / "pmd.bp", "rho")
    volumes = list(source)
    assert len(volumes) == 2
    np.testing.assert_array_equal(volumes[1].data, data + 10)
    np.testing.assert_allclose(volumes[0].spacing, [1e-3, 2e-3, 3e-3])  # x, y, z, in metres
    np.testing.assert_allclose(volumes[0].origin, [10e-3, 20e-3, 30e-3])
    assert source.times == [9.0, 10.0]


def _truncate(path, name, size):
    with open(os.path.join(path, name), "r+b") as f:
        f.truncate(size)
    return path


def _bad_inputs(tmp):
    good = lambda k: step_array(k)  # noqa: E731
    yield "missing variable", _bp5(tmp / "v.bp", V=good), "no variable 'U' in step 0; it has V"
    yield "2D", _bp5(tmp / "a.bp", U=np.ones((4, 5), np.float32)), "'U' is 2D, shape (4, 5)"
    yield (
        "complex",
        _bp5(tmp / "c.bp", U=np.ones((4, 5, 6), np.complex64)),
        "'U' holds float complex values; a volume needs real numbers",
    )
    for name, size, problem in (
        ("data.0", 100, "data.0 is truncated: step 0's data reach byte"),
        ("data.0", 8000, "data.0 is truncated: step 1's data reach byte"),
        ("md.0", 100, "md.0 is truncated: step 0's metadata end at byte"),
        ("mmd.0", 100, "mmd.0 is truncated: it ends inside a record"),
        ("md.idx", 80, "its index md.idx ends inside a record"),
    ):
        path = _bp5(tmp / f"t-{name}-{size}.bp", U=good)
        yield f"truncated {name}", _truncate(path, name, size), problem
    for name, size, problem in (  # BP4, the default engine of ADIOS2 before 2.9
        ("data.0", 100, "data.0 is truncated: step 0's data reach byte"),
        ("data.0", 8000, "data.0 is truncated: step 1's data reach byte"),
        ("data.0", 40, "the data files are truncated: step 0's group at byte 64 is in none"),
        ("md.0", 100, "md.0 is truncated: step 0's metadata end at byte"),
        ("md.idx", 80, "its index md.idx ends inside a record"),
    ):
        path = _bp5(tmp / f"t4-{name}-{size}.bp", engine="BP4", U=good)
        yield f"truncated BP4 {name}", _truncate(path, name, size), problem
    dead = tmp / "dead.bp"
    (tmp / "dead.bp.sst").write_text(
        "#ADIOS2-SST v0\n0x5589d2c1a9a0:AAMAAJTJ8o3rugAAATkCmAICAMDe\n"
    )
    yield "dead contact file", str(dead), "no writer is running: its contact file"
    yield "no writer", str(tmp / "nobody.bp"), "no SST writer appeared"


@needs_adios2
@pytest.mark.timeout(60)  # each source gives up after its timeout of 1 s
def test_bad_inputs_are_one_clear_error(tmp_path):
    for what, path, problem in _bad_inputs(tmp_path):
        source = lfdvr.sources.adios2(path, "U", timeout=1)
        with pytest.raises(SourceError) as info:
            for _ in source:
                pass
        message = str(info.value)
        assert problem in message and repr(path) in message, (what, message)
        assert info.value.path == path and info.value.problem in message


@needs_adios2
def test_the_command_line_says_it_in_one_line(tmp_path, capsys):
    from lfdvr.cli import main

    path = _truncate(_bp5(tmp_path / "t.bp", U=step_array), "data.0", 100)
    out = str(tmp_path / "out")
    assert main(["render", f"adios2:{path}", "--var", "U", "--out", out]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("lfdvr: error: cannot read ADIOS2 BP file")
    assert "data.0 is truncated" in err[0]
    assert main(["render", f"adios2:{path}", "--out", out]) == 2
    assert "give the variable to render, --var NAME" in capsys.readouterr().err
    assert main(["view", "igtl://127.0.0.1:1", "--var", "U"]) == 2
    assert "--var: not for igtl inputs" in capsys.readouterr().err


@needs_adios2
@needs_mpi
@pytest.mark.parametrize(
    "options",
    [["--range", "0.2", "1.0", "--brick-size", "4"], ["--shading", "--brick-size", "4"]],
    ids=["given-range", "data-range-shaded"],
)
def test_a_bp5_file_under_mpirun_renders_as_one_process(tmp_path, options):
    """Each of 3 ranks reads its slab of every step (a third of it, and its ghost
    layers); the value range and the framing that the ranks find together are one
    process's, so the light fields are one process's."""
    path = _bp5(tmp_path / "sim.bp", U=step_array)
    args = ["render", f"adios2:{path}", "--var", "U", "--views", "4x3", "--view-size", "12x10"]
    args += ["--formats", "npy", "--tf", "fire", *options]
    env = mpi_env()
    cli = [sys.executable, "-m", "lfdvr.cli", *args]
    one = subprocess.run([*cli, "--out", "one"], cwd=tmp_path, capture_output=True, text=True)
    assert one.returncode == 0, one.stderr
    three = subprocess.run(
        [MPIRUN, "-n", "3", "--oversubscribe", *cli, "--out", "three", "--distributed"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
    )
    assert three.returncode == 0, three.stdout[-3000:] + three.stderr[-3000:]
    held = re.search(r"3 ranks, each holding at most (\d+)% of a step", three.stdout)
    assert held and int(held.group(1)) < 80, three.stdout
    names = sorted(p.name for p in (tmp_path / "one").iterdir())
    assert len(names) == 3 and names == sorted(p.name for p in (tmp_path / "three").iterdir())
    for name in names:
        np.testing.assert_allclose(
            np.load(tmp_path / "three" / name), np.load(tmp_path / "one" / name), atol=1e-5
        )


@needs_adios2
@needs_mpi
def test_each_rank_reads_only_its_box_of_a_bp5_file(tmp_path):
    path = _bp5(tmp_path / "sim.bp", U=step_array)
    env = mpi_env()
    run = subprocess.run(
        [MPIRUN, "-n", "2", "--oversubscribe", sys.executable, PEERS, "mpi-boxes", path],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=60,
        env=env,
    )
    assert run.returncode == 0 and "OK 3 steps" in run.stdout, run.stdout + run.stderr[-3000:]


def test_a_box_outside_the_variable_is_refused(tmp_path):
    pytest.importorskip("adios2")
    path = _bp5(tmp_path / "b.bp", U=step_array)
    source = lfdvr.sources.adios2(path, "U", box=((0, 15), (0, 12), (0, 10)))
    with pytest.raises(SourceError, match="box .* reaches past the variable's x size 14"):
        next(source)
    part = next(lfdvr.sources.adios2(path, "U", box=((2, 6), (0, 12), (4, 10))))
    np.testing.assert_array_equal(part.data, step_array(0)[4:10, :, 2:6])
    np.testing.assert_allclose(part.origin, [2.0, 0.0, 4.0])  # its first voxel's place


# --- OpenIGTLink ------------------------------------------------------------------------------


def _sender_module():
    spec = importlib.util.spec_from_file_location("igtl_sender", SENDER)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@needs_pyigtl
@pytest.mark.parametrize("dtype", ["int16", "float64"])
def test_igtl_images_are_placed_by_their_matrix(tmp_path, peers, dtype):
    port, size = _free_port(), 20
    peers(SENDER, "--port", str(port), "--size", str(size), "--count", "2", "--dtype", dtype)
    source = lfdvr.sources.igtl("127.0.0.1", port, timeout=30, mode="lossless")
    volume = next(source)
    source.close()
    assert volume.data.dtype == (np.int16 if dtype == "int16" else np.float32)
    assert volume.oriented and source.device == "Phantom"
    # The same matrix (as sent: float32) taken by hand: LPS to RAS, its columns' lengths
    # and directions.
    lps = _sender_module().ijk_to_lps(size).astype(np.float32).astype(np.float64)
    ras = np.diag([-1.0, -1.0, 1.0, 1.0]) @ lps
    spacing = np.linalg.norm(ras[:3, :3], axis=0)
    direct = lfdvr.Volume(volume.data, spacing, ras[:3, 3], ras[:3, :3] / spacing)
    np.testing.assert_allclose(volume.index_to_world, ras, atol=1e-5)
    assert not np.allclose(volume.direction, np.eye(3))
    cam = lfdvr.LightFieldCamera.orbit(direct, views=(3, 1), view_size=(24, 24))
    tf = lfdvr.TransferFunction.preset("fire", lfdvr.percentile_range(direct.data))
    a = lfdvr.render(volume, cam, tf, backend="cpu").images
    b = lfdvr.render(direct, cam, tf, backend="cpu").images
    np.testing.assert_allclose(a, b, atol=1e-4)
    assert a[..., 3].max() > 0.1  # the phantom is in view


@needs_pyigtl
def test_igtl_stream_survives_the_senders_restart(tmp_path, peers):
    port = _free_port()
    source = lfdvr.sources.igtl("127.0.0.1", port, timeout=30, mode="lossless")
    first = peers(SENDER, "--port", str(port), "--size", "12", "--count", "3", "--fps", "20")
    got = [next(source) for _ in range(3)]
    first.wait()  # the sender has gone
    peers(SENDER, "--port", str(port), "--size", "16", "--count", "2", "--fps", "20")
    got += [next(source) for _ in range(2)]
    source.close()
    assert [v.shape for v in got] == [(12, 12, 12)] * 3 + [(16, 16, 16)] * 2
    assert source.connections == 2


@needs_pyigtl
def test_igtl_latest_mode_and_a_quiet_sender(tmp_path, peers):
    port = _free_port()
    source = lfdvr.sources.igtl("127.0.0.1", port, timeout=3)  # "latest"
    peers(SENDER, "--port", str(port), "--size", "12", "--count", "15", "--fps", "30")
    volumes = []
    for volume in source:
        volumes.append(volume)
        time.sleep(0.2)
    assert 1 <= len(volumes) < 15 and source.dropped > 0
    assert source.end_reason == "timeout"


def _serve_once(payloads):
    """A one-connection OpenIGTLink server on loopback sending `payloads`; its port."""
    import threading

    server = socket.create_server(("127.0.0.1", 0))
    port = server.getsockname()[1]

    def run():
        conn, _ = server.accept()
        with conn:
            for p in payloads:
                conn.sendall(p)
            time.sleep(2)  # keep the connection while the client reads
        server.close()

    threading.Thread(target=run, daemon=True).start()
    return port


@needs_pyigtl
def test_an_igtl_image_that_fails_its_crc_is_an_error_not_a_picture():
    import pyigtl

    image = np.arange(4 * 5 * 6, dtype=np.uint8).reshape(4, 5, 6)
    good = bytearray(pyigtl.ImageMessage(image, device_name="US").pack())
    bad = bytearray(good)
    bad[-1] ^= 0x01  # one voxel bit flipped on the way
    port = _serve_once([bytes(good), bytes(bad)])
    source = lfdvr.sources.igtl("127.0.0.1", port, timeout=10, mode="lossless")
    np.testing.assert_array_equal(next(source).data, image)
    with pytest.raises(SourceError, match="fails its CRC-64 check"):
        next(source)
    source.close()
    unchecked = bytearray(bad)
    unchecked[50:58] = bytes(8)  # a sender that computes no CRC sends 0
    port = _serve_once([bytes(unchecked)])
    source = lfdvr.sources.igtl("127.0.0.1", port, timeout=10, mode="lossless")
    assert next(source).data.reshape(-1)[-1] == image.reshape(-1)[-1] ^ 1
    source.close()
