"""lfdvr's compiled core: the CPU backend over the shared kernel headers"""

from collections.abc import Sequence
from typing import Annotated

import numpy
from numpy.typing import NDArray


class VolumeArgs:
    """A volume's voxels (kept alive) with spacing and origin (x, y, z)."""

    def __init__(self, data: Annotated[NDArray, dict(order='C', device='cpu', writable=False)], spacing: Sequence[float], origin: Sequence[float]) -> None: ...

    @property
    def spacing(self) -> list[float]: ...

    @property
    def origin(self) -> list[float]: ...

class TFArgs:
    """A transfer function's (N, 4) float32 table over [lo, hi]."""

    def __init__(self, table: Annotated[NDArray[numpy.float32], dict(order='C', device='cpu', writable=False)], lo: float, hi: float) -> None: ...

    @property
    def lo(self) -> float: ...

    @property
    def hi(self) -> float: ...

class CameraParams:
    """kernels/shared.h CameraParams: the rig in its own frame."""

    def __init__(self) -> None: ...

    @property
    def center(self) -> list[float]: ...

    @center.setter
    def center(self, arg: Sequence[float], /) -> None: ...

    @property
    def forward(self) -> list[float]: ...

    @forward.setter
    def forward(self, arg: Sequence[float], /) -> None: ...

    @property
    def right(self) -> list[float]: ...

    @right.setter
    def right(self, arg: Sequence[float], /) -> None: ...

    @property
    def up(self) -> list[float]: ...

    @up.setter
    def up(self, arg: Sequence[float], /) -> None: ...

    @property
    def focus(self) -> float: ...

    @focus.setter
    def focus(self, arg: float, /) -> None: ...

    @property
    def half_w(self) -> float: ...

    @half_w.setter
    def half_w(self, arg: float, /) -> None: ...

    @property
    def half_h(self) -> float: ...

    @half_h.setter
    def half_h(self, arg: float, /) -> None: ...

    @property
    def bx(self) -> float: ...

    @bx.setter
    def bx(self, arg: float, /) -> None: ...

    @property
    def by(self) -> float: ...

    @by.setter
    def by(self, arg: float, /) -> None: ...

    @property
    def nu(self) -> int: ...

    @nu.setter
    def nu(self, arg: int, /) -> None: ...

    @property
    def nv(self) -> int: ...

    @nv.setter
    def nv(self, arg: int, /) -> None: ...

    @property
    def width(self) -> int: ...

    @width.setter
    def width(self, arg: int, /) -> None: ...

    @property
    def height(self) -> int: ...

    @height.setter
    def height(self, arg: int, /) -> None: ...

class MarchParams:
    """kernels/shared.h MarchParams: sampling, ERT and shading."""

    def __init__(self) -> None: ...

    @property
    def step(self) -> float: ...

    @step.setter
    def step(self, arg: float, /) -> None: ...

    @property
    def opacity_exponent(self) -> float: ...

    @opacity_exponent.setter
    def opacity_exponent(self, arg: float, /) -> None: ...

    @property
    def ert(self) -> float: ...

    @ert.setter
    def ert(self, arg: float, /) -> None: ...

    @property
    def jitter(self) -> bool: ...

    @jitter.setter
    def jitter(self, arg: bool, /) -> None: ...

    @property
    def shading(self) -> bool: ...

    @shading.setter
    def shading(self, arg: bool, /) -> None: ...

    @property
    def ka(self) -> float: ...

    @ka.setter
    def ka(self, arg: float, /) -> None: ...

    @property
    def kd(self) -> float: ...

    @kd.setter
    def kd(self, arg: float, /) -> None: ...

    @property
    def ks(self) -> float: ...

    @ks.setter
    def ks(self, arg: float, /) -> None: ...

    @property
    def shininess(self) -> float: ...

    @shininess.setter
    def shininess(self, arg: float, /) -> None: ...

def render(method: str, volume: VolumeArgs, tf: TFArgs, camera: CameraParams, march: MarchParams, octree_leaf: int, prepared: PreparedBricks | None = None, progress: Progress | None = None) -> tuple: ...

class Progress:
    """
    How far a render has come: done of total work units, read from any thread.
    """

    def __init__(self) -> None: ...

    @property
    def done(self) -> int: ...

    @property
    def total(self) -> int: ...

class PreparedBricks:
    """
    The plan of one time step for the brick renderer (ESS, order, lists, sub-buffers).
    """

    @property
    def stats(self) -> dict: ...

    @property
    def brick_grid(self) -> tuple: ...

    def to_dict(self) -> dict: ...

    def launch_arrays(self, apron: int) -> dict:
        """
        The brick pass's launch records for the CUDA backend (cuda_launch.h), as bytes.
        """

def prepare(volume: VolumeArgs, tf: TFArgs, camera: CameraParams, brick_size: int, leaf_size: int = 0) -> PreparedBricks: ...

def pack_pool(volume: VolumeArgs, prepared: PreparedBricks, apron: int) -> NDArray[numpy.uint8]:
    """
    The brick pool of a prepared plan (every non-empty brick with its apron, in render order), as bytes: the CPU's working set, for the CUDA backend to upload.
    """

def launch_params(volume: VolumeArgs, tf: TFArgs, camera: CameraParams, march: MarchParams) -> NDArray[numpy.uint8]:
    """kernels/cuda_launch.h LaunchParams of a render, as bytes."""

def record_layouts() -> dict:
    """
    Every launch record's size and fields (name, numpy format, offset, shape, C++ member) as this compiler lays them out.
    """

def plan(volume: VolumeArgs, tf: TFArgs, camera: CameraParams, brick_size: int, leaf_size: int = 0) -> dict: ...

def check_plan(shape_xyz: Sequence[int], spacing: Sequence[float], origin: Sequence[float], camera: CameraParams, march: MarchParams, brick_size: int, render_order: Annotated[NDArray[numpy.int32], dict(order='C', device='cpu', writable=False)], entries: Annotated[NDArray[numpy.uint8], dict(order='C', device='cpu', writable=False)], buffers: Annotated[NDArray[numpy.uint8], dict(order='C', device='cpu', writable=False)], brick_empty: Annotated[NDArray[numpy.uint8], dict(order='C', device='cpu', writable=False)], max_report: int = 10) -> tuple: ...

def octree(volume: VolumeArgs, tf: TFArgs, leaf: int) -> dict:
    """
    The octree baseline's empty flags per node, level after level (level 0 = leaves), and its OctreeParams record.
    """

def max_threads() -> int: ...

def set_threads(n: int) -> None: ...

def simd_isa() -> str:
    """
    The instruction set of the CPU renderers' SIMD paths: 'avx512', 'avx2' or 'none' (scalar).
    """

def simd_isas() -> list[str]:
    """The instruction sets this CPU can run, 'none' (scalar) first."""

def set_simd(isa: str) -> None:
    """
    Choose the SIMD instruction set: one of simd_isas() or 'auto' (the best); the images are bitwise the same with every choice. A render in progress keeps the set it started with.
    """

def render_rank(block: VolumeArgs, block_lo: Sequence[int], shape_xyz: Sequence[int], tf: TFArgs, camera: CameraParams, march: MarchParams, brick_size: int, leaf_size: int, box_lo: Sequence[int], box_hi: Sequence[int]) -> tuple:
    """
    One rank's bricks (box [box_lo, box_hi) of the global brick grid, x first) rendered from its block of voxels (at voxel block_lo of a volume of shape_xyz, with the whole volume's spacing and origin): per view the composite of its sub-buffers, the stats, and per view the pixel bounds (x0, y0, x1, y1) of its sub-buffers.
    """

def view_eyes(shape_xyz: Sequence[int], spacing: Sequence[float], origin: Sequence[float], camera: CameraParams) -> NDArray[numpy.float32]:
    """
    Every view's camera position in index space (views x 3, float32, as the kernels compute it).
    """

def rank_brick_empty(block: VolumeArgs, block_lo: Sequence[int], shape_xyz: Sequence[int], tf: TFArgs, brick_size: int, box_lo: Sequence[int], box_hi: Sequence[int]) -> NDArray[numpy.uint8]:
    """
    The empty flag of every brick of the global grid (brick id order), those of box [box_lo, box_hi) classified from the block, every other one 1.
    """
