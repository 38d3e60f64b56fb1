// The CPU backend: OpenMP loops around the device-agnostic kernels.
#include <omp.h>
#if defined(__SSE2__)
#include <emmintrin.h>
#endif

#include <algorithm>
#include <cstring>
#include <memory>
#include <stdexcept>
#include <vector>

#include "brick_pool.h"
#include "pixel.h"
#include "simd_run.h"
#include "voxel_types.h"

namespace lfdvr {

namespace {

// Rows of all views are the work items of the ray casters.
template <class PerPixel>
i64 for_each_pixel(const CameraParams& c, Progress* progress, PerPixel&& per_pixel) {
    const i64 rows = (i64)c.nu * c.nv * c.height;
    if (progress) progress->total = rows;
    i64 samples = 0;
#pragma omp parallel for schedule(dynamic, 1) reduction(+ : samples)
    for (i64 row = 0; row < rows; ++row) {
        int view = (int)(row / c.height), y = (int)(row % c.height);
        for (int x = 0; x < c.width; ++x) samples += per_pixel(view, x, y);
        if (progress) progress->done.fetch_add(1, std::memory_order_relaxed);
    }
    return samples;
}

i64 voxel_count(const GridParams& g) { return (i64)g.nx * g.ny * g.nz; }

// naive and octree: cast_pixel (pixel.h) over every pixel of every view.
template <typename T, class March>
i64 cast_all(const T* data, const RenderInputs& in, const March& march, float* image) {
    const GridParams& g = in.volume.grid;
    const CameraParams& c = in.camera;
    VoxelBlock<T> vol = whole_volume(data, g);
    SimdRun storage;
    const SimdRun* simd = simd_params(storage, g, in.tf, in.march, std::is_same_v<T, float>, voxel_count(g));
    auto make_body = [&](V3 dir) { return cpu_body(&vol, &g, &in.tf, &in.march, dir, {0, 0, 0, 0}, simd); };
    return for_each_pixel(c, in.progress, [&](int view, int x, int y) -> i64 {
        return cast_pixel(c, g, in.march, view, x, y, image, march, make_body);
    });
}

// The longest sample list of a packet's ray (a batch holds 64 of them); a
// ray with more (a step far below the voxel size) is marched on its own.
constexpr int kMaxListed = 1 << 14;

// The index-space box of a brick's leaves that are not TF-empty (of the
// leaves its samples can lie in: owned_leaves); a ray's samples outside it
// are in empty leaves or another brick's. Empty where all its leaves are
// empty. (Not every leaf touching the brick's closed box: that takes in the
// next brick's first layer of leaves, whose samples this brick does not own,
// and lists rays and tests samples the brick never takes.)
struct Box {
    V3 lo, hi;
    bool empty;
};

Box nonempty_box(const GridParams& g, const LeafMask& m, const BrickBounds& b) {
    const float leaf = (float)m.leaf;
    const int n[3] = {m.nx, m.ny, m.nz};
    int l0[3], l1[3];
    owned_leaves(g, m, b.owner, l0, l1);
    int b0[3] = {n[0], n[1], n[2]}, b1[3] = {-1, -1, -1};
    for (int z = l0[2]; z <= l1[2]; ++z)
        for (int y = l0[1]; y <= l1[1]; ++y)
            for (int x = l0[0]; x <= l1[0]; ++x)
                if (!m.empty[((i64)z * m.ny + y) * m.nx + x]) {
                    const int c[3] = {x, y, z};
                    for (int a = 0; a < 3; ++a) b0[a] = std::min(b0[a], c[a]), b1[a] = std::max(b1[a], c[a]);
                }
    if (b1[0] < 0) return Box{b.lo, b.hi, true};
    V3 dhi = domain_hi(g);
    return Box{v3(b0[0] * leaf, b0[1] * leaf, b0[2] * leaf),
               v3(std::min((b1[0] + 1) * leaf, dhi.x), std::min((b1[1] + 1) * leaf, dhi.y),
                  std::min((b1[2] + 1) * leaf, dhi.z)),
               false};
}

// A plan entry as the brick pass reads it, with its sub-buffer's place:
// pixel (x, y) of the entry is subbuffers + origin + y * row + 4 x. The
// entries of each brick lie together (entries_for_bricks), so that the pass
// reads them in a row instead of looking each entry and its sub-buffer up
// in the plan, where they lie a view apart and miss the caches; laying them
// out is one pass over the plan, far cheaper than the misses it saves.
struct EntryWork {
    PixelRect rect;
    int view;
    unsigned buffer;
    i64 origin, row;
};
static_assert(sizeof(EntryWork) == 40, "backends/cpu.py's memory_needs counts 40 bytes an entry");

// The plan's entries by render position of their brick, as one array with
// each brick's entries together (brick k's from start[k] to start[k + 1]),
// in plan order within a brick. The plan's entries are grouped by view, as
// their sub-buffers are, so each thread streams through a range of them:
// it counts its entries per brick, and after the prefix sums writes them.
struct BrickEntries {
    std::vector<i64> start;
    BigBuffer<EntryWork> work;  // from the buffer cache: fresh pages would fault in each render
    BrickEntries() = default;
    BrickEntries(BrickEntries&&) = default;
    ~BrickEntries() {
        if (work.get()) BufferCache<EntryWork>::shared(BufferUse::entries).give(std::move(work), start.back());
    }
};

BrickEntries entries_for_bricks(const Plan& p) {
    const size_t bricks = p.render_order.size();
    const i64 n = (i64)p.entries.size();
    const int threads = std::max(1, std::min(omp_get_max_threads(), (int)(n / 65536) + 1));
    std::vector<i64> count((size_t)threads * bricks, 0);  // count[t * bricks + k]: thread t's entries of brick k
    auto range = [&](int t, i64& e0, i64& e1) { e0 = n * t / threads, e1 = n * (t + 1) / threads; };
    bool bad = false;
#pragma omp parallel for num_threads(threads) schedule(static, 1) reduction(|| : bad)
    for (int t = 0; t < threads; ++t) {
        i64 e0, e1;
        range(t, e0, e1);
        for (i64 e = e0; e < e1; ++e) {
            const int pos = p.render_index[p.entries[e].brick];
            if (pos < 0) bad = true;
            else ++count[(size_t)t * bricks + pos];
        }
    }
    if (bad) throw std::invalid_argument("plan entry of a brick that is not in the render order");
    BrickEntries out;
    out.start.assign(bricks + 1, 0);
    i64 at = 0;
    for (size_t k = 0; k < bricks; ++k) {  // the cursors: brick k's place for each thread's entries
        out.start[k] = at;
        for (int t = 0; t < threads; ++t) {
            const i64 c = count[(size_t)t * bricks + k];
            count[(size_t)t * bricks + k] = at;
            at += c;
        }
    }
    out.start[bricks] = at;
    out.work = BufferCache<EntryWork>::shared(BufferUse::entries).take(at, false);  // every one is written
#pragma omp parallel for num_threads(threads) schedule(static, 1)
    for (int t = 0; t < threads; ++t) {
        i64 e0, e1;
        range(t, e0, e1);
        i64* cursor = count.data() + (size_t)t * bricks;
        for (i64 e = e0; e < e1; ++e) {
            const PlanEntry& pe = p.entries[e];
            const SubBuffer& sb = p.buffers[pe.buffer];
            const i64 row = 4 * (i64)(sb.rect.x1 - sb.rect.x0);
            out.work[cursor[p.render_index[pe.brick]]++] = EntryWork{
                pe.rect, pe.view, (unsigned)pe.buffer, sb.offset - row * sb.rect.y0 - 4 * (i64)sb.rect.x0, row};
        }
    }
    return out;
}

// Brick-major rendering: each brick, in render order, to every view that
// sees it, all threads on the same brick (its entries, one rectangle of one
// view each, are the work items). Without SIMD a thread marches its
// entries' rays one at a time (scalar_entry); with SIMD it gathers them in a
// batch and marches them in packets (packet_entry, simd_run.h).
template <typename T>
class BrickPass {
public:
    BrickPass(const BrickPool<T>& pool, const RenderInputs& in, const Plan& plan, const LeafMask& mask,
              float* subbuffers, unsigned* ended)
        : pool_(pool), in_(in), g_(in.volume.grid), c_(in.camera), plan_(plan), mask_(mask), subbuffers_(subbuffers),
          ended_(ended), ert_(in.march.ert) {
        simd_ = simd_params(simd_storage_, g_, in.tf, in.march, std::is_same_v<T, float>, largest_block(pool.layout));
    }

    i64 run(const BrickEntries& brick_entries) {
        i64 samples = 0;
        Progress* progress = in_.progress;
        if (progress) progress->total = (i64)plan_.render_order.size();
#pragma omp parallel reduction(+ : samples)
        {
            Batch batch;
            for (size_t k = 0; k < plan_.render_order.size(); ++k) {
                const EntryWork* entries = brick_entries.work.get() + brick_entries.start[k];
                const size_t count = (size_t)(brick_entries.start[k + 1] - brick_entries.start[k]);
                const Brick brick = brick_at(k);
#pragma omp for schedule(dynamic, 8) nowait
                for (size_t e = 0; e < (brick.tight.empty ? 0 : count); ++e) {
                    const EntryWork& pe = entries[e];
                    samples += simd_ ? packet_entry(brick, pe, batch) : scalar_entry(brick, pe);
                }
                if (batch.rays.rays) samples += flush(brick, batch);
#pragma omp master
                if (progress) progress->done.fetch_add(1, std::memory_order_relaxed);
#pragma omp barrier
                // (the next brick may share these sub-buffers)
            }
        }
        return samples;
    }

private:
    // The rays listed for the packets, and each one's piece (its sub-buffer pixel
    // and ended-map word).
    struct Batch {
        RayBatch rays;
        PiecePixel out[RayBatch::kRays];
    };
    // One brick of the render order, as its entries see it.
    struct Brick {
        BrickBounds bounds;
        const VoxelBlock<T>* block;
        Box tight;  // with SIMD: the box of its non-empty leaves, where rays are tested
        bool has_bits;  // with SIMD: its leaves fit LeafBits
        LeafBits leaves;
    };

    Brick brick_at(size_t k) const {
        const BrickGrid& bg = plan_.bricks;
        int bc[3];
        bg.coords(plan_.render_order[k], bc);
        Brick b;
        b.bounds = brick_bounds(g_, bg.size, bg.nb[0], bg.nb[1], bg.nb[2], bc[0], bc[1], bc[2]);
        b.block = &pool_.blocks[k];
        b.tight = simd_ && mask_.empty ? nonempty_box(g_, mask_, b.bounds) : Box{b.bounds.lo, b.bounds.hi, false};
        b.has_bits = simd_ && brick_leaf_bits(g_, mask_, b.bounds.owner, b.leaves);
        return b;
    }

    // A ray's piece in the brick (pixel.h): its sub-buffer pixel and its ended-map word.
    PiecePixel piece(const EntryWork& pe, int x, int y) const {
        return PiecePixel{subbuffers_ + (pe.origin + y * pe.row + 4 * (i64)x),
                          ended_ ? ended_ + ended_index(c_, pe.view, x, y) : nullptr, pe.buffer};
    }

    // One ray's piece in the brick, marched on its own (march_piece, pixel.h).
    i64 march_alone(const Brick& b, const IndexRay& r, const PiecePixel& p) const {
        auto make_body = [&](V3 dir, Rgba acc) { return cpu_body(b.block, &g_, &in_.tf, &in_.march, dir, acc, simd_); };
        return march_piece(r, b.bounds, g_, mask_, p, ert_, make_body);
    }

    // The entry's rectangle, one ray at a time.
    i64 scalar_entry(const Brick& b, const EntryWork& pe) const {
        i64 samples = 0;
        for (int y = pe.rect.y0; y < pe.rect.y1; ++y)
            for (int x = pe.rect.x0; x < pe.rect.x1; ++x) {
                const PiecePixel p = piece(pe, x, y);
                if (piece_done(p, ert_)) continue;
                samples += march_alone(b, pixel_ray(c_, g_, in_.march, pe.view, x, y), p);
            }
        return samples;
    }

    // The entry's rectangle into the batch: W of its pixels at a time are
    // tested against the box of the brick's non-empty leaves; the rays that
    // reach it list their samples. A full batch is marched (flush). Their
    // pixels are read only then, and asked for as each ray is listed: an
    // entry reads pixels that earlier bricks left far out of the caches, and
    // reading each as its ray was listed would wait on memory (asking for the
    // entry's rows an entry ahead instead does not hide that wait).
    i64 packet_entry(const Brick& b, const EntryWork& pe, Batch& batch) const {
        i64 samples = 0;
        const int lanes = simd_->lanes;
        const ListParams listing{b.bounds.owner, mask_, b.has_bits ? &b.leaves : nullptr};
        V3 o0, d0;  // every ray of a view starts at the same q0 (before its jitter)
        view_ray(c_, pe.view % c_.nu, pe.view / c_.nu, 0, 0, o0, d0);
        const V3 q0 = index_ray(g_, in_.march, o0, d0).q0;
        RayBatch& rays = batch.rays;
        const PixelRect& rect = pe.rect;
        const int width = rect.x1 - rect.x0, count = width * (rect.y1 - rect.y0);
        // W pixels at a time, in row order, several rows to a vector where rows are short.
        int next_x = rect.x0, next_y = rect.y0;
        for (int i0 = 0; i0 < count; i0 += lanes) {
            alignas(64) int xs[16], ys[16];
            const int n = std::min(lanes, count - i0);
            for (int l = 0; l < n; ++l) {
                xs[l] = next_x, ys[l] = next_y;
                if (++next_x == rect.x1) next_x = rect.x0, ++next_y;
            }
            for (int l = n; l < lanes; ++l) xs[l] = xs[n - 1], ys[l] = ys[n - 1];  // idle lanes repeat the last pixel
            float kmin[16], kmax[16], dq[3][16], inv_dq[3][16], dir[3][16];
            int hits = pixel_rays_simd(*simd_, c_, g_, in_.march, pe.view, xs, ys, n, q0, b.tight.lo, b.tight.hi, kmin,
                                       kmax, dq, inv_dq, dir);
            for (; hits; hits &= hits - 1) {
                const int l = __builtin_ctz((unsigned)hits), x = xs[l], y = ys[l];
                const PiecePixel p = piece(pe, x, y);
                IndexRay r;
                r.q0 = q0, r.dq = v3(dq[0][l], dq[1][l], dq[2][l]);
                r.inv_dq = v3(inv_dq[0][l], inv_dq[1][l], inv_dq[2][l]);
                r.dir = v3(dir[0][l], dir[1][l], dir[2][l]);
                if (in_.march.jitter) jitter_ray(r, ray_jitter(pe.view, x, y));
                // The listing tests every sample: a range two samples wider
                // than the box's estimate either way (less than a step of
                // jitter included) holds all it can take.
                const int k0 = (int)maxf(floorf(kmin[l]) - 2.0f, 0.0f);
                const int k1 = (int)minf(floorf(kmax[l]) + 3.0f, 2.0e9f);
                if (k1 - k0 > kMaxListed) {  // a tiny step
                    if (!piece_done(p, ert_)) samples += march_alone(b, r, p);
                    continue;
                }
                const int i = rays.rays;
                rays.reserve(k1 - k0);
                rays.len[i] = list_samples_simd(*simd_, listing, r, k0, k1, rays.list(i), rays.nruns[i]);
                if (rays.len[i] == 0) continue;  // every sample in empty leaves
                rays.q0x[i] = r.q0.x, rays.q0y[i] = r.q0.y, rays.q0z[i] = r.q0.z;
                rays.dqx[i] = r.dq.x, rays.dqy[i] = r.dq.y, rays.dqz[i] = r.dq.z;
                rays.dirx[i] = r.dir.x, rays.diry[i] = r.dir.y, rays.dirz[i] = r.dir.z;
                batch.out[i] = p;
                __builtin_prefetch(p.px, 1);  // read when the batch is marched
                if (p.ended) __builtin_prefetch(p.ended, 1);
                if (++rays.rays == RayBatch::kRays) samples += flush(b, batch);
            }
        }
        return samples;
    }

    // Marches the batch's rays in packets of W, each from its pixel, and
    // writes them back; a ray whose pixel is done takes no sample.
    i64 flush(const Brick& b, Batch& batch) const {
        i64 samples = 0;
        RayBatch& rays = batch.rays;
        bool skipped[RayBatch::kRays];
        for (int i = 0; i < rays.rays; ++i) {
            const PiecePixel& o = batch.out[i];
            skipped[i] = piece_done(o, ert_);
            if (skipped[i]) rays.len[i] = 0, rays.nruns[i] = 0;
            rays.r[i] = o.px[0], rays.g[i] = o.px[1], rays.b[i] = o.px[2], rays.a[i] = o.px[3];
        }
        if constexpr (std::is_same_v<T, float>) {
            int order[RayBatch::kRays];
            rays.packing_order(order);
            for (int p = 0; p < rays.rays; p += simd_->lanes)
                samples += sample_packet_simd(*simd_, *b.block, rays, order + p, std::min(simd_->lanes, rays.rays - p));
        }
        for (int i = 0; i < rays.rays; ++i)
            if (!skipped[i]) piece_finish(batch.out[i], Rgba{rays.r[i], rays.g[i], rays.b[i], rays.a[i]}, ert_);
        rays.rays = 0;
        return samples;
    }

    const BrickPool<T>& pool_;
    const RenderInputs& in_;
    const GridParams& g_;
    const CameraParams& c_;
    const Plan& plan_;
    const LeafMask mask_;
    float* subbuffers_;
    unsigned* ended_;
    const float ert_;
    SimdRun simd_storage_;
    const SimdRun* simd_ = nullptr;
};

// composite_under of n pixels of src under those of dst: a pixel per SSE
// vector on x86-64 (its alpha broadcast by a shuffle), composite_under's
// operations per channel, so the same bits.
inline void composite_row(float* dst, const float* src, int n) {
#if defined(__SSE2__)
    const __m128 one = _mm_set1_ps(1.0f);
    for (int i = 0; i < 4 * n; i += 4) {
        const __m128 d = _mm_loadu_ps(dst + i);
        const __m128 k = _mm_sub_ps(one, _mm_shuffle_ps(d, d, _MM_SHUFFLE(3, 3, 3, 3)));
        _mm_storeu_ps(dst + i, _mm_add_ps(d, _mm_mul_ps(k, _mm_loadu_ps(src + i))));
    }
#else
    for (int i = 0; i < 4 * n; i += 4) composite_under(*reinterpret_cast<Rgba*>(dst + i), src + i);
#endif
}

// The view images from the sub-buffers, a strip of whole rows of a view at a
// time: each sub-buffer of the view that overlaps the strip, front to back,
// is composited under the strip's pixels row by row, then the strip is
// written out once. Every pixel takes composite_tile's composite_under steps
// in their order (the same bits), but the sub-buffers are read as rows, not
// looked up pixel by pixel, and whole rows at a time (square 32 x 32 tiles
// read them in 512-byte pieces, far below the memory's bandwidth).
void composite(const Plan& plan, const CameraParams& c, const float* subbuffers, float* image) {
    const int rows = std::max(1, std::min(c.height, 8192 / std::max(c.width, 1)));  // a strip of at most 128 KB
    const int strips = (c.height + rows - 1) / rows;
    const i64 items = (i64)c.nu * c.nv * strips;
#pragma omp parallel
    {
        std::vector<float> strip((size_t)4 * c.width * rows);
#pragma omp for schedule(dynamic, 4)
        for (i64 it = 0; it < items; ++it) {
            const int view = (int)(it / strips);
            const int y0 = (int)(it % strips) * rows, y1 = std::min(y0 + rows, c.height);
            float* acc = strip.data();
            std::fill(acc, acc + (size_t)4 * c.width * (y1 - y0), 0.0f);
            for (i64 s = plan.view_buffer_offset[view]; s < plan.view_buffer_offset[view + 1]; ++s) {
                const SubBuffer& sb = plan.buffers[s];
                const int by0 = std::max(sb.rect.y0, y0), by1 = std::min(sb.rect.y1, y1);
                const int bw = sb.rect.x1 - sb.rect.x0;
                for (int y = by0; y < by1; ++y)
                    composite_row(acc + 4 * ((i64)(y - y0) * c.width + sb.rect.x0),
                                  subbuffers + sb.offset + 4 * (i64)(y - sb.rect.y0) * bw, bw);
            }
            std::memcpy(image + 4 * ((i64)view * c.height + y0) * c.width, acc,
                        sizeof(float) * 4 * c.width * (y1 - y0));
        }
    }
}

}  // namespace

void render_naive(const RenderInputs& in, float* image, RenderStats& st) {
    double t0 = now_seconds();
    st.samples =
        with_voxels(in.volume, [&](auto data) { return cast_all(data, in, NaiveMarch{&in.volume.grid}, image); });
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
    st.samples =
        with_voxels(in.volume, [&](auto data) { return cast_all(data, in, OctreeMarch{&in.volume.grid, &op}, image); });
    st.t_render = now_seconds() - t1;
}

void execute_bricked(const RenderInputs& in, const PreparedBricks& prepared, float* image, RenderStats& st) {
    const GridParams& g = in.volume.grid;
    const Plan& plan = prepared.plan;
    if (g.nx != prepared.grid.nx || g.ny != prepared.grid.ny || g.nz != prepared.grid.nz)
        throw std::invalid_argument("the prepared plan is for a volume of another shape");
    if (std::memcmp(&in.camera, &prepared.camera, sizeof(CameraParams)) != 0)
        throw std::invalid_argument("the prepared plan is for another camera");
    const BrickEntries brick_entries = entries_for_bricks(plan);

    const int apron = in.march.shading.enabled ? 1 : 0;
    with_voxels(in.volume, [&](auto data) {
        double t1 = now_seconds();
        auto pool = in.block ? make_pool(data, *in.block, g, plan, apron) : make_pool(data, g, plan, apron);
        st.pool_bytes = pool.bytes();
        double t2 = now_seconds();
        st.t_transfer = t2 - t1;
        BigBuffer<float> subbuffers =
            BufferCache<float>::shared(BufferUse::subbuffers).take(plan.pool_floats, true);  // zero: transparent
        LeafMask mask{nullptr, 0, 0, 0, 0, nullptr, 0, 0};
        // The flags with 3 bytes of padding, for the packets' 32-bit gathers.
        std::vector<u8> leaf_flags(prepared.leaf_empty);
        leaf_flags.resize(leaf_flags.size() + 3, 0);
        if (!prepared.leaf_empty.empty())
            mask = LeafMask{leaf_flags.data(),     prepared.leaves.size,
                            prepared.leaves.nb[0], prepared.leaves.nb[1],
                            prepared.leaves.nb[2], prepared.group_empty.empty() ? nullptr : prepared.group_empty.data(),
                            prepared.groups[0],    prepared.groups[1]};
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
        st.samples = BrickPass(pool, in, plan, mask, subbuffers.get(), ended.get()).run(brick_entries);
        double t3 = now_seconds();
        st.t_render = t3 - t2;
        composite(plan, in.camera, subbuffers.get(), image);
        st.t_composite = now_seconds() - t3;
        BufferCache<float>::shared(BufferUse::subbuffers).give(std::move(subbuffers), plan.pool_floats);
        recycle(pool);
        return 0;
    });
}

}  // namespace lfdvr
