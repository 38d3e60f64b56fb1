// The working set of a bricked render: every non-empty brick with its
// apron, copied into one pool in render order. The CPU renders from it and
// the CUDA backend uploads it (_core.pack_pool): one layout, one packer.
#pragma once
#include <cstring>
#include <vector>

#include "buffers.h"
#include "core.h"

namespace lfdvr {

// Voxels of the largest block of a layout.
inline i64 largest_block(const PoolLayout& layout) {
    i64 m = 0;
    for (size_t k = 0; k + 1 < layout.offset.size(); ++k) m = std::max(m, layout.offset[k + 1] - layout.offset[k]);
    return m;
}

// The voxel block of brick k of the layout inside the pool at `pool`.
template <typename T>
VoxelBlock<T> pool_block(const PoolLayout& layout, size_t k, const T* pool) {
    const VoxelRange& r = layout.ranges[k];
    const i64 sx = r.hi[0] - r.lo[0] + 1, sy = r.hi[1] - r.lo[1] + 1;
    return VoxelBlock<T>{pool + layout.offset[k], r.lo[0], r.lo[1], r.lo[2], sx, sx * sy};
}

// Copies every brick of the layout from the volume into dst (layout.size() voxels).
template <typename T>
void fill_pool(const T* data, const GridParams& g, const PoolLayout& layout, T* dst) {
    const i64 n = (i64)layout.ranges.size();
#pragma omp parallel for schedule(dynamic, 1)
    for (i64 k = 0; k < n; ++k) {
        const VoxelRange& r = layout.ranges[k];
        const int sx = r.hi[0] - r.lo[0] + 1, sy = r.hi[1] - r.lo[1] + 1;
        T* out = dst + layout.offset[k];
        for (int z = r.lo[2]; z <= r.hi[2]; ++z)
            for (int y = r.lo[1]; y <= r.hi[1]; ++y) {
                const T* src = data + ((i64)z * g.ny + y) * g.nx + r.lo[0];
                std::memcpy(out + ((i64)(z - r.lo[2]) * sy + (y - r.lo[1])) * sx, src, sizeof(T) * sx);
            }
    }
}

// Voxels of zeros before and after the CPU's pool: the shaded packets read
// a cell's rows from x - 1 to x + 2 in one load, which can reach one voxel
// past a block's first or last row (values they do not use).
constexpr i64 kPoolPad = 16;

// The CPU's pool: taken from (and given back to) the buffer cache.
template <typename T>
struct BrickPool {
    PoolLayout layout;
    BigBuffer<T> voxels;  // kPoolPad, the layout's voxels, kPoolPad
    std::vector<VoxelBlock<T>> blocks;  // by render position
    i64 bytes() const { return layout.size() * (i64)sizeof(T); }
    T* data() const { return voxels.get() + kPoolPad; }
};

// The pool's buffer for its layout, its pads zeroed (every voxel is copied in).
template <typename T>
void take_pool(BrickPool<T>& pool) {
    const i64 n = pool.layout.size();
    pool.voxels = BufferCache<T>::shared(BufferUse::pool).take(n + 2 * kPoolPad, false);
    std::memset(pool.voxels.get(), 0, sizeof(T) * kPoolPad);
    std::memset(pool.voxels.get() + kPoolPad + n, 0, sizeof(T) * kPoolPad);
}

template <typename T>
BrickPool<T> make_pool(const T* data, const GridParams& g, const Plan& plan, int apron) {
    BrickPool<T> pool;
    pool.layout = pool_layout(g, plan, apron);
    take_pool(pool);
    fill_pool(data, g, pool.layout, pool.data());
    for (size_t k = 0; k < pool.layout.ranges.size(); ++k)
        pool.blocks.push_back(pool_block(pool.layout, k, pool.data()));
    return pool;
}

// The same pool copied from a block of the grid (a rank's part of the volume),
// which must hold every brick's voxel range, apron included (rank_render.cpp checks).
template <typename T>
BrickPool<T> make_pool(const T* block, const LocalBlock& b, const GridParams& g, const Plan& plan, int apron) {
    BrickPool<T> pool;
    pool.layout = pool_layout(g, plan, apron);
    take_pool(pool);
    T* dst = pool.data();
    const i64 n = (i64)pool.layout.ranges.size();
#pragma omp parallel for schedule(dynamic, 1)
    for (i64 k = 0; k < n; ++k) {
        const VoxelRange& r = pool.layout.ranges[k];
        const int sx = r.hi[0] - r.lo[0] + 1, sy = r.hi[1] - r.lo[1] + 1;
        T* out = dst + pool.layout.offset[k];
        for (int z = r.lo[2]; z <= r.hi[2]; ++z)
            for (int y = r.lo[1]; y <= r.hi[1]; ++y) {
                const T* src =
                    block + ((i64)(z - b.lo[2]) * b.dims[1] + (y - b.lo[1])) * b.dims[0] + (r.lo[0] - b.lo[0]);
                std::memcpy(out + ((i64)(z - r.lo[2]) * sy + (y - r.lo[1])) * sx, src, sizeof(T) * sx);
            }
    }
    for (size_t k = 0; k < pool.layout.ranges.size(); ++k) pool.blocks.push_back(pool_block(pool.layout, k, dst));
    return pool;
}

template <typename T>
void recycle(BrickPool<T>& pool) {
    BufferCache<T>::shared(BufferUse::pool).give(std::move(pool.voxels), pool.layout.size() + 2 * kPoolPad);
}

}  // namespace lfdvr
