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

__attribute__((target("avx2"))) int list_samples_avx2(const LeafMask& m, const IndexRay& r, int k0, int k1, int* out) {
    const __m256i iota = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
    if (!m.empty) {
        for (int k = k0; k < k1; k += 8)
            _mm256_storeu_si256((__m256i*)(out + (k - k0)), _mm256_add_epi32(_mm256_set1_epi32(k), iota));
        return k1 - k0;
    }
    const __m256 q0x = _mm256_set1_ps(r.q0.x), q0y = _mm256_set1_ps(r.q0.y), q0z = _mm256_set1_ps(r.q0.z);
    const __m256 dqx = _mm256_set1_ps(r.dq.x), dqy = _mm256_set1_ps(r.dq.y), dqz = _mm256_set1_ps(r.dq.z);
    // region_index(c, leaf, count) of each axis, as march_leaves computes it.
    const float inv = exact_inverse((float)m.leaf);
    const __m256 scale = _mm256_set1_ps(inv), size = _mm256_set1_ps((float)m.leaf);
    const __m256i hix = _mm256_set1_epi32(m.nx - 1), hiy = _mm256_set1_epi32(m.ny - 1),
                  hiz = _mm256_set1_epi32(m.nz - 1), nx = _mm256_set1_epi32(m.nx), ny = _mm256_set1_epi32(m.ny);
    const __m256i zero_i = _mm256_setzero_si256(), byte = _mm256_set1_epi32(0xff);
    int n = 0;
    for (int k = k0; k < k1; k += 8) {
        const __m256i kv = _mm256_add_epi32(_mm256_set1_epi32(k), iota);
        const __m256i in_run = _mm256_cmpgt_epi32(_mm256_set1_epi32(k1), kv);
        const __m256 kf = _mm256_cvtepi32_ps(kv);
        const __m256 qx = _mm256_add_ps(q0x, _mm256_mul_ps(kf, dqx));
        const __m256 qy = _mm256_add_ps(q0y, _mm256_mul_ps(kf, dqy));
        const __m256 qz = _mm256_add_ps(q0z, _mm256_mul_ps(kf, dqz));
        const __m256 sx = inv != 0.0f ? _mm256_mul_ps(qx, scale) : _mm256_div_ps(qx, size);
        const __m256 sy = inv != 0.0f ? _mm256_mul_ps(qy, scale) : _mm256_div_ps(qy, size);
        const __m256 sz = inv != 0.0f ? _mm256_mul_ps(qz, scale) : _mm256_div_ps(qz, size);
        const __m256i lx = _mm256_min_epi32(floor_to_int8(sx), hix);
        const __m256i ly = _mm256_min_epi32(floor_to_int8(sy), hiy);
        const __m256i lz = _mm256_min_epi32(floor_to_int8(sz), hiz);
        const __m256i id = _mm256_add_epi32(_mm256_mullo_epi32(_mm256_add_epi32(_mm256_mullo_epi32(lz, ny), ly), nx), lx);
        const __m256i flag = _mm256_and_si256(
            _mm256_mask_i32gather_epi32(zero_i, (const int*)m.empty, id, in_run, 1), byte);
        const __m256i keep = _mm256_andnot_si256(_mm256_cmpgt_epi32(flag, zero_i), in_run);
        const int bits = _mm256_movemask_ps(_mm256_castsi256_ps(keep));
        const __m256i perm = _mm256_load_si256((const __m256i*)compress_table.index[bits]);
        _mm256_storeu_si256((__m256i*)(out + n), _mm256_permutevar8x32_epi32(kv, perm));
        n += __builtin_popcount((unsigned)bits);
    }
    return n;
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
int list_samples_avx2(const LeafMask&, const IndexRay&, int, int, int*) { return 0; }

#endif

}  // namespace lfdvr
