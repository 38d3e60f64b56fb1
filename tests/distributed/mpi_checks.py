"""The distributed checks, run by every rank under mpirun (test_mpi.py starts them):
`mpirun -n N python tests/distributed/mpi_checks.py CASE`. Rank 0 prints "OK CASE" when
the case holds; any failed assertion raises (and fails the run)."""

import sys
import time

import numpy as np
import scene
from mpi4py import MPI

import lfdvr
from lfdvr import distributed

TOL = 1e-5
comm = MPI.COMM_WORLD
rank, size = comm.Get_rank(), comm.Get_size()


def reference(cam, shading):
    return lfdvr.render(
        scene.volume(), cam, scene.tf(), brick_size=scene.BRICK, shading=shading
    ).images


def check_equal(lf, cam, shading, what):
    if rank != 0:
        assert lf is None
        return
    ref = reference(cam, shading)
    err = float(np.abs(lf.images - ref).max())
    assert err <= TOL, f"{what}: max error {err}"
    assert len(lf.stats["ranks"]) == size
    assert lf.stats["tiles_skipped"] > 0 and lf.stats["bytes_sent"] > 0


def case_sort_last():
    vol = scene.volume()
    for r, cam in enumerate(scene.rigs()):
        for shading in (None, True):
            lf = distributed.render(
                cam, scene.tf(), volume=vol, brick_size=scene.BRICK, shading=shading, tile=16
            )
            check_equal(lf, cam, shading, f"rig {r} shading {shading}")


def slabs(n, parts, brick):
    """Cells [0, n) cut into `parts` uneven runs on brick planes; the first is one brick."""
    planes = [0, brick] + [
        brick + (n - brick) * k // (parts - 1) // brick * brick for k in range(1, parts - 1)
    ]
    return [(planes[k], planes[k + 1] if k + 1 < parts else n) for k in range(parts)]


def my_block(vol, cells, ghost):
    """This rank's block as a simulation holds it: owned cells, the layer past them, ghosts."""
    rng = [(max(c0 - ghost, 0), min(c1 + 1 + ghost, n)) for (c0, c1), n in zip(cells, vol.dims)]
    (x0, x1), (y0, y1), (z0, z1) = rng
    return np.array(vol.data[z0:z1, y0:y1, x0:x1]), (x0, y0, z0)


def case_insitu():
    # Slabs along x: rank 0 owns the first brick layer, which is TF-empty.
    vol = scene.volume()
    grid = distributed.GlobalGrid.of(vol)
    xs = slabs(vol.dims[0] - 1, size, scene.BRICK)
    cells = (xs[rank], (0, vol.dims[1] - 1), (0, vol.dims[2] - 1))
    cam = scene.rigs()[0]
    for shading in (None, True):
        block, lo = my_block(vol, cells, 1 if shading else 0)
        got = []
        adapter = distributed.InSitu(
            cam,
            scene.tf(),
            grid,
            output=lambda s, lf, got=got: got.append(s),
            brick_size=scene.BRICK,
            shading=shading,
        )
        lf = adapter.execute(7, block, lo, cells)
        check_equal(lf, cam, shading, f"in situ shading {shading}")
        if rank == 0:
            assert got == [7]
            assert lf.stats["ranks"][0]["nonempty_bricks"] == 0


def case_stream():
    steps = 5
    cam = lfdvr.LightFieldCamera(
        center=(19.0, 22.0, 80.0),
        look_at=(19.0, 24.0, 19.0),
        views=(2, 2),
        view_size=(24, 20),
        baseline=(14.0, 10.0),
        fov_y=50.0,
    )

    def source(step):
        return lfdvr.Volume(scene.volume().data * (0.8 + 0.05 * step), spacing=(1.0, 1.2, 0.9))

    for groups in sorted({1, size}):
        seen = []
        for step, lf in distributed.render_stream(
            source, steps, cam, scene.tf(), groups=groups, brick_size=scene.BRICK
        ):
            assert rank == 0
            ref = lfdvr.render(source(step), cam, scene.tf(), brick_size=scene.BRICK).images
            assert float(np.abs(lf.images - ref).max()) <= TOL, (groups, step)
            seen.append(step)
        if rank == 0:
            assert seen == list(range(steps)), seen


def case_error():
    cam = scene.rigs()[0]
    vol = scene.volume()
    grid = distributed.GlobalGrid.of(vol)
    xs = slabs(vol.dims[0] - 1, size, scene.BRICK)
    cells = (xs[rank], (0, vol.dims[1] - 1), (0, vol.dims[2] - 1))
    block, lo = my_block(vol, cells, 0)
    if rank == 1:
        block = block.astype(np.uint8)  # the wrong dtype: this rank raises in its render
    try:
        distributed.render(
            cam,
            scene.tf(),
            block=block,
            block_lo=lo,
            cells=cells,
            grid=grid,
            brick_size=scene.BRICK,
            timeout=20,
        )
    except distributed.DistributedError as e:
        # The failing rank's own error, not the agreement's timeout.
        assert "rank 1" in str(e) and "dtype" in str(e), str(e)
    else:
        raise AssertionError("no DistributedError")


def expect_disagreement(call, *fields):
    """`call()` must raise the agreement's DistributedError on this rank (not its
    timeout's), naming exactly `fields` as differing and rank 1 as the odd one out."""
    try:
        call()
    except distributed.DistributedError as e:
        message = str(e)
    else:
        raise AssertionError(f"rank {rank}: no DistributedError for differing {fields}")
    head = message.split("):")[0]
    named = head.split("(", 1)[1].rsplit(" differ", 1)[0].split(", ")
    assert named == list(fields), message
    same = "rank 0:" if size == 2 else f"ranks 0,2{'-' + str(size - 1) if size > 3 else ''}:"
    assert "rank 1:" in message and same in message, message


def case_agreement():
    # Rank 1 differs from the others in one input at a time: every rank raises the same
    # error naming what differs; a matching call after it still renders.
    vol, cam, tf = scene.volume(), scene.rigs()[0], scene.tf()
    odd = rank == 1
    other_tf = lfdvr.TransferFunction.preset("fire", (0.3, 0.9)) if odd else tf
    expect_disagreement(
        lambda: distributed.render(cam, other_tf, volume=vol, brick_size=scene.BRICK),
        "tf range",
    )
    data = vol.data.copy()
    if odd:
        data[20, 18, 30] += 0.01  # one voxel
    one_voxel = lfdvr.Volume(data, spacing=vol.spacing, origin=vol.origin)
    expect_disagreement(
        lambda: distributed.render(cam, tf, volume=one_voxel, brick_size=scene.BRICK), "data"
    )
    rig = cam.replace(view_size=(40, 30)) if odd else cam
    expect_disagreement(
        lambda: distributed.render(rig, tf, volume=vol, brick_size=scene.BRICK),
        "view size",
        "camera",
    )
    # Time-parallel streams: the steps (and groups) are agreed before the groups split.
    steps = 3 if odd else 2
    expect_disagreement(
        lambda: list(
            distributed.render_stream(
                lambda s: vol, steps, cam, tf, groups=size, brick_size=scene.BRICK
            )
        ),
        "steps",
    )
    # In situ: one rank at another step.
    grid = distributed.GlobalGrid.of(vol)
    xs = slabs(vol.dims[0] - 1, size, scene.BRICK)
    cells = (xs[rank], (0, vol.dims[1] - 1), (0, vol.dims[2] - 1))
    block, lo = my_block(vol, cells, 0)
    adapter = distributed.InSitu(cam, tf, grid, brick_size=scene.BRICK)
    expect_disagreement(lambda: adapter.execute(4 if odd else 3, block, lo, cells), "step")
    check_equal(adapter.execute(3, block, lo, cells), cam, None, "in situ after a mismatch")


def case_stall():
    # Rank 1 never reaches the render's agreement: the others abort the job after the timeout.
    vol = scene.volume()
    if rank == 1:
        time.sleep(120)
    distributed.render(scene.rigs()[0], scene.tf(), volume=vol, brick_size=scene.BRICK, timeout=3)


if __name__ == "__main__":
    name = sys.argv[1]
    globals()["case_" + name]()
    comm.Barrier()
    if rank == 0:
        print("OK", name, flush=True)
