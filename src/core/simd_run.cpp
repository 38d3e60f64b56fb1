// The AVX2 sample runs (see simd_run.h). Compiled for any x86-64 CPU: only
// the functions marked target("avx2") use AVX2, and only where the CPU has it.
#include "simd_run.h"

#include <atomic>

#if defined(__x86_64__) && defined(__GNUC__)
#include <immintrin.h>
#define LFDVR_X86 1
#endif

namespace lfdvr {

namespace {

std::atomic<bool> simd_on{true};

bool cpu_has_avx2() {
#ifdef LFDVR_X86
    static const bool has = __builtin_cpu_supports("avx2");
    return has;
#else
    return false;
#endif
}

}  // namespace

const char* simd_isa() { return cpu_has_avx2() ? "avx2" : "none"; }

void set_simd(bool on) { simd_on = on; }

const SimdRun* simd_params(SimdRun& s, const GridParams& g, const TFParams& tf, const MarchParams& m,
                           bool float_voxels, i64 block_voxels) {
    const float e = m.opacity_exponent;
    if (!simd_on || !cpu_has_avx2() || !float_voxels || m.shading.enabled || (e != 1.0f && e != 0.5f) ||
        block_voxels >= (i64)1 << 31 || tf.n < 2)
        return nullptr;
    s = SimdRun{g.nx, g.ny, g.nz, tf, e, m.ert};
    return &s;
}

#ifdef LFDVR_X86

#define LFDVR_AVX2 __attribute__((target("avx2"), always_inline)) inline

namespace {

LFDVR_AVX2 __m256 lerp8(__m256 a, __m256 b, __m256 f) { return _mm256_add_ps(a, _mm256_mul_ps(f, _mm256_sub_ps(b, a))); }

LFDVR_AVX2 __m256i floor_to_int8(__m256 v) { return _mm256_cvttps_epi32(_mm256_floor_ps(v)); }

// Eight lanes of trilinear() + tf_lookup() + opacity_correct(), the scalar
// kernels' operations in their order.
struct Sampler8 {
    __m256i hix, hiy, hiz, bx0, by0, bz0, vsy, vsz, o1, oy, oy1, oz, oz1, ozy, ozy1, tf_hi;
    __m256 lo, inv_range, last, max_finite, abs_mask;
    const float* p;
    const float* t;
    bool sqrt_opacity;

    LFDVR_AVX2 Sampler8(const SimdRun& s, const VoxelBlock<float>& b) {
        const int sy = (int)b.stride_y, sz = (int)b.stride_z;
        hix = _mm256_set1_epi32(s.nx - 2), hiy = _mm256_set1_epi32(s.ny - 2), hiz = _mm256_set1_epi32(s.nz - 2);
        bx0 = _mm256_set1_epi32(b.x0), by0 = _mm256_set1_epi32(b.y0), bz0 = _mm256_set1_epi32(b.z0);
        vsy = _mm256_set1_epi32(sy), vsz = _mm256_set1_epi32(sz);
        o1 = _mm256_set1_epi32(1), oy = _mm256_set1_epi32(sy), oy1 = _mm256_set1_epi32(sy + 1);
        oz = _mm256_set1_epi32(sz), oz1 = _mm256_set1_epi32(sz + 1);
        ozy = _mm256_set1_epi32(sz + sy), ozy1 = _mm256_set1_epi32(sz + sy + 1);
        lo = _mm256_set1_ps(s.tf.lo), inv_range = _mm256_set1_ps(s.tf.inv_range);
        last = _mm256_set1_ps((float)(s.tf.n - 1));
        tf_hi = _mm256_set1_epi32(s.tf.n - 2);
        max_finite = _mm256_set1_ps(3.402823466e38f);
        abs_mask = _mm256_castsi256_ps(_mm256_set1_epi32(0x7fffffff));
        p = b.data, t = s.tf.table;
        sqrt_opacity = s.opacity_exponent == 0.5f;
    }

    // The value at q; lanes outside `active` load nothing (their cells may
    // lie outside the block) and give 0.
    LFDVR_AVX2 __m256 value(__m256 qx, __m256 qy, __m256 qz, __m256 active) const {
        const __m256i zero_i = _mm256_setzero_si256();
        const __m256 zero = _mm256_setzero_ps();
        const __m256i i = _mm256_min_epi32(_mm256_max_epi32(floor_to_int8(qx), zero_i), hix);
        const __m256i j = _mm256_min_epi32(_mm256_max_epi32(floor_to_int8(qy), zero_i), hiy);
        const __m256i l = _mm256_min_epi32(_mm256_max_epi32(floor_to_int8(qz), zero_i), hiz);
        const __m256 fx = _mm256_sub_ps(qx, _mm256_cvtepi32_ps(i));
        const __m256 fy = _mm256_sub_ps(qy, _mm256_cvtepi32_ps(j));
        const __m256 fz = _mm256_sub_ps(qz, _mm256_cvtepi32_ps(l));
        const __m256i cell = _mm256_add_epi32(_mm256_add_epi32(_mm256_mullo_epi32(_mm256_sub_epi32(l, bz0), vsz),
                                                               _mm256_mullo_epi32(_mm256_sub_epi32(j, by0), vsy)),
                                              _mm256_sub_epi32(i, bx0));
#define LFDVR_CORNER(off) _mm256_mask_i32gather_ps(zero, p, _mm256_add_epi32(cell, off), active, 4)
        const __m256 c000 = _mm256_mask_i32gather_ps(zero, p, cell, active, 4), c100 = LFDVR_CORNER(o1);
        const __m256 c010 = LFDVR_CORNER(oy), c110 = LFDVR_CORNER(oy1);
        const __m256 c001 = LFDVR_CORNER(oz), c101 = LFDVR_CORNER(oz1);
        const __m256 c011 = LFDVR_CORNER(ozy), c111 = LFDVR_CORNER(ozy1);
#undef LFDVR_CORNER
        const __m256 c00 = lerp8(c000, c100, fx), c10 = lerp8(c010, c110, fx);
        const __m256 c01 = lerp8(c001, c101, fx), c11 = lerp8(c011, c111, fx);
        return lerp8(lerp8(c00, c10, fy), lerp8(c01, c11, fy), fz);
    }

    LFDVR_AVX2 __m256 finite(__m256 v) const {
        return _mm256_cmp_ps(_mm256_and_ps(v, abs_mask), max_finite, _CMP_LE_OQ);
    }

    // tf_lookup's table position of v: u clamped to [0, 1] (maxps/minps are
    // maxf/minf), the entry below (times 4: its first float) and the blend.
    LFDVR_AVX2 void position(__m256 v, __m256i& e4, __m256& f) const {
        const __m256 u = _mm256_min_ps(_mm256_max_ps(_mm256_mul_ps(_mm256_sub_ps(v, lo), inv_range),
                                                     _mm256_setzero_ps()), _mm256_set1_ps(1.0f));
        const __m256 x = _mm256_mul_ps(u, last);
        const __m256i e = _mm256_min_epi32(floor_to_int8(x), tf_hi);
        f = _mm256_sub_ps(x, _mm256_cvtepi32_ps(e));
        e4 = _mm256_slli_epi32(e, 2);
    }

    // Channel c (0..3) of the table at the position.
    LFDVR_AVX2 __m256 channel(int c, __m256i e4, __m256 f) const {
        return lerp8(_mm256_i32gather_ps(t + c, e4, 4), _mm256_i32gather_ps(t + 4 + c, e4, 4), f);
    }

    LFDVR_AVX2 __m256 opacity(__m256 a) const {
        const __m256 one = _mm256_set1_ps(1.0f);
        return sqrt_opacity ? _mm256_sub_ps(one, _mm256_sqrt_ps(_mm256_sub_ps(one, a))) : a;
    }
};

}  // namespace


__attribute__((target("avx2"))) bool integrate_run_avx2(const SimdRun& s, const VoxelBlock<float>& b,
                                                        const IndexRay& r, int k0, int k1, Rgba& acc, int& taken) {
    const Sampler8 smp(s, b);
    const __m256i iota = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
    const __m256 zero = _mm256_setzero_ps();
    const __m256 q0x = _mm256_set1_ps(r.q0.x), q0y = _mm256_set1_ps(r.q0.y), q0z = _mm256_set1_ps(r.q0.z);
    const __m256 dqx = _mm256_set1_ps(r.dq.x), dqy = _mm256_set1_ps(r.dq.y), dqz = _mm256_set1_ps(r.dq.z);
    alignas(32) float A[8], R[8], G[8], B[8];

    for (int k = k0; k < k1; k += 8) {
        const int lanes = k1 - k < 8 ? k1 - k : 8;
        const __m256 active = _mm256_castsi256_ps(_mm256_cmpgt_epi32(_mm256_set1_epi32(lanes), iota));
        // q(k) = q0 + (float)k * dq, as IndexRay::at.
        const __m256 kf = _mm256_cvtepi32_ps(_mm256_add_epi32(_mm256_set1_epi32(k), iota));
        const __m256 qx = _mm256_add_ps(q0x, _mm256_mul_ps(kf, dqx));
        const __m256 qy = _mm256_add_ps(q0y, _mm256_mul_ps(kf, dqy));
        const __m256 qz = _mm256_add_ps(q0z, _mm256_mul_ps(kf, dqz));
        const __m256 v = smp.value(qx, qy, qz, active);
        __m256i e4;
        __m256 f;
        smp.position(v, e4, f);
        const __m256 ca = smp.channel(3, e4, f);
        // Non-finite values and zero opacity are transparent.
        const __m256 visible = _mm256_and_ps(_mm256_and_ps(active, smp.finite(v)), _mm256_cmp_ps(ca, zero, _CMP_GT_OQ));
        const int bits = _mm256_movemask_ps(visible);
        if (bits == 0) {
            taken += lanes;
            continue;
        }
        _mm256_store_ps(A, smp.opacity(ca));
        _mm256_store_ps(R, smp.channel(0, e4, f));
        _mm256_store_ps(G, smp.channel(1, e4, f));
        _mm256_store_ps(B, smp.channel(2, e4, f));
        // Front to back, in order, as integrate_sample.
        for (int n = 0; n < lanes; ++n) {
            ++taken;
            if (!((bits >> n) & 1)) continue;
            const float w = (1.0f - acc.a) * A[n];
            acc.r += w * R[n];
            acc.g += w * G[n];
            acc.b += w * B[n];
            acc.a += w;
            if (!(acc.a < s.ert)) return false;
        }
    }
    return true;
}

namespace {

// For each 8-bit lane mask, the permutation that moves the set lanes to the
// front in order: AVX2's stand-in for a compressing store.
struct CompressTable {
    alignas(32) int index[256][8];
    CompressTable() {
        for (int bits = 0; bits < 256; ++bits) {
            int n = 0;
            for (int l = 0; l < 8; ++l)
                if (bits & (1 << l)) index[bits][n++] = l;
            for (; n < 8; ++n) index[bits][n] = 0;
        }
    }
};
const CompressTable compress_table;

}  // namespace

namespace {

// region_index(c, size, inv, count) of eight coordinates.
LFDVR_AVX2 __m256i region8(__m256 c, float size, float inv, __m256i last) {
    const __m256 t = inv != 0.0f ? _mm256_mul_ps(c, _mm256_set1_ps(inv)) : _mm256_div_ps(c, _mm256_set1_ps(size));
    return _mm256_min_epi32(floor_to_int8(t), last);
}

}  // namespace

__attribute__((target("avx2"))) int list_samples_avx2(const ListParams& p, const IndexRay& r, int k0, int k1,
                                                       int* out) {
    const BrickOwner& o = p.brick;
    const LeafMask& m = p.m;
    const __m256i iota = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
    const __m256 q0x = _mm256_set1_ps(r.q0.x), q0y = _mm256_set1_ps(r.q0.y), q0z = _mm256_set1_ps(r.q0.z);
    const __m256 dqx = _mm256_set1_ps(r.dq.x), dqy = _mm256_set1_ps(r.dq.y), dqz = _mm256_set1_ps(r.dq.z);
    const __m256 zero = _mm256_setzero_ps();
    const __m256 dhx = _mm256_set1_ps((float)(o.g.nx - 1)), dhy = _mm256_set1_ps((float)(o.g.ny - 1)),
                 dhz = _mm256_set1_ps((float)(o.g.nz - 1));
    const __m256i bhx = _mm256_set1_epi32(o.nbx - 1), bhy = _mm256_set1_epi32(o.nby - 1),
                  bhz = _mm256_set1_epi32(o.nbz - 1);
    const __m256i bx = _mm256_set1_epi32(o.bx), by = _mm256_set1_epi32(o.by), bz = _mm256_set1_epi32(o.bz);
    const float leaf = (float)m.leaf, leaf_inv = exact_inverse(leaf);
    const __m256i lhx = _mm256_set1_epi32(m.nx - 1), lhy = _mm256_set1_epi32(m.ny - 1),
                  lhz = _mm256_set1_epi32(m.nz - 1), lnx = _mm256_set1_epi32(m.nx), lny = _mm256_set1_epi32(m.ny);
    const __m256i zero_i = _mm256_setzero_si256(), byte = _mm256_set1_epi32(0xff);
    int n = 0;
    for (int k = k0; k < k1; k += 8) {
        const __m256i kv = _mm256_add_epi32(_mm256_set1_epi32(k), iota);
        const __m256 kf = _mm256_cvtepi32_ps(kv);
        const __m256 qx = _mm256_add_ps(q0x, _mm256_mul_ps(kf, dqx));
        const __m256 qy = _mm256_add_ps(q0y, _mm256_mul_ps(kf, dqy));
        const __m256 qz = _mm256_add_ps(q0z, _mm256_mul_ps(kf, dqz));
        // BrickOwner: in the domain, and in this brick.
        __m256 owned = _mm256_and_ps(_mm256_and_ps(_mm256_cmp_ps(qx, zero, _CMP_GE_OQ), _mm256_cmp_ps(qy, zero, _CMP_GE_OQ)),
                                     _mm256_cmp_ps(qz, zero, _CMP_GE_OQ));
        owned = _mm256_and_ps(owned, _mm256_and_ps(_mm256_and_ps(_mm256_cmp_ps(qx, dhx, _CMP_LE_OQ), _mm256_cmp_ps(qy, dhy, _CMP_LE_OQ)),
                                                   _mm256_cmp_ps(qz, dhz, _CMP_LE_OQ)));
        __m256i keep = _mm256_and_si256(_mm256_castps_si256(owned), _mm256_cmpgt_epi32(_mm256_set1_epi32(k1), kv));
        keep = _mm256_and_si256(keep, _mm256_and_si256(
            _mm256_and_si256(_mm256_cmpeq_epi32(region8(qx, o.size, o.inv, bhx), bx),
                             _mm256_cmpeq_epi32(region8(qy, o.size, o.inv, bhy), by)),
            _mm256_cmpeq_epi32(region8(qz, o.size, o.inv, bhz), bz)));
        if (m.empty && !_mm256_testz_si256(keep, keep)) {  // and its leaf is not empty
            const __m256i lx = region8(qx, leaf, leaf_inv, lhx), ly = region8(qy, leaf, leaf_inv, lhy),
                          lz = region8(qz, leaf, leaf_inv, lhz);
            const __m256i id = _mm256_add_epi32(_mm256_mullo_epi32(_mm256_add_epi32(_mm256_mullo_epi32(lz, lny), ly), lnx), lx);
            const __m256i flag = _mm256_and_si256(_mm256_mask_i32gather_epi32(zero_i, (const int*)m.empty, id, keep, 1), byte);
            keep = _mm256_andnot_si256(_mm256_cmpgt_epi32(flag, zero_i), keep);
        }
        const int bits = _mm256_movemask_ps(_mm256_castsi256_ps(keep));
        const __m256i perm = _mm256_load_si256((const __m256i*)compress_table.index[bits]);
        _mm256_storeu_si256((__m256i*)(out + n), _mm256_permutevar8x32_epi32(kv, perm));
        n += __builtin_popcount((unsigned)bits);
    }
    return n;
}

__attribute__((target("avx2"))) int box_range_avx2(const PixelRays& rays, i64 p, int lanes, V3 lo, V3 hi,
                                                    float* kmin_out, float* kmax_out) {
    const __m256 zero = _mm256_setzero_ps();
    const __m256 big = _mm256_set1_ps(3.0e9f);
    const __m256i in_row = _mm256_cmpgt_epi32(_mm256_set1_epi32(lanes), _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7));
    __m256 kmin = zero, kmax = big;
    __m256 miss = _mm256_castsi256_ps(_mm256_xor_si256(in_row, _mm256_set1_epi32(-1)));
    const float* q0s[3] = {rays.q0x.data(), rays.q0y.data(), rays.q0z.data()};
    const float* dqs[3] = {rays.dqx.data(), rays.dqy.data(), rays.dqz.data()};
    const float* idqs[3] = {rays.idqx.data(), rays.idqy.data(), rays.idqz.data()};
    for (int a = 0; a < 3; ++a) {
        // Past the row's end the loads read the next pixels' rays (or the padding).
        const __m256 q0 = _mm256_loadu_ps(q0s[a] + p), dq = _mm256_loadu_ps(dqs[a] + p);
        const __m256 inv = _mm256_loadu_ps(idqs[a] + p);
        const __m256 l = _mm256_set1_ps(comp(lo, a)), h = _mm256_set1_ps(comp(hi, a));
        const __m256 still = _mm256_cmp_ps(dq, zero, _CMP_EQ_OQ);
        // A ray not moving along the axis misses unless it lies in the slab.
        const __m256 outside = _mm256_or_ps(_mm256_cmp_ps(q0, l, _CMP_LT_OQ), _mm256_cmp_ps(q0, h, _CMP_GT_OQ));
        miss = _mm256_or_ps(miss, _mm256_and_ps(still, outside));
        const __m256 t1 = _mm256_mul_ps(_mm256_sub_ps(l, q0), inv), t2 = _mm256_mul_ps(_mm256_sub_ps(h, q0), inv);
        // maxf(kmin, minf(t1, t2)) and minf(kmax, maxf(t1, t2)), skipped where still.
        kmin = _mm256_blendv_ps(_mm256_max_ps(kmin, _mm256_min_ps(t1, t2)), kmin, still);
        kmax = _mm256_blendv_ps(_mm256_min_ps(kmax, _mm256_max_ps(t1, t2)), kmax, still);
    }
    const __m256 hit = _mm256_andnot_ps(miss, _mm256_cmp_ps(kmin, _mm256_add_ps(kmax, _mm256_set1_ps(2.0f)), _CMP_LE_OQ));
    _mm256_storeu_ps(kmin_out, kmin);
    _mm256_storeu_ps(kmax_out, kmax);
    return _mm256_movemask_ps(hit);
}

__attribute__((target("avx2"))) i64 sample_packet_avx2(const SimdRun& s, const VoxelBlock<float>& b, RayBatch& batch,
                                                        const int* rays, int lanes) {
    const Sampler8 smp(s, b);
    const __m256i iota = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
    const __m256 zero = _mm256_setzero_ps(), one = _mm256_set1_ps(1.0f), ert = _mm256_set1_ps(s.ert);
    alignas(32) int ray[8] = {0, 0, 0, 0, 0, 0, 0, 0};
    for (int l = 0; l < lanes; ++l) ray[l] = rays[l];
    const __m256i id = _mm256_load_si256((const __m256i*)ray);
    const __m256i in_packet = _mm256_cmpgt_epi32(_mm256_set1_epi32(lanes), iota);
#define LFDVR_LANES(field) _mm256_i32gather_ps(batch.field, id, 4)
    const __m256 q0x = LFDVR_LANES(q0x), q0y = LFDVR_LANES(q0y), q0z = LFDVR_LANES(q0z);
    const __m256 dqx = LFDVR_LANES(dqx), dqy = LFDVR_LANES(dqy), dqz = LFDVR_LANES(dqz);
    __m256 R = LFDVR_LANES(r), G = LFDVR_LANES(g), B = LFDVR_LANES(b), A = LFDVR_LANES(a);
#undef LFDVR_LANES
    const __m256i len = _mm256_and_si256(_mm256_i32gather_epi32(batch.len, id, 4), in_packet);
    int longest = 0;
    for (int l = 0; l < lanes; ++l) longest = batch.len[ray[l]] > longest ? batch.len[ray[l]] : longest;
    __m256i alive = in_packet;
    __m256i taken = _mm256_setzero_si256();
    const int* ks = batch.ks.data();
    const __m256i list = _mm256_mullo_epi32(id, _mm256_set1_epi32(batch.room));

    for (int n = 0; n < longest; ++n) {
        // Lanes with an n-th sample load voxels (whether terminated or not:
        // masking loads by termination would chain each step to the last).
        const __m256i has = _mm256_cmpgt_epi32(len, _mm256_set1_epi32(n));
        const __m256i live = _mm256_and_si256(has, alive);
        if (_mm256_testz_si256(live, live)) break;
        const __m256i k = _mm256_mask_i32gather_epi32(_mm256_setzero_si256(), ks,
                                                      _mm256_add_epi32(list, _mm256_set1_epi32(n)), has, 4);
        const __m256 kf = _mm256_cvtepi32_ps(k);
        // q(k) = q0 + (float)k * dq, as IndexRay::at.
        const __m256 qx = _mm256_add_ps(q0x, _mm256_mul_ps(kf, dqx));
        const __m256 qy = _mm256_add_ps(q0y, _mm256_mul_ps(kf, dqy));
        const __m256 qz = _mm256_add_ps(q0z, _mm256_mul_ps(kf, dqz));
        taken = _mm256_sub_epi32(taken, live);  // + 1 per live lane
        const __m256 v = smp.value(qx, qy, qz, _mm256_castsi256_ps(has));
        __m256i e4;
        __m256 f;
        smp.position(v, e4, f);
        const __m256 ca = smp.channel(3, e4, f);
        // Non-finite values and zero opacity are transparent.
        const __m256 visible = _mm256_and_ps(_mm256_and_ps(_mm256_castsi256_ps(live), smp.finite(v)),
                                             _mm256_cmp_ps(ca, zero, _CMP_GT_OQ));
        if (_mm256_testz_ps(visible, visible)) continue;
        // integrate_sample's compositing, in the visible lanes.
        const __m256 w = _mm256_mul_ps(_mm256_sub_ps(one, A), smp.opacity(ca));
        R = _mm256_blendv_ps(R, _mm256_add_ps(R, _mm256_mul_ps(w, smp.channel(0, e4, f))), visible);
        G = _mm256_blendv_ps(G, _mm256_add_ps(G, _mm256_mul_ps(w, smp.channel(1, e4, f))), visible);
        B = _mm256_blendv_ps(B, _mm256_add_ps(B, _mm256_mul_ps(w, smp.channel(2, e4, f))), visible);
        A = _mm256_blendv_ps(A, _mm256_add_ps(A, w), visible);
        // A lane stops at the sample that takes it to the ERT threshold.
        const __m256 ended = _mm256_and_ps(visible, _mm256_cmp_ps(A, ert, _CMP_NLT_UQ));
        alive = _mm256_andnot_si256(_mm256_castps_si256(ended), alive);
    }
    alignas(32) float r[8], g[8], bl[8], a[8];
    alignas(32) int counts[8];
    _mm256_store_ps(r, R), _mm256_store_ps(g, G), _mm256_store_ps(bl, B), _mm256_store_ps(a, A);
    _mm256_store_si256((__m256i*)counts, taken);
    i64 total = 0;
    for (int l = 0; l < lanes; ++l) {
        const int i = ray[l];
        batch.r[i] = r[l], batch.g[i] = g[l], batch.b[i] = bl[l], batch.a[i] = a[l];
        total += counts[l];
    }
    return total;
}

#else

// Never called: simd_params gives nullptr without AVX2.
bool integrate_run_avx2(const SimdRun&, const VoxelBlock<float>&, const IndexRay&, int, int, Rgba&, int&) {
    return false;
}
i64 sample_packet_avx2(const SimdRun&, const VoxelBlock<float>&, RayBatch&, const int*, int) { return 0; }
int list_samples_avx2(const ListParams&, const IndexRay&, int, int, int*) { return 0; }
int box_range_avx2(const PixelRays&, i64, int, V3, V3, float*, float*) { return 0; }

#endif

}  // namespace lfdvr
