// The vector operations of the SIMD kernels (simd_kernels.inc), for two
// instruction sets: AVX2 (8 lanes, masks as vectors) and AVX-512 (16 lanes,
// mask registers). Each set is compiled for its own target, so this file
// builds for any x86-64 CPU; the dispatch (simd_run.cpp) calls a set only
// where the CPU has it. Every operation is the IEEE one the scalar kernels
// use (no fused multiply-adds; min/max as minf/maxf: a < b ? a : b).
#pragma once
#include <immintrin.h>

#include "device.h"

#define LFDVR_OPS static __attribute__((always_inline)) inline

namespace lfdvr {

#pragma GCC push_options
#pragma GCC target("avx2")

struct Avx2Ops {
    static constexpr int W = 8;
    using F = __m256;
    using I = __m256i;
    using M = __m256i;  // all ones in the lanes that are set

    LFDVR_OPS F f(float v) { return _mm256_set1_ps(v); }
    LFDVR_OPS I i(int v) { return _mm256_set1_epi32(v); }
    LFDVR_OPS I iota() { return _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7); }
    LFDVR_OPS F add(F a, F b) { return _mm256_add_ps(a, b); }
    LFDVR_OPS F sub(F a, F b) { return _mm256_sub_ps(a, b); }
    LFDVR_OPS F mul(F a, F b) { return _mm256_mul_ps(a, b); }
    LFDVR_OPS F div(F a, F b) { return _mm256_div_ps(a, b); }
    LFDVR_OPS F sqrt(F a) { return _mm256_sqrt_ps(a); }
    LFDVR_OPS F min(F a, F b) { return _mm256_min_ps(a, b); }  // a < b ? a : b
    LFDVR_OPS F max(F a, F b) { return _mm256_max_ps(a, b); }  // a > b ? a : b
    LFDVR_OPS F abs(F a) { return _mm256_and_ps(a, _mm256_castsi256_ps(_mm256_set1_epi32(0x7fffffff))); }
    LFDVR_OPS F to_f(I a) { return _mm256_cvtepi32_ps(a); }
    LFDVR_OPS I floor_i(F a) { return _mm256_cvttps_epi32(_mm256_floor_ps(a)); }
    LFDVR_OPS I add(I a, I b) { return _mm256_add_epi32(a, b); }
    LFDVR_OPS I sub(I a, I b) { return _mm256_sub_epi32(a, b); }
    LFDVR_OPS I mul(I a, I b) { return _mm256_mullo_epi32(a, b); }
    LFDVR_OPS I min(I a, I b) { return _mm256_min_epi32(a, b); }
    LFDVR_OPS I max(I a, I b) { return _mm256_max_epi32(a, b); }
    LFDVR_OPS I shl3(I a) { return _mm256_slli_epi32(a, 3); }
    LFDVR_OPS I shl16(I a) { return _mm256_slli_epi32(a, 16); }
    // Per lane lo16(a) * lo16(b) + hi16(a) * hi16(b), signed 16-bit halves.
    LFDVR_OPS I madd16(I a, I b) { return _mm256_madd_epi16(a, b); }
    // Bits: the float's bits as an integer and back, shifts by the mantissa width.
    LFDVR_OPS I as_int(F a) { return _mm256_castps_si256(a); }
    LFDVR_OPS F as_float(I a) { return _mm256_castsi256_ps(a); }
    LFDVR_OPS I shr23(I a) { return _mm256_srli_epi32(a, 23); }
    LFDVR_OPS I shl23(I a) { return _mm256_slli_epi32(a, 23); }
    LFDVR_OPS I bit_and(I a, I b) { return _mm256_and_si256(a, b); }
    LFDVR_OPS I bit_or(I a, I b) { return _mm256_or_si256(a, b); }
    // Comparisons (ordered: false where a NaN is involved).
    LFDVR_OPS M lt(F a, F b) { return _mm256_castps_si256(_mm256_cmp_ps(a, b, _CMP_LT_OQ)); }
    LFDVR_OPS M le(F a, F b) { return _mm256_castps_si256(_mm256_cmp_ps(a, b, _CMP_LE_OQ)); }
    LFDVR_OPS M gt(F a, F b) { return _mm256_castps_si256(_mm256_cmp_ps(a, b, _CMP_GT_OQ)); }
    LFDVR_OPS M ge(F a, F b) { return _mm256_castps_si256(_mm256_cmp_ps(a, b, _CMP_GE_OQ)); }
    LFDVR_OPS M eq(F a, F b) { return _mm256_castps_si256(_mm256_cmp_ps(a, b, _CMP_EQ_OQ)); }
    LFDVR_OPS M not_lt(F a, F b) { return _mm256_castps_si256(_mm256_cmp_ps(a, b, _CMP_NLT_UQ)); }
    LFDVR_OPS M lt(I a, I b) { return _mm256_cmpgt_epi32(b, a); }
    LFDVR_OPS M eq(I a, I b) { return _mm256_cmpeq_epi32(a, b); }
    LFDVR_OPS M both(M a, M b) { return _mm256_and_si256(a, b); }
    LFDVR_OPS M either(M a, M b) { return _mm256_or_si256(a, b); }
    LFDVR_OPS M but_not(M a, M b) { return _mm256_andnot_si256(b, a); }  // a and not b
    LFDVR_OPS M none_set() { return _mm256_setzero_si256(); }
    LFDVR_OPS M first(int n) { return _mm256_cmpgt_epi32(_mm256_set1_epi32(n), iota()); }
    LFDVR_OPS bool any(M m) { return !_mm256_testz_si256(m, m); }
    LFDVR_OPS unsigned bits(M m) { return (unsigned)_mm256_movemask_ps(_mm256_castsi256_ps(m)); }
    LFDVR_OPS F select(M m, F a, F b) { return _mm256_blendv_ps(a, b, _mm256_castsi256_ps(m)); }  // m ? b : a
    LFDVR_OPS I select(M m, I a, I b) { return _mm256_blendv_epi8(a, b, m); }
    LFDVR_OPS I count(I n, M m) { return _mm256_sub_epi32(n, m); }  // + 1 where m
    // Gathers; a masked one reads nothing outside its mask and gives 0 there.
    LFDVR_OPS F gather(const float* base, I idx) { return _mm256_i32gather_ps(base, idx, 4); }
    // base[idx] and base[idx + 1] in the lanes of m (0 elsewhere), as one
    // 64-bit load per lane rather than two gathers: AVX2 gathers cost by the
    // element (on a Zen 3, for one), so the 8 loads and 6 shuffles beat two
    // gathers of 8. Lanes outside m read base[0] and base[1].
    LFDVR_OPS void gather_pair(M m, const float* base, I idx, F& lo, F& hi) {
        alignas(32) int e[8];
        _mm256_store_si256((__m256i*)e, _mm256_and_si256(idx, m));
        pairs(base, e, _mm256_castsi256_ps(m), lo, hi);
    }
    // The cell's 8 corners in the lanes of m (0 elsewhere): its rows at
    // cell, + sy, + sz and + sy + sz, each an x-pair (c[2r], c[2r + 1]).
    // Lanes outside m read the block's first cell.
    LFDVR_OPS void corners(M m, const float* base, I cell, int sy, int sz, F* c) {
        alignas(32) int e[8];
        _mm256_store_si256((__m256i*)e, _mm256_and_si256(cell, m));
        const F fm = _mm256_castsi256_ps(m);
        pairs(base, e, fm, c[0], c[1]);
        pairs(base + sy, e, fm, c[2], c[3]);
        pairs(base + sz, e, fm, c[4], c[5]);
        pairs(base + sy + sz, e, fm, c[6], c[7]);
    }
    // The cell's rows as corners() reads them, each from x - 1 to x + 2
    // (r[4 row + 0 .. 3]): the gradient's x-shifted values lie in the same
    // rows, so a row takes one 16-byte load per lane and a 4 x 4 transpose
    // where two pairs cost two. Lanes outside m read around the block's first
    // cell and give 0. Reads a float either side of the block (the pool is
    // padded: kPoolPad).
    LFDVR_OPS void corner_quads(M m, const float* base, I cell, int sy, int sz, F* r) {
        alignas(32) int e[8];
        _mm256_store_si256((__m256i*)e, _mm256_and_si256(cell, m));
        const F fm = _mm256_castsi256_ps(m);
        quads(base - 1, e, fm, r);
        quads(base - 1 + sy, e, fm, r + 4);
        quads(base - 1 + sz, e, fm, r + 8);
        quads(base - 1 + sy + sz, e, fm, r + 12);
    }
    // Lane l's 4 floats at base + e[l] as r[0 .. 3] of the 8 lanes, masked by fm.
    LFDVR_OPS void quads(const float* base, const int* e, F fm, F* r) {
        auto two = [&](int a, int b) {  // lane a's 4 floats, then lane b's
            return _mm256_insertf128_ps(_mm256_castps128_ps256(_mm_loadu_ps(base + e[a])), _mm_loadu_ps(base + e[b]),
                                        1);
        };
        const F a = two(0, 4), b = two(1, 5), c = two(2, 6), d = two(3, 7);
        const F ab0 = _mm256_unpacklo_ps(a, b), ab1 = _mm256_unpackhi_ps(a, b);
        const F cd0 = _mm256_unpacklo_ps(c, d), cd1 = _mm256_unpackhi_ps(c, d);
        r[0] = _mm256_and_ps(_mm256_shuffle_ps(ab0, cd0, _MM_SHUFFLE(1, 0, 1, 0)), fm);
        r[1] = _mm256_and_ps(_mm256_shuffle_ps(ab0, cd0, _MM_SHUFFLE(3, 2, 3, 2)), fm);
        r[2] = _mm256_and_ps(_mm256_shuffle_ps(ab1, cd1, _MM_SHUFFLE(1, 0, 1, 0)), fm);
        r[3] = _mm256_and_ps(_mm256_shuffle_ps(ab1, cd1, _MM_SHUFFLE(3, 2, 3, 2)), fm);
    }
    // The x-pairs of the 8 rows at cell + rows[r] (c[2r], c[2r + 1]), one
    // copy of the indices for all: lanes outside m (not empty) read the
    // first lane of m's rows instead (values they do not use).
    LFDVR_OPS void rows_at(M m, const float* base, I cell, const int* rows, F* c) {
        const int first = __builtin_ctz(bits(m));
        const I own = _mm256_permutevar8x32_epi32(cell, _mm256_set1_epi32(first));
        alignas(32) int e[8];
        _mm256_store_si256((__m256i*)e, _mm256_blendv_epi8(own, cell, m));
        const F all = _mm256_castsi256_ps(_mm256_set1_epi32(-1));
        for (int r = 0; r < 8; ++r) pairs(base + rows[r], e, all, c[2 * r], c[2 * r + 1]);
    }
    // The x-pairs of two rows at `at` and at + across (c[0], c[1] and c[2],
    // c[3]) in the lanes of m, one store of the indices for both. Lanes
    // outside m read the block's first cell.
    LFDVR_OPS void row_pairs(M m, const float* base, I at, int across, F* c) {
        alignas(32) int e[8];
        _mm256_store_si256((__m256i*)e, _mm256_and_si256(at, m));
        const F fm = _mm256_castsi256_ps(m);
        pairs(base, e, fm, c[0], c[1]);
        pairs(base + across, e, fm, c[2], c[3]);
    }
    // Lane l's pair at base + e[l], split into lo and hi and masked by fm.
    LFDVR_OPS void pairs(const float* base, const int* e, F fm, F& lo, F& hi) {
        auto two = [&](int a, int b) {  // lanes a and b as [a a+1 b b+1]
            return _mm_loadh_pd(_mm_castsi128_pd(_mm_loadu_si64(base + e[a])), (const double*)(base + e[b]));
        };
        const F y0 = _mm256_castpd_ps(_mm256_insertf128_pd(_mm256_castpd128_pd256(two(0, 1)), two(4, 5), 1));
        const F y1 = _mm256_castpd_ps(_mm256_insertf128_pd(_mm256_castpd128_pd256(two(2, 3)), two(6, 7), 1));
        lo = _mm256_and_ps(_mm256_shuffle_ps(y0, y1, _MM_SHUFFLE(2, 0, 2, 0)), fm);
        hi = _mm256_and_ps(_mm256_shuffle_ps(y0, y1, _MM_SHUFFLE(3, 1, 3, 1)), fm);
    }
    LFDVR_OPS I gather(M m, const int* base, I idx) {
        return _mm256_mask_i32gather_epi32(_mm256_setzero_si256(), base, idx, m, 4);
    }
    LFDVR_OPS I gather(const int* base, I idx) { return _mm256_i32gather_epi32(base, idx, 4); }
    // u8 flags at base[idx], read 32 bits at a time (base is padded by 3 bytes).
    LFDVR_OPS I gather_u8(M m, const u8* base, I idx) {
        return _mm256_and_si256(_mm256_mask_i32gather_epi32(_mm256_setzero_si256(), (const int*)base, idx, m, 1),
                                _mm256_set1_epi32(0xff));
    }
    // 512 bits (LeafBits) as two registers, and whether bit id (0..511) of
    // them is set, in the lanes of m (any id elsewhere).
    struct Bits {
        __m256i lo, hi;
    };
    LFDVR_OPS Bits load_bits(const unsigned* b) {
        return {_mm256_loadu_si256((const __m256i*)b), _mm256_loadu_si256((const __m256i*)(b + 8))};
    }
    LFDVR_OPS M test_bit(M m, const Bits& b, I id) {
        const I w = _mm256_srli_epi32(id, 5);
        const __m256 lo = _mm256_castsi256_ps(_mm256_permutevar8x32_epi32(b.lo, w));
        const __m256 hi = _mm256_castsi256_ps(_mm256_permutevar8x32_epi32(b.hi, w));
        const I word = _mm256_castps_si256(_mm256_blendv_ps(lo, hi, _mm256_castsi256_ps(_mm256_slli_epi32(w, 28))));
        const I one = _mm256_set1_epi32(1);
        const I bit = _mm256_and_si256(_mm256_srlv_epi32(word, _mm256_and_si256(id, _mm256_set1_epi32(31))), one);
        return _mm256_and_si256(m, _mm256_cmpeq_epi32(bit, one));
    }
    LFDVR_OPS F load(const float* p) { return _mm256_loadu_ps(p); }
    LFDVR_OPS I load(const int* p) { return _mm256_loadu_si256((const __m256i*)p); }
    LFDVR_OPS void store(float* p, F v) { _mm256_storeu_ps(p, v); }
    LFDVR_OPS void store(int* p, I v) { _mm256_storeu_si256((__m256i*)p, v); }
    // Each lane's 8 floats at t + e8 (e8 a multiple of 8: one entry of the
    // table's pairs, 4 channels of 2 values) as channel c's lower and upper
    // values lo[c], hi[c] of the 8 lanes: 8 loads of 32 bytes and an 8 x 8
    // transpose (24 shuffles) instead of 8 gathers of 8.
    LFDVR_OPS void table_rows(const float* t, I e8, F* lo, F* hi) {
        alignas(32) int e[8];
        _mm256_store_si256((__m256i*)e, e8);
        F u[8];  // u[2j], u[2j + 1]: lanes 2j and 2j + 1 interleaved
        for (int j = 0; j < 4; ++j) {
            const F a = _mm256_loadu_ps(t + e[2 * j]), b = _mm256_loadu_ps(t + e[2 * j + 1]);
            u[2 * j] = _mm256_unpacklo_ps(a, b), u[2 * j + 1] = _mm256_unpackhi_ps(a, b);
        }
        F s[8];  // s[4h + k]: floats k and k + 4 of lanes 4h .. 4h + 3
        for (int h = 0; h < 2; ++h) {
            const F* v = u + 4 * h;
            s[4 * h + 0] = _mm256_shuffle_ps(v[0], v[2], _MM_SHUFFLE(1, 0, 1, 0));
            s[4 * h + 1] = _mm256_shuffle_ps(v[0], v[2], _MM_SHUFFLE(3, 2, 3, 2));
            s[4 * h + 2] = _mm256_shuffle_ps(v[1], v[3], _MM_SHUFFLE(1, 0, 1, 0));
            s[4 * h + 3] = _mm256_shuffle_ps(v[1], v[3], _MM_SHUFFLE(3, 2, 3, 2));
        }
        F col[8];  // col[k]: float k of every lane
        for (int k = 0; k < 4; ++k) {
            col[k] = _mm256_permute2f128_ps(s[k], s[4 + k], 0x20);
            col[k + 4] = _mm256_permute2f128_ps(s[k], s[4 + k], 0x31);
        }
        for (int c = 0; c < 4; ++c) lo[c] = col[2 * c], hi[c] = col[2 * c + 1];
    }
};

#pragma GCC pop_options

#pragma GCC push_options
#pragma GCC target("avx512f,avx512bw")

struct Avx512Ops {
    static constexpr int W = 16;
    using F = __m512;
    using I = __m512i;
    using M = __mmask16;

    LFDVR_OPS F f(float v) { return _mm512_set1_ps(v); }
    LFDVR_OPS I i(int v) { return _mm512_set1_epi32(v); }
    LFDVR_OPS I iota() { return _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15); }
    LFDVR_OPS F add(F a, F b) { return _mm512_add_ps(a, b); }
    LFDVR_OPS F sub(F a, F b) { return _mm512_sub_ps(a, b); }
    LFDVR_OPS F mul(F a, F b) { return _mm512_mul_ps(a, b); }
    LFDVR_OPS F div(F a, F b) { return _mm512_div_ps(a, b); }
    LFDVR_OPS F sqrt(F a) { return _mm512_sqrt_ps(a); }
    LFDVR_OPS F min(F a, F b) { return _mm512_min_ps(a, b); }  // a < b ? a : b
    LFDVR_OPS F max(F a, F b) { return _mm512_max_ps(a, b); }  // a > b ? a : b
    LFDVR_OPS F abs(F a) {
        return _mm512_castsi512_ps(_mm512_and_epi32(_mm512_castps_si512(a), _mm512_set1_epi32(0x7fffffff)));
    }
    LFDVR_OPS F to_f(I a) { return _mm512_cvtepi32_ps(a); }
    // One conversion rounding down: floorf then the truncation, the same
    // integers (and the same 0x80000000 for NaN and out of range).
    LFDVR_OPS I floor_i(F a) { return _mm512_cvt_roundps_epi32(a, _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC); }
    LFDVR_OPS I add(I a, I b) { return _mm512_add_epi32(a, b); }
    LFDVR_OPS I sub(I a, I b) { return _mm512_sub_epi32(a, b); }
    LFDVR_OPS I mul(I a, I b) { return _mm512_mullo_epi32(a, b); }
    LFDVR_OPS I min(I a, I b) { return _mm512_min_epi32(a, b); }
    LFDVR_OPS I max(I a, I b) { return _mm512_max_epi32(a, b); }
    LFDVR_OPS I shl3(I a) { return _mm512_slli_epi32(a, 3); }
    LFDVR_OPS I shl16(I a) { return _mm512_slli_epi32(a, 16); }
    LFDVR_OPS I madd16(I a, I b) { return _mm512_madd_epi16(a, b); }
    LFDVR_OPS I as_int(F a) { return _mm512_castps_si512(a); }
    LFDVR_OPS F as_float(I a) { return _mm512_castsi512_ps(a); }
    LFDVR_OPS I shr23(I a) { return _mm512_srli_epi32(a, 23); }
    LFDVR_OPS I shl23(I a) { return _mm512_slli_epi32(a, 23); }
    LFDVR_OPS I bit_and(I a, I b) { return _mm512_and_epi32(a, b); }
    LFDVR_OPS I bit_or(I a, I b) { return _mm512_or_epi32(a, b); }
    LFDVR_OPS M lt(F a, F b) { return _mm512_cmp_ps_mask(a, b, _CMP_LT_OQ); }
    LFDVR_OPS M le(F a, F b) { return _mm512_cmp_ps_mask(a, b, _CMP_LE_OQ); }
    LFDVR_OPS M gt(F a, F b) { return _mm512_cmp_ps_mask(a, b, _CMP_GT_OQ); }
    LFDVR_OPS M ge(F a, F b) { return _mm512_cmp_ps_mask(a, b, _CMP_GE_OQ); }
    LFDVR_OPS M eq(F a, F b) { return _mm512_cmp_ps_mask(a, b, _CMP_EQ_OQ); }
    LFDVR_OPS M not_lt(F a, F b) { return _mm512_cmp_ps_mask(a, b, _CMP_NLT_UQ); }
    LFDVR_OPS M lt(I a, I b) { return _mm512_cmplt_epi32_mask(a, b); }
    LFDVR_OPS M eq(I a, I b) { return _mm512_cmpeq_epi32_mask(a, b); }
    LFDVR_OPS M both(M a, M b) { return (M)(a & b); }
    LFDVR_OPS M either(M a, M b) { return (M)(a | b); }
    LFDVR_OPS M but_not(M a, M b) { return (M)(a & ~b); }
    LFDVR_OPS M none_set() { return 0; }
    LFDVR_OPS M first(int n) { return (M)(n >= 16 ? 0xffff : (1u << n) - 1); }
    LFDVR_OPS bool any(M m) { return m != 0; }
    LFDVR_OPS unsigned bits(M m) { return m; }
    LFDVR_OPS F select(M m, F a, F b) { return _mm512_mask_blend_ps(m, a, b); }  // m ? b : a
    LFDVR_OPS I select(M m, I a, I b) { return _mm512_mask_blend_epi32(m, a, b); }
    LFDVR_OPS I count(I n, M m) { return _mm512_mask_add_epi32(n, m, n, _mm512_set1_epi32(1)); }
    LFDVR_OPS F gather(const float* base, I idx) { return _mm512_i32gather_ps(idx, base, 4); }
    // base[idx] and base[idx + 1] in the lanes of m: one 64-bit load per
    // lane (two gathers of eight), split into the two values.
    LFDVR_OPS void gather_pair(M m, const float* base, I idx, F& lo, F& hi) {
        const __m512 a = _mm512_castsi512_ps(_mm512_mask_i32gather_epi64(_mm512_setzero_si512(), (__mmask8)(m & 0xff),
                                                                         _mm512_castsi512_si256(idx), base, 4));
        const __m512 b = _mm512_castsi512_ps(_mm512_mask_i32gather_epi64(_mm512_setzero_si512(), (__mmask8)(m >> 8),
                                                                         _mm512_extracti64x4_epi64(idx, 1), base, 4));
        const __m512i even = _mm512_setr_epi32(0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30);
        lo = _mm512_permutex2var_ps(a, even, b);
        hi = _mm512_permutex2var_ps(a, _mm512_add_epi32(even, _mm512_set1_epi32(1)), b);
    }
    // The cell's 8 corners in the lanes of m (0 elsewhere): its rows at
    // cell, + sy, + sz and + sy + sz, each an x-pair (c[2r], c[2r + 1]).
    LFDVR_OPS void corners(M m, const float* base, I cell, int sy, int sz, F* c) {
        gather_pair(m, base, cell, c[0], c[1]);
        gather_pair(m, base, add(cell, i(sy)), c[2], c[3]);
        gather_pair(m, base, add(cell, i(sz)), c[4], c[5]);
        gather_pair(m, base, add(cell, i(sy + sz)), c[6], c[7]);
    }
    // The cell's rows, each from x - 1 to x + 2 (r[4 row + 0 .. 3]), in the
    // lanes of m (0 elsewhere): two pair gathers a row, where the centre and
    // the two x-shifted values gather three. Reads a float either side of
    // the block (the pool is padded: kPoolPad).
    LFDVR_OPS void corner_quads(M m, const float* base, I cell, int sy, int sz, F* r) {
        const int row[4] = {0, sy, sz, sy + sz};
        for (int k = 0; k < 4; ++k) {
            const I at = add(cell, i(row[k]));
            gather_pair(m, base - 1, at, r[4 * k], r[4 * k + 1]);
            gather_pair(m, base + 1, at, r[4 * k + 2], r[4 * k + 3]);
        }
    }
    // The x-pairs of the 8 rows at cell + rows[r] (c[2r], c[2r + 1]) in the lanes of m.
    LFDVR_OPS void rows_at(M m, const float* base, I cell, const int* rows, F* c) {
        for (int r = 0; r < 8; ++r) gather_pair(m, base + rows[r], cell, c[2 * r], c[2 * r + 1]);
    }
    // The x-pairs of two rows at `at` and at + across, in the lanes of m.
    LFDVR_OPS void row_pairs(M m, const float* base, I at, int across, F* c) {
        gather_pair(m, base, at, c[0], c[1]);
        gather_pair(m, base, add(at, i(across)), c[2], c[3]);
    }
    LFDVR_OPS I gather(M m, const int* base, I idx) {
        return _mm512_mask_i32gather_epi32(_mm512_setzero_si512(), m, idx, base, 4);
    }
    LFDVR_OPS I gather(const int* base, I idx) { return _mm512_i32gather_epi32(idx, base, 4); }
    LFDVR_OPS I gather_u8(M m, const u8* base, I idx) {
        return _mm512_and_epi32(_mm512_mask_i32gather_epi32(_mm512_setzero_si512(), m, idx, base, 1),
                                _mm512_set1_epi32(0xff));
    }
    // 512 bits (LeafBits) in a register, and whether bit id (0..511) of it
    // is set, in the lanes of m (any id elsewhere).
    using Bits = __m512i;
    LFDVR_OPS Bits load_bits(const unsigned* b) { return _mm512_loadu_si512(b); }
    LFDVR_OPS M test_bit(M m, Bits b, I id) {
        const I word = _mm512_permutexvar_epi32(_mm512_srli_epi32(id, 5), b);
        const I bit = _mm512_srlv_epi32(word, _mm512_and_epi32(id, _mm512_set1_epi32(31)));
        return _mm512_mask_test_epi32_mask(m, bit, _mm512_set1_epi32(1));
    }
    LFDVR_OPS F load(const float* p) { return _mm512_loadu_ps(p); }
    LFDVR_OPS I load(const int* p) { return _mm512_loadu_si512(p); }
    LFDVR_OPS void store(float* p, F v) { _mm512_storeu_ps(p, v); }
    LFDVR_OPS void store(int* p, I v) { _mm512_storeu_si512(p, v); }
    // Each lane's 8 floats at t + e8 (e8 a multiple of 8: one entry of the
    // table's pairs, 4 channels of 2 values) as channel c's lower and upper
    // values lo[c], hi[c] of the 16 lanes: 16 loads of 32 bytes and a
    // transpose, at about half the cost of the 8 gathers of 8 pairs the
    // four channels take otherwise (a gather costs the same whatever its mask).
    LFDVR_OPS void table_rows(const float* t, I e8, F* lo, F* hi) {
        alignas(64) int e[16];
        _mm512_store_si512(e, e8);
        __m512d r[8];  // r[j]: lanes 2j and 2j + 1, each as 4 pairs (one per channel)
        for (int j = 0; j < 8; ++j)
            r[j] = _mm512_insertf64x4(_mm512_castpd256_pd512(_mm256_loadu_pd((const double*)(t + e[2 * j]))),
                                      _mm256_loadu_pd((const double*)(t + e[2 * j + 1])), 1);
        const __m512i c01 = _mm512_setr_epi64(0, 1, 4, 5, 8, 9, 12, 13),
                      c23 = _mm512_setr_epi64(2, 3, 6, 7, 10, 11, 14, 15);
        const __m512i even = _mm512_setr_epi64(0, 2, 4, 6, 8, 10, 12, 14),
                      odd = _mm512_setr_epi64(1, 3, 5, 7, 9, 11, 13, 15);
        __m512d q[2][4];  // q[h][c]: channel c's pair of lanes 8h .. 8h + 7
        for (int h = 0; h < 2; ++h) {
            const __m512d* g = r + 4 * h;
            const __m512d x01 = _mm512_permutex2var_pd(g[0], c01, g[1]), x23 = _mm512_permutex2var_pd(g[0], c23, g[1]);
            const __m512d y01 = _mm512_permutex2var_pd(g[2], c01, g[3]), y23 = _mm512_permutex2var_pd(g[2], c23, g[3]);
            q[h][0] = _mm512_permutex2var_pd(x01, even, y01), q[h][1] = _mm512_permutex2var_pd(x01, odd, y01);
            q[h][2] = _mm512_permutex2var_pd(x23, even, y23), q[h][3] = _mm512_permutex2var_pd(x23, odd, y23);
        }
        const __m512i lo_of = _mm512_setr_epi32(0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30);
        const __m512i hi_of = _mm512_add_epi32(lo_of, _mm512_set1_epi32(1));
        for (int c = 0; c < 4; ++c) {
            lo[c] = _mm512_permutex2var_ps(_mm512_castpd_ps(q[0][c]), lo_of, _mm512_castpd_ps(q[1][c]));
            hi[c] = _mm512_permutex2var_ps(_mm512_castpd_ps(q[0][c]), hi_of, _mm512_castpd_ps(q[1][c]));
        }
    }
};

#pragma GCC pop_options

}  // namespace lfdvr

#undef LFDVR_OPS
