// Empty-space information: per-brick and per-octree-node value ranges, and
// their classification against the transfer function (no voxel rescans).
#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>
#include <type_traits>

#include "voxel_types.h"

namespace lfdvr {

double now_seconds() {
    using namespace std::chrono;
    return duration<double>(steady_clock::now().time_since_epoch()).count();
}

static int cells_to_regions(int voxels, int size) {
    if (size < 1) throw std::invalid_argument("brick and leaf sizes must be at least 1");
    return (int)std::max<i64>(1, ((i64)voxels - 1 + size - 1) / size);  // 64-bit: no wrap near 2^31
}

BrickGrid make_brick_grid(const GridParams& g, int size) {
    BrickGrid bg;
    bg.size = size;
    bg.nb[0] = cells_to_regions(g.nx, size);
    bg.nb[1] = cells_to_regions(g.ny, size);
    bg.nb[2] = cells_to_regions(g.nz, size);
    // Brick and leaf ids are 32-bit: a grid of more regions would wrap (and
    // its ESS arrays alone would take tens of GB).
    const i64 count = (i64)bg.nb[0] * bg.nb[1] * bg.nb[2];
    if (count > kMaxRegions)
        throw std::length_error("a grid of " + std::to_string(count) + " regions of " + std::to_string(size) +
                                " cells exceeds the " + std::to_string(kMaxRegions) +
                                " a render can index; use a larger brick size");
    return bg;
}

VoxelRange brick_voxels(const GridParams& g, const BrickGrid& bg, int id, int apron) {
    int c[3];
    bg.coords(id, c);
    const int n[3] = {g.nx, g.ny, g.nz};
    VoxelRange r;
    for (int a = 0; a < 3; ++a) {
        int lo = c[a] * bg.size;
        int hi = c[a] == bg.nb[a] - 1 ? n[a] - 1 : (c[a] + 1) * bg.size;
        r.lo[a] = std::max(lo - apron, 0);
        r.hi[a] = std::min(hi + apron, n[a] - 1);
    }
    return r;
}

// lo[i] = min(lo[i], row[i]) and hi[i] = max(hi[i], row[i]) over the finite
// voxels of a row: the inner loop of the range scan, vectorised by the
// compiler, once per instruction set (float32, the common case, gets AVX-512
// and AVX2 clones picked at load time; it is memory-speed only that wide).
template <typename T>
static void fold_row(const T* __restrict row, int n, float* __restrict lo, float* __restrict hi) {
    for (int i = 0; i < n; ++i) {
        const float v = load_voxel(row, i);
        const bool finite = !not_finite(v);  // NaN and +-Inf are left out
        lo[i] = finite && v < lo[i] ? v : lo[i];
        hi[i] = finite && v > hi[i] ? v : hi[i];
    }
}

#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__)
__attribute__((target_clones("avx512f", "avx2", "default")))
#endif
static void fold_row_f32(const float* __restrict row, int n, float* __restrict lo, float* __restrict hi) {
    fold_row(row, n, lo, hi);
}

// The finite value range of every brick in the row of bricks (., by, bz):
// first per voxel column x over the row's (y, z) rows, which vectorises
// (contiguous loads, elementwise min/max), then per brick over its columns.
// Bricks share their boundary voxels, as brick_voxels() gives them.
template <typename T>
static void row_minmax(const T* data, const GridParams& g, const BrickGrid& bg, int by, int bz, MinMax* out,
                       std::vector<float>& lo, std::vector<float>& hi) {
    const VoxelRange r = brick_voxels(g, bg, bg.id(0, by, bz), 0);
    const float inf = std::numeric_limits<float>::infinity();
    lo.assign(g.nx, inf);
    hi.assign(g.nx, -inf);
    float* l = lo.data();
    float* h = hi.data();
    for (int k = r.lo[2]; k <= r.hi[2]; ++k)
        for (int j = r.lo[1]; j <= r.hi[1]; ++j) {
            const T* row = data + ((i64)k * g.ny + j) * g.nx;
            if constexpr (std::is_same_v<T, float>) fold_row_f32(row, g.nx, l, h);
            else fold_row(row, g.nx, l, h);
        }
    for (int bx = 0; bx < bg.nb[0]; ++bx) {
        const VoxelRange b = brick_voxels(g, bg, bg.id(bx, by, bz), 0);
        MinMax m{inf, -inf};
        for (int i = b.lo[0]; i <= b.hi[0]; ++i) {
            m.lo = std::min(m.lo, l[i]);
            m.hi = std::max(m.hi, h[i]);
        }
        out[bx] = m;
    }
}

std::vector<MinMax> brick_minmax(const VolumeRef& v, const BrickGrid& bg) {
    std::vector<MinMax> out(bg.count());
    with_voxels(v, [&](auto data) {
        const int rows = bg.nb[1] * bg.nb[2];
#pragma omp parallel
        {
            std::vector<float> lo, hi;  // per thread: one value per voxel column
#pragma omp for schedule(dynamic, 1)
            for (int row = 0; row < rows; ++row)
                row_minmax(data, v.grid, bg, row % bg.nb[1], row / bg.nb[1],
                           &out[bg.id(0, row % bg.nb[1], row / bg.nb[1])], lo, hi);
        }
        return 0;
    });
    return out;
}

std::vector<MinMax> merge_minmax(const BrickGrid& leaves, const std::vector<MinMax>& leaf_mm, const BrickGrid& bg) {
    // A brick's voxel range [i B, (i + 1) B] is the union of its leaves' [j L, (j + 1) L].
    const int per = bg.size / leaves.size;
    std::vector<MinMax> out(bg.count(),
                            MinMax{std::numeric_limits<float>::infinity(), -std::numeric_limits<float>::infinity()});
    for (int z = 0; z < leaves.nb[2]; ++z)
        for (int y = 0; y < leaves.nb[1]; ++y)
            for (int x = 0; x < leaves.nb[0]; ++x) {
                const MinMax& m = leaf_mm[leaves.id(x, y, z)];
                MinMax& b = out[bg.id(std::min(x / per, bg.nb[0] - 1), std::min(y / per, bg.nb[1] - 1),
                                      std::min(z / per, bg.nb[2] - 1))];
                b.lo = std::min(b.lo, m.lo);
                b.hi = std::max(b.hi, m.hi);
            }
    return out;
}

bool tf_range_empty(const TFParams& tf, float lo, float hi) {
    if (!(lo <= hi)) return true;  // no finite voxel: every sample is transparent
    float u0 = clampf((lo - tf.lo) * tf.inv_range, 0.0f, 1.0f);
    float u1 = clampf((hi - tf.lo) * tf.inv_range, 0.0f, 1.0f);
    // One entry of slack either way covers the rounding of sampled values.
    int i0 = std::max((int)std::floor(u0 * (tf.n - 1)) - 1, 0);
    int i1 = std::min((int)std::floor(u1 * (tf.n - 1)) + 2, tf.n - 1);
    for (int i = i0; i <= i1; ++i)
        if (tf.table[4 * i + 3] > 0.0f) return false;
    return true;
}

Octree build_octree(const VolumeRef& v, int leaf) {
    Octree o;
    o.leaf = leaf;
    BrickGrid leaves = make_brick_grid(v.grid, leaf);
    int d[3] = {leaves.nb[0], leaves.nb[1], leaves.nb[2]};
    i64 total = 0;
    o.levels = 0;
    while (true) {
        if (o.levels >= LFDVR_MAX_LEVELS) throw std::runtime_error("octree too deep");
        for (int a = 0; a < 3; ++a) o.dims[o.levels][a] = d[a];
        o.offset[o.levels] = total;
        total += (i64)d[0] * d[1] * d[2];
        ++o.levels;
        if (d[0] == 1 && d[1] == 1 && d[2] == 1) break;
        for (int a = 0; a < 3; ++a) d[a] = (d[a] + 1) / 2;
    }
    o.minmax.resize(total);
    std::vector<MinMax> leaf_mm = brick_minmax(v, leaves);
    std::copy(leaf_mm.begin(), leaf_mm.end(), o.minmax.begin());
    for (int l = 1; l < o.levels; ++l) {
        const int* cd = o.dims[l - 1];
        const int* pd = o.dims[l];
        for (int z = 0; z < pd[2]; ++z)
            for (int y = 0; y < pd[1]; ++y)
                for (int x = 0; x < pd[0]; ++x) {
                    MinMax m{std::numeric_limits<float>::infinity(), -std::numeric_limits<float>::infinity()};
                    for (int c = 0; c < 8; ++c) {
                        int cx = 2 * x + (c & 1), cy = 2 * y + ((c >> 1) & 1), cz = 2 * z + (c >> 2);
                        if (cx >= cd[0] || cy >= cd[1] || cz >= cd[2]) continue;
                        const MinMax& cm = o.minmax[o.offset[l - 1] + ((i64)cz * cd[1] + cy) * cd[0] + cx];
                        m.lo = std::min(m.lo, cm.lo);
                        m.hi = std::max(m.hi, cm.hi);
                    }
                    o.minmax[o.offset[l] + ((i64)z * pd[1] + y) * pd[0] + x] = m;
                }
    }
    return o;
}

void classify_octree(Octree& o, const TFParams& tf) {
    o.empty.resize(o.minmax.size());
    for (size_t i = 0; i < o.minmax.size(); ++i) o.empty[i] = tf_range_empty(tf, o.minmax[i].lo, o.minmax[i].hi);
}

OctreeParams octree_params(const Octree& o) {
    OctreeParams p;
    p.empty = o.empty.data();
    p.leaf = o.leaf;
    p.levels = o.levels;
    for (int l = 0; l < o.levels; ++l) {
        for (int a = 0; a < 3; ++a) p.dims[l][a] = o.dims[l][a];
        p.offset[l] = o.offset[l];
    }
    return p;
}

}  // namespace lfdvr
