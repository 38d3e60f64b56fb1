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
    t0 = time.monotonic()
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
        assert "rank 1" in str(e) and "dtype" in str(e), str(e)
        assert time.monotonic() - t0 < 20
    else:
        raise AssertionError("no DistributedError")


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
