// Host-side types of the CPU core: the volume reference, empty-space
// information, the per-time-step render plan, and the CPU renderers.
#pragma once
#include <atomic>
#include <cstdint>
#include <string>
#include <vector>

#include "composite.h"
#include "octree.h"

namespace lfdvr {

enum class Dtype { U8, U16, I8, I16, F16, F32 };

struct VolumeRef {
    const void* data;
    Dtype dtype;
    GridParams grid;
};

// The most bricks (or leaves) one grid may have: ids are 32-bit.
constexpr i64 kMaxRegions = ((i64)1 << 31) - 1;

// Bricks of `size` cells: brick (i, j, k) owns q in [i*size, (i+1)*size) per axis, the last closed.
// make_brick_grid refuses (std::length_error) a grid of more than kMaxRegions.
struct BrickGrid {
    int size;
    int nb[3];
    int count() const { return nb[0] * nb[1] * nb[2]; }
    int id(int i, int j, int k) const { return (k * nb[1] + j) * nb[0] + i; }
    void coords(int id, int c[3]) const {
        c[0] = id % nb[0];
        c[1] = (id / nb[0]) % nb[1];
        c[2] = id / (nb[0] * nb[1]);
    }
};

BrickGrid make_brick_grid(const GridParams& g, int size);

// Voxel index range [lo, hi] (inclusive) per axis whose values the samples of a
// region [c0, c1) of cells read, widened by `apron` and clamped to the volume.
struct VoxelRange {
    int lo[3], hi[3];
};
VoxelRange brick_voxels(const GridParams& g, const BrickGrid& bg, int id, int apron);

// Where each brick of a plan's render order sits in its brick pool (the
// working set): its voxel range, apron included, and its first voxel
// (offset[n] is the pool's size).
struct PoolLayout {
    std::vector<VoxelRange> ranges;
    std::vector<i64> offset;
    i64 size() const { return offset.back(); }
};

struct MinMax {
    float lo, hi;  // over finite voxels; lo > hi when there are none
};

// ESS: min/max of every brick's voxels (NaN-ignoring), one pass over the volume.
std::vector<MinMax> brick_minmax(const VolumeRef& v, const BrickGrid& bg);
// The ranges of the bricks of `bg` from those of `leaves`, whose size divides bg.size.
std::vector<MinMax> merge_minmax(const BrickGrid& leaves, const std::vector<MinMax>& leaf_mm, const BrickGrid& bg);
// True when the TF's opacity is zero for every value in [lo, hi] (conservative).
bool tf_range_empty(const TFParams& tf, float lo, float hi);

// Octree ESS: a min/max pyramid over leaves, and its TF-dependent empty flags.
struct Octree {
    int leaf;
    int levels;
    int dims[LFDVR_MAX_LEVELS][3];
    i64 offset[LFDVR_MAX_LEVELS];
    std::vector<MinMax> minmax;
    std::vector<u8> empty;
};
Octree build_octree(const VolumeRef& v, int leaf);
void classify_octree(Octree& o, const TFParams& tf);
OctreeParams octree_params(const Octree& o);

// One (brick, view) pair of a plan: the brick's projection rectangle in the
// view and the sub-buffer it renders into.
struct PlanEntry {
    int view, brick, buffer;
    PixelRect rect;
};

// A sub-buffer of a plan as Python sees it: its view and rectangle.
struct PlanBuffer {
    int view;
    PixelRect rect;
};

// The render plan of one time step for one rig (the pipeline's steps 3-5, docs/architecture.md).
struct Plan {
    BrickGrid bricks;
    std::vector<int> render_order;           // non-empty brick ids, in render order
    std::vector<int> render_index;           // per brick id: position in render_order, or -1
    std::vector<PlanEntry> entries;          // grouped by view, each view front to back
    std::vector<i64> view_entry_offset;      // views + 1
    std::vector<SubBuffer> buffers;          // grouped by view, each view in compositing order
    std::vector<int> buffer_view;            // view of each buffer
    std::vector<i64> view_buffer_offset;     // views + 1
    i64 pool_floats = 0;
    double t_order = 0, t_lists = 0, t_minimise = 0;
};

// Steps 3-5: render order by distance from the rig centre, per-view
// front-to-back lists, sub-buffer minimisation.
Plan make_plan(const GridParams& g, const BrickGrid& bg, const std::vector<u8>& brick_empty, const CameraParams& cam);
// Fills buffer offsets and pool size from the buffer rectangles.
void assign_buffer_offsets(Plan& p);
// The entries of each brick of the render order (by render position), in
// plan order: the work of one brick pass, on the CPU and on the GPU.
std::vector<std::vector<i64>> entries_by_brick(const Plan& p);
PoolLayout pool_layout(const GridParams& g, const Plan& plan, int apron);

// An exact check of a plan, ray by ray: every non-empty brick a ray samples
// is in the view's list with a rectangle holding the pixel, the ray meets its
// sub-buffers in compositing order, and bricks sharing a sub-buffer in render
// order; and that every entry's rectangle lies in a sub-buffer of its view.
// Returns the number of violating pixels and entries; fills up to `max_report` messages.
i64 check_plan(const GridParams& g, const MarchParams& m, const CameraParams& cam, const Plan& p,
               const std::vector<u8>& brick_empty, int max_report, std::vector<std::string>& report);

struct RenderStats {
    double t_ess = 0, t_order = 0, t_lists = 0, t_minimise = 0, t_transfer = 0, t_render = 0, t_composite = 0;
    i64 samples = 0;
    i64 bricks = 0, nonempty_bricks = 0;
    i64 sub_buffers = 0, sub_buffer_bytes = 0, pool_bytes = 0;
    i64 octree_nodes = 0, empty_nodes = 0;
};

// How far a render has come, for a progress bar polled from another thread:
// `done` of `total` work units (image rows of the ray casters, bricks of the
// brick pass). Relaxed atomics, one update per unit: it costs the render nothing.
struct Progress {
    std::atomic<i64> done{0};
    std::atomic<i64> total{0};
};

// A box of the grid's voxels, [lo, lo + dims) per axis (x first): the part of
// the volume one rank of a distributed render holds (rank_render.cpp).
struct LocalBlock {
    int lo[3], dims[3];
};

struct RenderInputs {
    VolumeRef volume;
    TFParams tf;
    MarchParams march;
    CameraParams camera;
    Progress* progress = nullptr;  // optional
    // Non-null: volume.data holds only this block of volume.grid (the brick
    // renderer copies its pool from it); null: the whole grid.
    const LocalBlock* block = nullptr;
};

// The renderers; `image` holds nv * nu * H * W * 4 floats.
void render_naive(const RenderInputs& in, float* image, RenderStats& st);
void render_octree(const RenderInputs& in, int leaf, float* image, RenderStats& st);

// The brick renderer in the paper's two halves, so that a stream can plan
// step t + 1 (ESS, order, lists, minimisation) while step t renders, and so
// that the plan's memory can be checked before the render maps it.
// leaf_size > 0: skip the TF-empty leaves of that many cells inside bricks.
struct PreparedBricks {
    Plan plan;
    std::vector<u8> brick_empty;
    BrickGrid leaves{0, {0, 0, 0}};  // leaf grid of the in-brick skipping (size 0: none)
    std::vector<u8> leaf_empty;
    int groups[3] = {0, 0, 0};       // 2 x 2 x 2 groups of leaves per axis
    std::vector<u8> group_empty;
    RenderStats stats;  // the planning stages' timings and counts
    GridParams grid;
    CameraParams camera;
};
PreparedBricks prepare_bricked(const VolumeRef& v, const TFParams& tf, const CameraParams& cam, int brick_size,
                               int leaf_size);
void execute_bricked(const RenderInputs& in, const PreparedBricks& prepared, float* image, RenderStats& st);
// Steps 3-5 for bricks (and leaves) already classified in p.brick_empty
// (p.leaves, p.leaf_empty): the tail of prepare_bricked, and a rank's planning.
void plan_prepared(PreparedBricks& p, const GridParams& g, const BrickGrid& bg, const CameraParams& cam);

double now_seconds();

}  // namespace lfdvr
