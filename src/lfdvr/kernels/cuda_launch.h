// Launch records of the CUDA backend: what the host (lfdvr/backends/cuda_memory.py)
// packs into device buffers for the kernels of cuda_entry.cu. Every struct is
// laid out from 4- and 8-byte fields with explicit padding, so a numpy
// structured dtype with the same field list reproduces it byte for byte
// (tests/test_cuda_host.py checks the offsets against the C++ compiler).
#pragma once
#include "composite.h"
#include "pixel.h"

namespace lfdvr {

// Everything per render that is not an array: 4-byte fields only.
struct LaunchParams {
    CameraParams cam;
    GridParams grid;
    MarchParams march;
    int tf_n;
    float tf_lo, tf_inv_range;
};

// One non-empty brick, by render position: its voxel block in the pool (or
// the texture atlas) and its coordinates in the brick grid.
struct BrickLaunch {
    i64 pool_offset;         // first voxel of the block in the software pool
    int x0, y0, z0;          // voxel origin of the block (apron included)
    int sx, sy, sz;          // block size in voxels (strides sx, sx * sy)
    int bx, by, bz;          // brick coordinates
    int ax, ay, az;          // origin of the block in the texture atlas
    int size;                // brick size in cells
    int nbx, nby, nbz;       // bricks per axis
    int pad0, pad1;
};

// One (brick, view) work rectangle, in render order of its brick; the work
// items of the brick-major kernel are the pixels of these rectangles.
struct EntryLaunch {
    int render_pos;  // position of its brick in the render order
    int view;
    int buffer;  // sub-buffer index (into the SubBuffer array)
    int x0, y0, x1, y1;
    int pad;
};

}  // namespace lfdvr
