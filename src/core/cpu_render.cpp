// The CPU backend: OpenMP loops around the device-agnostic kernels.
#include <omp.h>

#include <algorithm>
#include <cstring>
#include <memory>
#include <mutex>
#include <stdexcept>

#include "big_buffer.h"
#include "dispatch.h"
#include "simd_run.h"

namespace lfdvr {

namespace {

const V3 kZero = {0.0f, 0.0f, 0.0f};

V3 domain_hi(const GridParams& g) { return v3((float)(g.nx - 1), (float)(g.ny - 1), (float)(g.nz - 1)); }

void store(float* image, const CameraParams& c, int view, int x, int y, const Rgba& acc) {
    float* o = image + 4 * (((i64)view * c.height + y) * c.width + x);
    o[0] = acc.r, o[1] = acc.g, o[2] = acc.b, o[3] = acc.a;
}

// Rows of all views are the work items of the ray casters.
template <class PerPixel>
i64 for_each_pixel(const CameraParams& c, PerPixel&& per_pixel) {
    const i64 rows = (i64)c.nu * c.nv * c.height;
    i64 samples = 0;
#pragma omp parallel for schedule(dynamic, 1) reduction(+ : samples)
    for (i64 row = 0; row < rows; ++row) {
        int view = (int)(row / c.height), y = (int)(row % c.height);
        for (int x = 0; x < c.width; ++x) samples += per_pixel(view, x, y);
    }
    return samples;
}

i64 voxel_count(const GridParams& g) { return (i64)g.nx * g.ny * g.nz; }

template <typename T>
i64 naive(const T* data, const RenderInputs& in, float* image) {
    const GridParams& g = in.volume.grid;
    const CameraParams& c = in.camera;
    VoxelBlock<T> vol = whole_volume(data, g);
    DomainOwner owner{g};
    SimdRun storage;
    const SimdRun* simd = simd_params(storage, g, in.tf, in.march, std::is_same_v<T, float>, voxel_count(g));
    return for_each_pixel(c, [&](int view, int x, int y) -> i64 {
        V3 o, d;
        view_ray(c, view % c.nu, view / c.nu, x, y, o, d);
        IndexRay r = index_ray(g, in.march, o, d);
        auto body = cpu_body(&vol, &g, &in.tf, &in.march, d, {0, 0, 0, 0}, simd);
        float kmin, kmax;
        int taken = 0;
        if (box_range(r, kZero, domain_hi(g), kmin, kmax)) taken = march_owned(r, kmin, kmax, owner, body);
        store(image, c, view, x, y, body.acc);
        return taken;
    });
}

template <typename T>
i64 octree(const T* data, const RenderInputs& in, const OctreeParams& op, float* image) {
    const GridParams& g = in.volume.grid;
    const CameraParams& c = in.camera;
    VoxelBlock<T> vol = whole_volume(data, g);
    SimdRun storage;
    const SimdRun* simd = simd_params(storage, g, in.tf, in.march, std::is_same_v<T, float>, voxel_count(g));
    return for_each_pixel(c, [&](int view, int x, int y) -> i64 {
        V3 o, d;
        view_ray(c, view % c.nu, view / c.nu, x, y, o, d);
        IndexRay r = index_ray(g, in.march, o, d);
        auto body = cpu_body(&vol, &g, &in.tf, &in.march, d, {0, 0, 0, 0}, simd);
        int taken = march_octree(r, g, op, body);
        store(image, c, view, x, y, body.acc);
        return taken;
    });
}

// The working set: every non-empty brick with its apron, copied into one pool
// (what the CUDA backend uploads), in render order.
template <typename T>
struct BrickPool {
    BigBuffer<T> voxels;
    i64 size = 0;
    i64 largest = 0;  // voxels of the largest block
    std::vector<VoxelBlock<T>> blocks;  // by render position
};

// The big buffers of the last render (its sub-buffers, its brick pool),
// kept for the next one: a stream renders the same rig every step, and
// reusing mapped pages costs a memset (or nothing) where fresh ones cost page
// faults (seconds of kernel time for ~1 GB). A render that needs much less
// memory, or runs while another holds the cache, maps its own.
template <typename T>
class BufferCache {
public:
    // n elements, zeroed where `zeroed` (else their contents are undefined).
    BigBuffer<T> take(i64 count, bool zeroed) {
        std::unique_lock<std::mutex> lock(mutex_, std::try_to_lock);
        const size_t n = (size_t)std::max<i64>(count, 1);
        if (lock.owns_lock() && cached_n_ >= n && n >= cached_n_ / 4) {
            BigBuffer<T> b = std::move(cached_);
            cached_n_ = 0;
            lock.unlock();
            if (zeroed) zero(b.get(), n);
            return b;
        }
        return BigBuffer<T>(n);  // fresh pages are zero
    }
    void give(BigBuffer<T> b, i64 count) {
        std::lock_guard<std::mutex> lock(mutex_);
        cached_ = std::move(b);
        cached_n_ = (size_t)std::max<i64>(count, 1);
    }

private:
    static void zero(T* p, size_t n) {
        const i64 chunk = 1 << 20;
#pragma omp parallel for schedule(static)
        for (i64 c = 0; c < (i64)((n + chunk - 1) / chunk); ++c)
            std::memset(p + c * chunk, 0, sizeof(T) * std::min<size_t>(chunk, n - c * chunk));
    }
    std::mutex mutex_;
    BigBuffer<T> cached_;
    size_t cached_n_ = 0;
};
BufferCache<float> sub_buffer_cache;

template <typename T>
BufferCache<T>& pool_cache() {
    static BufferCache<T> cache;
    return cache;
}

template <typename T>
void recycle(BrickPool<T>& pool) {
    pool_cache<T>().give(std::move(pool.voxels), pool.size);
}

template <typename T>
BrickPool<T> make_pool(const T* data, const GridParams& g, const Plan& plan, int apron) {
    BrickPool<T> pool;
    const size_t n = plan.render_order.size();
    std::vector<VoxelRange> ranges(n);
    std::vector<i64> offset(n + 1, 0);
    for (size_t k = 0; k < n; ++k) {
        ranges[k] = brick_voxels(g, plan.bricks, plan.render_order[k], apron);
        const VoxelRange& r = ranges[k];
        offset[k + 1] = offset[k] + (i64)(r.hi[0] - r.lo[0] + 1) * (r.hi[1] - r.lo[1] + 1) * (r.hi[2] - r.lo[2] + 1);
    }
    pool.size = offset[n];
    for (size_t k = 0; k < n; ++k) pool.largest = std::max(pool.largest, offset[k + 1] - offset[k]);
    pool.voxels = pool_cache<T>().take(pool.size, false);  // every voxel is copied in
    pool.blocks.resize(n);
#pragma omp parallel for schedule(dynamic, 1)
    for (i64 k = 0; k < (i64)n; ++k) {
        const VoxelRange& r = ranges[k];
        const int sx = r.hi[0] - r.lo[0] + 1, sy = r.hi[1] - r.lo[1] + 1;
        T* dst = pool.voxels.get() + offset[k];
        for (int z = r.lo[2]; z <= r.hi[2]; ++z)
            for (int y = r.lo[1]; y <= r.hi[1]; ++y) {
                const T* src = data + ((i64)z * g.ny + y) * g.nx + r.lo[0];
                std::memcpy(dst + ((i64)(z - r.lo[2]) * sy + (y - r.lo[1])) * sx, src, sizeof(T) * sx);
            }
        pool.blocks[k] = VoxelBlock<T>{dst, r.lo[0], r.lo[1], r.lo[2], (i64)sx, (i64)sx * sy};
    }
    return pool;
}

// The longest sample list of a packet's ray (a batch holds 64 of them); a
// ray with more (a step far below the voxel size) is marched on its own.
constexpr int kMaxListed = 1 << 14;

// Where a ray's piece in a brick goes: its pixel of a sub-buffer, and the
// view pixel's entry of the early-termination map (or null).
struct RayOut {
    float* px;
    unsigned* ended;
    unsigned buffer;
};

// The index-space box of a brick's leaves that are not TF-empty (every
// leaf that overlaps the brick's closed box is looked at); a ray's samples
// outside it are in empty leaves. Empty where all its leaves are empty.
struct Box {
    V3 lo, hi;
    bool empty;
};

Box nonempty_box(const GridParams& g, const LeafMask& m, V3 lo, V3 hi) {
    const float leaf = (float)m.leaf;
    const int n[3] = {m.nx, m.ny, m.nz};
    int l0[3], l1[3];
    for (int a = 0; a < 3; ++a) {
        l0[a] = std::min((int)(comp(lo, a) / leaf), n[a] - 1);
        l1[a] = std::min((int)(comp(hi, a) / leaf), n[a] - 1);
    }
    int b0[3] = {n[0], n[1], n[2]}, b1[3] = {-1, -1, -1};
    for (int z = l0[2]; z <= l1[2]; ++z)
        for (int y = l0[1]; y <= l1[1]; ++y)
            for (int x = l0[0]; x <= l1[0]; ++x)
                if (!m.empty[((i64)z * m.ny + y) * m.nx + x]) {
                    const int c[3] = {x, y, z};
                    for (int a = 0; a < 3; ++a) b0[a] = std::min(b0[a], c[a]), b1[a] = std::max(b1[a], c[a]);
                }
    if (b1[0] < 0) return Box{lo, hi, true};
    V3 dhi = domain_hi(g);
    return Box{v3(b0[0] * leaf, b0[1] * leaf, b0[2] * leaf),
               v3(std::min((b1[0] + 1) * leaf, dhi.x), std::min((b1[1] + 1) * leaf, dhi.y),
                  std::min((b1[2] + 1) * leaf, dhi.z)),
               false};
}

// Brick-major rendering: each brick, in render order, to every view that
// sees it, all threads on the same brick (its entries, one rectangle of one
// view each, are the work items). With SIMD, each thread gathers the rays
// of its entries in a batch and marches them in packets (simd_run.h).
template <typename T>
i64 render_bricks(const BrickPool<T>& pool, const RenderInputs& in, const Plan& plan,
                  const std::vector<std::vector<i64>>& brick_entries, const LeafMask& mask, float* subbuffers,
                  unsigned* ended) {
    const GridParams& g = in.volume.grid;
    const CameraParams& c = in.camera;
    const BrickGrid& bg = plan.bricks;
    const float ert = in.march.ert;
    i64 samples = 0;
    SimdRun storage;
    const SimdRun* simd = simd_params(storage, g, in.tf, in.march, std::is_same_v<T, float>, pool.largest);
    const int lanes = simd_lanes();
    auto finish = [ert](const RayOut& o, const Rgba& acc) {
        o.px[0] = acc.r, o.px[1] = acc.g, o.px[2] = acc.b, o.px[3] = acc.a;
        if (o.ended && acc.a >= ert && o.buffer < *o.ended) *o.ended = o.buffer;
    };
#pragma omp parallel reduction(+ : samples)
    {
        RayBatch batch;
        RayOut out[RayBatch::kRays];
        for (size_t k = 0; k < plan.render_order.size(); ++k) {
            const std::vector<i64>& entries = brick_entries[k];
            int bc[3];
            bg.coords(plan.render_order[k], bc);
            BrickOwner owner{g, (float)bg.size, exact_inverse((float)bg.size), bg.nb[0], bg.nb[1], bg.nb[2],
                             bc[0], bc[1], bc[2]};
            V3 lo = v3((float)(bc[0] * bg.size), (float)(bc[1] * bg.size), (float)(bc[2] * bg.size));
            V3 hi = v3(fminf((float)((bc[0] + 1) * bg.size), (float)(g.nx - 1)),
                       fminf((float)((bc[1] + 1) * bg.size), (float)(g.ny - 1)),
                       fminf((float)((bc[2] + 1) * bg.size), (float)(g.nz - 1)));
            const VoxelBlock<T>& block = pool.blocks[k];
            // With SIMD, rays are tested against the box of the brick's
            // non-empty leaves, and their samples listed inside it.
            const Box tight = simd && mask.empty ? nonempty_box(g, mask, lo, hi) : Box{lo, hi, false};
            const ListParams listing{owner, mask};
            auto flush = [&]() {
                if constexpr (std::is_same_v<T, float>) {
                    int order[RayBatch::kRays];
                    batch.packing_order(order);
                    for (int p = 0; p < batch.rays; p += lanes)
                        samples += sample_packet_simd(*simd, block, batch, order + p, std::min(lanes, batch.rays - p));
                }
                for (int i = 0; i < batch.rays; ++i) finish(out[i], Rgba{batch.r[i], batch.g[i], batch.b[i], batch.a[i]});
                batch.rays = 0;
            };
#pragma omp for schedule(dynamic, 8) nowait
            for (size_t e = 0; e < (tight.empty ? 0 : entries.size()); ++e) {
                const PlanEntry& pe = plan.entries[entries[e]];
                const SubBuffer& sb = plan.buffers[pe.buffer];
                const int bw = sb.rect.x1 - sb.rect.x0;
                auto pixel = [&](int x, int y) {
                    return subbuffers + sb.offset + 4 * ((i64)(y - sb.rect.y0) * bw + (x - sb.rect.x0));
                };
                auto ended_at = [&](int x, int y) {
                    return ended ? ended + ((i64)pe.view * c.height + y) * c.width + x : nullptr;
                };
                // A pixel whose ray saturated here, or in a sub-buffer in front of this one, is done.
                auto done = [&](const float* px, const unsigned* first) {
                    return px[3] >= ert || (first && *first < (unsigned)pe.buffer);
                };
                // One ray's piece in the brick, marched on its own.
                auto march_alone = [&](const IndexRay& r, float* px, unsigned* first) {
                    float kmin, kmax;
                    if (!box_range(r, lo, hi, kmin, kmax)) return;
                    auto body = cpu_body(&block, &g, &in.tf, &in.march, r.dir, {px[0], px[1], px[2], px[3]}, simd);
                    samples += mask.empty ? march_leaves(r, kmin, kmax, owner, g, mask, body)
                                          : march_owned(r, kmin, kmax, owner, body);
                    finish(RayOut{px, first, (unsigned)pe.buffer}, body.acc);
                };
                if (!simd) {  // one ray at a time
                    for (int y = pe.rect.y0; y < pe.rect.y1; ++y)
                        for (int x = pe.rect.x0; x < pe.rect.x1; ++x) {
                            float* px = pixel(x, y);
                            unsigned* first = ended_at(x, y);
                            if (done(px, first)) continue;
                            V3 o, d;
                            view_ray(c, pe.view % c.nu, pe.view / c.nu, x, y, o, d);
                            march_alone(index_ray(g, in.march, o, d), px, first);
                        }
                    continue;
                }
                // W pixels of a row at a time are tested against the box of
                // the brick's non-empty leaves; the rays that reach it list their
                // samples into the batch.
                V3 origin, dir;  // every ray of a view starts at the same q0
                view_ray(c, pe.view % c.nu, pe.view / c.nu, 0, 0, origin, dir);
                const V3 q0 = index_ray(g, in.march, origin, dir).q0;
                for (int y = pe.rect.y0; y < pe.rect.y1; ++y) {
                    for (int x0 = pe.rect.x0; x0 < pe.rect.x1; x0 += lanes) {
                        float kmin[16], kmax[16], dq[3][16], inv_dq[3][16];
                        int hits = pixel_rays_simd(c, g, in.march, pe.view, y, x0, std::min(lanes, pe.rect.x1 - x0), q0,
                                                   tight.lo, tight.hi, kmin, kmax, dq, inv_dq);
                        for (; hits; hits &= hits - 1) {
                            const int l = __builtin_ctz((unsigned)hits), x = x0 + l;
                            float* px = pixel(x, y);
                            unsigned* first = ended_at(x, y);
                            if (done(px, first)) continue;
                            IndexRay r;
                            r.q0 = q0, r.dq = v3(dq[0][l], dq[1][l], dq[2][l]);
                            r.inv_dq = v3(inv_dq[0][l], inv_dq[1][l], inv_dq[2][l]);
                            r.dir = v3(0.0f, 0.0f, 0.0f);  // unused: shaded renders are scalar
                            // The listing tests every sample: a range two samples wider
                            // than the box's estimate either way holds all it can take.
                            const int k0 = (int)maxf(floorf(kmin[l]) - 2.0f, 0.0f);
                            const int k1 = (int)minf(floorf(kmax[l]) + 3.0f, 2.0e9f);
                            if (k1 - k0 > kMaxListed) {  // a tiny step
                                march_alone(r, px, first);
                                continue;
                            }
                            const int i = batch.rays;
                            batch.reserve(k1 - k0);
                            batch.len[i] = list_samples_simd(listing, r, k0, k1, batch.list(i));
                            if (batch.len[i] == 0) continue;  // every sample in empty leaves
                            batch.q0x[i] = r.q0.x, batch.q0y[i] = r.q0.y, batch.q0z[i] = r.q0.z;
                            batch.dqx[i] = r.dq.x, batch.dqy[i] = r.dq.y, batch.dqz[i] = r.dq.z;
                            batch.r[i] = px[0], batch.g[i] = px[1], batch.b[i] = px[2], batch.a[i] = px[3];
                            out[i] = RayOut{px, first, (unsigned)pe.buffer};
                            if (++batch.rays == RayBatch::kRays) flush();
                        }
                    }
                }
            }
            if (batch.rays) flush();
#pragma omp barrier
            // (the next brick may share these sub-buffers)
        }
    }
    return samples;
}

// The second level of the in-brick skipping: a group of 2 x 2 x 2 leaves is
// empty when all of its leaves are.
void group_leaves(PreparedBricks& p) {
    const int* nl = p.leaves.nb;
    for (int a = 0; a < 3; ++a) p.groups[a] = (nl[a] + 1) / 2;
    p.group_empty.assign((size_t)p.groups[0] * p.groups[1] * p.groups[2], 1);
    for (int z = 0; z < nl[2]; ++z)
        for (int y = 0; y < nl[1]; ++y)
            for (int x = 0; x < nl[0]; ++x)
                if (!p.leaf_empty[p.leaves.id(x, y, z)])
                    p.group_empty[((size_t)(z / 2) * p.groups[1] + y / 2) * p.groups[0] + x / 2] = 0;
}

void composite(const Plan& plan, const CameraParams& c, const float* subbuffers, float* image) {
    const int tile = 16;
    const int tx = (c.width + tile - 1) / tile, ty = (c.height + tile - 1) / tile;
    const i64 items = (i64)c.nu * c.nv * tx * ty;
#pragma omp parallel for schedule(dynamic, 4)
    for (i64 it = 0; it < items; ++it) {
        int view = (int)(it / (tx * ty)), t = (int)(it % (tx * ty));
        PixelRect r{(t % tx) * tile, (t / tx) * tile, 0, 0};
        r.x1 = std::min(r.x0 + tile, c.width), r.y1 = std::min(r.y0 + tile, c.height);
        const i64 b0 = plan.view_buffer_offset[view], b1 = plan.view_buffer_offset[view + 1];
        composite_tile(plan.buffers.data() + b0, (int)(b1 - b0), subbuffers, r, c.width,
                       image + 4 * (i64)view * c.width * c.height);
    }
}

}  // namespace

void render_naive(const RenderInputs& in, float* image, RenderStats& st) {
    double t0 = now_seconds();
    st.samples = with_voxels(in.volume, [&](auto data) { return naive(data, in, image); });
    st.t_render = now_seconds() - t0;
}

void render_octree(const RenderInputs& in, int leaf, float* image, RenderStats& st) {
    double t0 = now_seconds();
    Octree o = build_octree(in.volume, leaf);
    classify_octree(o, in.tf);
    st.octree_nodes = (i64)o.empty.size();
    st.empty_nodes = std::count(o.empty.begin(), o.empty.end(), 1);
    OctreeParams op = octree_params(o);
    double t1 = now_seconds();
    st.t_ess = t1 - t0;
    st.samples = with_voxels(in.volume, [&](auto data) { return octree(data, in, op, image); });
    st.t_render = now_seconds() - t1;
}

PreparedBricks prepare_bricked(const VolumeRef& v, const TFParams& tf, const CameraParams& cam, int brick_size,
                               int leaf_size) {
    PreparedBricks p;
    RenderStats& st = p.stats;
    double t0 = now_seconds();
    BrickGrid bg = make_brick_grid(v.grid, brick_size);
    std::vector<MinMax> mm;
    if (leaf_size > 0) {
        p.leaves = make_brick_grid(v.grid, leaf_size);
        std::vector<MinMax> leaf_mm = brick_minmax(v, p.leaves);
        p.leaf_empty.resize(leaf_mm.size());
        for (size_t i = 0; i < leaf_mm.size(); ++i) p.leaf_empty[i] = tf_range_empty(tf, leaf_mm[i].lo, leaf_mm[i].hi);
        // Leaves that tile the bricks give the bricks' ranges without a second pass.
        if (brick_size % leaf_size == 0) mm = merge_minmax(p.leaves, leaf_mm, bg);
        group_leaves(p);
    }
    if (mm.empty()) mm = brick_minmax(v, bg);
    p.brick_empty.resize(bg.count());
    for (int id = 0; id < bg.count(); ++id) p.brick_empty[id] = tf_range_empty(tf, mm[id].lo, mm[id].hi);
    st.t_ess = now_seconds() - t0;
    p.plan = make_plan(v.grid, bg, p.brick_empty, cam);
    st.t_order = p.plan.t_order, st.t_lists = p.plan.t_lists, st.t_minimise = p.plan.t_minimise;
    st.bricks = bg.count();
    st.nonempty_bricks = (i64)p.plan.render_order.size();
    st.sub_buffers = (i64)p.plan.buffers.size();
    st.sub_buffer_bytes = p.plan.pool_floats * (i64)sizeof(float);
    p.grid = v.grid;
    p.camera = cam;
    return p;
}

void execute_bricked(const RenderInputs& in, const PreparedBricks& prepared, float* image, RenderStats& st) {
    const GridParams& g = in.volume.grid;
    const Plan& plan = prepared.plan;
    if (g.nx != prepared.grid.nx || g.ny != prepared.grid.ny || g.nz != prepared.grid.nz)
        throw std::invalid_argument("the prepared plan is for a volume of another shape");
    if (std::memcmp(&in.camera, &prepared.camera, sizeof(CameraParams)) != 0)
        throw std::invalid_argument("the prepared plan is for another camera");
    // Entries of each brick, by render position.
    std::vector<std::vector<i64>> brick_entries(plan.render_order.size());
    for (i64 e = 0; e < (i64)plan.entries.size(); ++e)
        brick_entries[plan.render_index[plan.entries[e].brick]].push_back(e);

    const int apron = in.march.shading.enabled ? 1 : 0;
    with_voxels(in.volume, [&](auto data) {
        double t1 = now_seconds();
        auto pool = make_pool(data, g, plan, apron);
        st.pool_bytes = pool.size * (i64)sizeof(pool.voxels[0]);
        double t2 = now_seconds();
        st.t_transfer = t2 - t1;
        BigBuffer<float> subbuffers = sub_buffer_cache.take(plan.pool_floats, true);  // zero: transparent
        LeafMask mask{nullptr, 0, 0, 0, 0, nullptr, 0, 0};
        // The flags with 3 bytes of padding, for the packets' 32-bit gathers.
        std::vector<u8> leaf_flags(prepared.leaf_empty);
        leaf_flags.resize(leaf_flags.size() + 3, 0);
        if (!prepared.leaf_empty.empty())
            mask = LeafMask{leaf_flags.data(), prepared.leaves.size, prepared.leaves.nb[0],
                            prepared.leaves.nb[1], prepared.leaves.nb[2],
                            prepared.group_empty.empty() ? nullptr : prepared.group_empty.data(),
                            prepared.groups[0], prepared.groups[1]};
        // Early ray termination across sub-buffers: per view pixel, the first
        // (frontmost) sub-buffer whose piece of the ray saturated; the pieces
        // behind it are skipped. Each pixel of a view is written by one brick
        // per pass, so the map needs no atomics. Skipping behind A >= ert is
        // the ERT bound of a single march.
        BigBuffer<unsigned> ended;
        if (in.march.ert < 1.0f) {
            const i64 pixels = (i64)in.camera.nu * in.camera.nv * in.camera.width * in.camera.height;
            ended = BigBuffer<unsigned>((size_t)pixels);
            std::memset(ended.get(), 0xff, sizeof(unsigned) * (size_t)pixels);
        }
        st.samples = render_bricks(pool, in, plan, brick_entries, mask, subbuffers.get(), ended.get());
        double t3 = now_seconds();
        st.t_render = t3 - t2;
        composite(plan, in.camera, subbuffers.get(), image);
        st.t_composite = now_seconds() - t3;
        sub_buffer_cache.give(std::move(subbuffers), plan.pool_floats);
        recycle(pool);
        return 0;
    });
}

}  // namespace lfdvr
