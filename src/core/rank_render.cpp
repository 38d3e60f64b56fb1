// One rank's part of a distributed render (docs/distributed.md): the bricks of
// a box of the global brick grid, classified from the rank's block of voxels,
// planned against the global grid and rendered by the ordinary brick pass, so
// that every sample sits where a single process puts it and belongs to the
// brick a single process gives it. The other bricks are marked empty.
#include <algorithm>
#include <limits>
#include <stdexcept>
#include <string>

#include "rank_render.h"
#include "voxel_types.h"

namespace lfdvr {

namespace {

const char* kAxis[3] = {"x", "y", "z"};

// Whether the block holds voxel range r.
bool holds(const LocalBlock& b, const VoxelRange& r) {
    for (int a = 0; a < 3; ++a)
        if (r.lo[a] < b.lo[a] || r.hi[a] >= b.lo[a] + b.dims[a]) return false;
    return true;
}

std::string range_text(const VoxelRange& r) {
    std::string s;
    for (int a = 0; a < 3; ++a)
        s += std::string(a ? ", " : "") + kAxis[a] + " " + std::to_string(r.lo[a]) + ".." + std::to_string(r.hi[a]);
    return s;
}

// The finite value range of voxels r of the block (the same numbers as brick_minmax).
template <typename T>
MinMax block_minmax(const T* data, const LocalBlock& b, const VoxelRange& r) {
    const float inf = std::numeric_limits<float>::infinity();
    MinMax m{inf, -inf};
    for (int z = r.lo[2]; z <= r.hi[2]; ++z)
        for (int y = r.lo[1]; y <= r.hi[1]; ++y) {
            const T* row = data + ((i64)(z - b.lo[2]) * b.dims[1] + (y - b.lo[1])) * b.dims[0];
            for (int x = r.lo[0]; x <= r.hi[0]; ++x) {
                const float v = load_voxel(row, x - b.lo[0]);
                if (not_finite(v)) continue;
                m.lo = std::min(m.lo, v);
                m.hi = std::max(m.hi, v);
            }
        }
    return m;
}

// Empty flags of the regions of `grid` (bricks or leaves): those in the region
// box [lo, hi) classified from the block, every other one empty.
std::vector<u8> classify(const VolumeRef& v, const LocalBlock& b, const TFParams& tf, const BrickGrid& grid,
                         const int lo[3], const int hi[3]) {
    std::vector<u8> empty(grid.count(), 1);
    const int nx = hi[0] - lo[0], ny = hi[1] - lo[1], nz = hi[2] - lo[2];
    if (nx <= 0 || ny <= 0 || nz <= 0) return empty;
    const i64 n = (i64)nx * ny * nz;
    with_voxels(v, [&](auto data) {
#pragma omp parallel for schedule(dynamic, 4)
        for (i64 k = 0; k < n; ++k) {
            const int id = grid.id(lo[0] + (int)(k % nx), lo[1] + (int)(k / nx % ny), lo[2] + (int)(k / nx / ny));
            const MinMax m = block_minmax(data, b, brick_voxels(v.grid, grid, id, 0));
            empty[id] = tf_range_empty(tf, m.lo, m.hi);
        }
        return 0;
    });
    return empty;
}

}  // namespace

namespace {

// The brick grid of v.grid, after checking the block and the box: the block
// must hold the box's voxels, the shared layer past its upper faces included.
BrickGrid checked_grid(const VolumeRef& v, const LocalBlock& b, int brick_size, const int box_lo[3],
                       const int box_hi[3]) {
    const GridParams& g = v.grid;
    const int n[3] = {g.nx, g.ny, g.nz};
    for (int a = 0; a < 3; ++a)
        if (b.lo[a] < 0 || b.dims[a] < 1 || b.lo[a] + b.dims[a] > n[a])
            throw std::invalid_argument(std::string("the block lies outside the volume along ") + kAxis[a]);
    const BrickGrid bg = make_brick_grid(g, brick_size);
    bool any = true;
    for (int a = 0; a < 3; ++a) {
        if (box_lo[a] < 0 || box_hi[a] > bg.nb[a] || box_lo[a] > box_hi[a])
            throw std::invalid_argument(std::string("the brick box lies outside the brick grid along ") + kAxis[a]);
        any = any && box_lo[a] < box_hi[a];
    }
    if (any) {
        VoxelRange need;
        for (int a = 0; a < 3; ++a) {
            need.lo[a] = box_lo[a] * brick_size;
            need.hi[a] = box_hi[a] == bg.nb[a] ? n[a] - 1 : box_hi[a] * brick_size;
        }
        if (!holds(b, need))
            throw std::invalid_argument("the block does not hold its bricks' voxels (" + range_text(need) +
                                        "): a box's block includes the first voxel layer past its upper faces");
    }
    return bg;
}

}  // namespace

std::vector<u8> rank_brick_empty(const VolumeRef& v, const LocalBlock& b, const TFParams& tf, int brick_size,
                                 const int box_lo[3], const int box_hi[3]) {
    const BrickGrid bg = checked_grid(v, b, brick_size, box_lo, box_hi);
    return classify(v, b, tf, bg, box_lo, box_hi);
}

PreparedBricks prepare_rank(const VolumeRef& v, const LocalBlock& b, const TFParams& tf, const CameraParams& cam,
                            int brick_size, int leaf_size, const int box_lo[3], const int box_hi[3]) {
    const GridParams& g = v.grid;
    PreparedBricks p;
    double t0 = now_seconds();
    const BrickGrid bg = checked_grid(v, b, brick_size, box_lo, box_hi);
    p.brick_empty = classify(v, b, tf, bg, box_lo, box_hi);
    // Leaves that tile the bricks are the box's leaves; other leaf sizes skip nothing (same image).
    if (leaf_size > 0 && brick_size % leaf_size == 0) {
        p.leaves = make_brick_grid(g, leaf_size);
        const int per = brick_size / leaf_size;
        int llo[3], lhi[3];
        for (int a = 0; a < 3; ++a) {
            llo[a] = std::min(box_lo[a] * per, p.leaves.nb[a]);
            lhi[a] = box_hi[a] == bg.nb[a] ? p.leaves.nb[a] : std::min(box_hi[a] * per, p.leaves.nb[a]);
        }
        p.leaf_empty = classify(v, b, tf, p.leaves, llo, lhi);
    }
    p.stats.t_ess = now_seconds() - t0;
    plan_prepared(p, g, bg, cam);
    return p;
}

void execute_rank(const RenderInputs& in, const PreparedBricks& prepared, float* image, RenderStats& st) {
    if (!in.block) throw std::invalid_argument("execute_rank needs the rank's block");
    const PoolLayout layout = pool_layout(in.volume.grid, prepared.plan, in.march.shading.enabled ? 1 : 0);
    for (const VoxelRange& r : layout.ranges)
        if (!holds(*in.block, r))
            throw std::invalid_argument("the block does not hold the voxels a brick reads (" + range_text(r) +
                                        "); shading reads one more voxel layer on every side (ghost layers)");
    execute_bricked(in, prepared, image, st);
}

std::vector<float> view_eyes(const GridParams& g, const CameraParams& cam) {
    std::vector<float> out;
    for (int j = 0; j < cam.nv; ++j)
        for (int i = 0; i < cam.nu; ++i) {
            V3 o, d;
            view_ray(cam, i, j, 0, 0, o, d);
            const V3 q0 = mul(o - g.origin, g.inv_spacing);  // as index_ray computes it
            out.push_back(q0.x), out.push_back(q0.y), out.push_back(q0.z);
        }
    return out;
}

std::vector<PixelRect> view_bounds(const Plan& p, int views) {
    std::vector<PixelRect> out(views, PixelRect{0, 0, 0, 0});
    for (size_t k = 0; k < p.buffers.size(); ++k) {
        const PixelRect& r = p.buffers[k].rect;
        if (r.x0 >= r.x1 || r.y0 >= r.y1) continue;
        PixelRect& o = out[p.buffer_view[k]];
        o = o.x0 >= o.x1
                ? r
                : PixelRect{std::min(o.x0, r.x0), std::min(o.y0, r.y0), std::max(o.x1, r.x1), std::max(o.y1, r.y1)};
    }
    return out;
}

}  // namespace lfdvr
