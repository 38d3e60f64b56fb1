// Per-sample work: trilinear reconstruction, transfer function, opacity
// correction, headlight shading and the front-to-back compositing step.
#pragma once
#include "shared.h"

namespace lfdvr {

template <typename T>
LFDVR_HD float voxel(const VoxelBlock<T>& b, int i, int j, int k) {
    return load_voxel(b.data, (i64)(k - b.z0) * b.stride_z + (i64)(j - b.y0) * b.stride_y + (i - b.x0));
}

// Trilinear value at index-space q; the cell floor(q) is clamped to [0, n-2].
template <typename T>
LFDVR_HD float trilinear(const VoxelBlock<T>& b, const GridParams& g, V3 q) {
    int i = clampi((int)floorf(q.x), 0, g.nx - 2);
    int j = clampi((int)floorf(q.y), 0, g.ny - 2);
    int k = clampi((int)floorf(q.z), 0, g.nz - 2);
    float fx = q.x - (float)i, fy = q.y - (float)j, fz = q.z - (float)k;
    // One address for the cell, the corners at fixed offsets from it.
    const T* p = b.data + ((i64)(k - b.z0) * b.stride_z + (i64)(j - b.y0) * b.stride_y + (i - b.x0));
    const i64 sy = b.stride_y, sz = b.stride_z;
    float c000 = load_voxel(p, 0), c100 = load_voxel(p, 1);
    float c010 = load_voxel(p, sy), c110 = load_voxel(p, sy + 1);
    float c001 = load_voxel(p, sz), c101 = load_voxel(p, sz + 1);
    float c011 = load_voxel(p, sz + sy), c111 = load_voxel(p, sz + sy + 1);
    float c00 = c000 + fx * (c100 - c000), c10 = c010 + fx * (c110 - c010);
    float c01 = c001 + fx * (c101 - c001), c11 = c011 + fx * (c111 - c011);
    float c0 = c00 + fy * (c10 - c00), c1 = c01 + fy * (c11 - c01);
    return c0 + fz * (c1 - c0);
}

LFDVR_HD Rgba tf_lookup(const TFParams& tf, float v) {
    float u = clampf((v - tf.lo) * tf.inv_range, 0.0f, 1.0f);
    float x = u * (float)(tf.n - 1);
    int i = mini((int)floorf(x), tf.n - 2);
    float f = x - (float)i;
    const float* a = tf.table + 4 * i;
    const float* b = a + 4;
    Rgba c;
    c.r = a[0] + f * (b[0] - a[0]);
    c.g = a[1] + f * (b[1] - a[1]);
    c.b = a[2] + f * (b[2] - a[2]);
    c.a = a[3] + f * (b[3] - a[3]);
    return c;
}

// Gradient by central differences one voxel either way, positions clamped
// into the domain, divided by 2 * spacing (world units).
template <typename T>
LFDVR_HD V3 gradient(const VoxelBlock<T>& b, const GridParams& g, V3 q) {
    float hx = (float)(g.nx - 1), hy = (float)(g.ny - 1), hz = (float)(g.nz - 1);
    float gx = trilinear(b, g, v3(clampf(q.x + 1.0f, 0.0f, hx), q.y, q.z)) -
               trilinear(b, g, v3(clampf(q.x - 1.0f, 0.0f, hx), q.y, q.z));
    float gy = trilinear(b, g, v3(q.x, clampf(q.y + 1.0f, 0.0f, hy), q.z)) -
               trilinear(b, g, v3(q.x, clampf(q.y - 1.0f, 0.0f, hy), q.z));
    float gz = trilinear(b, g, v3(q.x, q.y, clampf(q.z + 1.0f, 0.0f, hz))) -
               trilinear(b, g, v3(q.x, q.y, clampf(q.z - 1.0f, 0.0f, hz)));
    return v3(gx / (2.0f * g.spacing.x), gy / (2.0f * g.spacing.y), gz / (2.0f * g.spacing.z));
}

LFDVR_HD unsigned float_bits(float f) {
    union {
        float f;
        unsigned u;
    } c;
    c.f = f;
    return c.u;
}
LFDVR_HD float bits_float(unsigned u) {
    union {
        unsigned u;
        float f;
    } c;
    c.u = u;
    return c.f;
}

// x^s for x in [0, 1] and s >= 0 (the specular power and the opacity
// correction): 2^(s log2 x) by short series in plain float operations,
// within 1.2e-7 of powf. Every backend computes the same bits with it (powf
// differs between libm, the GPU and any vector pow), so the CPU's SIMD
// kernels are bitwise its scalar ones; simd_kernels.inc repeats these
// operations in their order.
LFDVR_HD float unit_pow(float x, float s) {
    if (!(x > 0.0f)) return s == 0.0f ? 1.0f : 0.0f;
    // x = 2^e m, m in [sqrt(1/2), sqrt(2)); subnormals scaled up first.
    const bool tiny = x < 1.17549435e-38f;
    const float xn = tiny ? x * 16777216.0f : x;
    const unsigned b = float_bits(xn);
    float e = (float)((int)(b >> 23) - 127) - (tiny ? 24.0f : 0.0f);
    float m = bits_float((b & 0x007fffffu) | 0x3f800000u);
    if (m > 1.41421354f) {
        m = m * 0.5f;
        e = e + 1.0f;
    }
    // log2 m = (2 / ln 2) atanh(t), t = (m - 1) / (m + 1), |t| < 0.172.
    const float t = (m - 1.0f) / (m + 1.0f), t2 = t * t;
    // clang-format off: the series' coefficients read in order.
    const float l = t * (2.88539008f + t2 * (0.961796694f + t2 * (0.577078009f +
                    t2 * (0.412198573f + t2 * 0.320598877f))));
    // clang-format on
    const float y = s * (e + l);
    if (!(y >= -126.0f)) return 0.0f;  // below the smallest normal float
    // 2^y = 2^n 2^f, n the nearest integer, |f| <= 1/2.
    const float n = floorf(y + 0.5f), f = y - n;
    // clang-format off
    const float p = 1.0f + f * (0.693147182f + f * (0.240226507f + f * (0.0555041087f + f * (0.00961812911f +
                    f * (0.00133335581f + f * (0.000154035304f + f * 1.52527336e-05f))))));
    // clang-format on
    return p * bits_float((unsigned)((int)n + 127) << 23);
}

// Two-sided Blinn-Phong headlight: n.l = |g.d| / |g|, 1 where |g| = 0 or the
// gradient is not finite (a NaN voxel in the stencil).
LFDVR_HD void shade(const ShadingParams& s, V3 grad, V3 dir, Rgba& c) {
    float len = sqrtf(dot(grad, grad));
    float ndl = 1.0f;
    if (len > 0.0f && !not_finite(len)) ndl = minf(fabsf(dot(grad, dir)) / len, 1.0f);
    float spec = s.ks * unit_pow(ndl, s.shininess);
    float diff = s.ka + s.kd * ndl;
    c.r = clampf(c.r * diff + spec, 0.0f, 1.0f);
    c.g = clampf(c.g * diff + spec, 0.0f, 1.0f);
    c.b = clampf(c.b * diff + spec, 0.0f, 1.0f);
}

// alpha = 1 - (1 - a)^e for a step e times the TF's reference step. The
// default step (half the spacing) gives e = 1/2: sqrtf there, which is a few
// cycles where a power costs tens. Other steps take unit_pow, not powf: the
// same bits on every backend, so the CPU's SIMD kernels take any step (with
// powf they had to leave other exponents to the much slower scalar loops).
LFDVR_HD float opacity_correct(float a, float e) {
    if (e == 1.0f) return a;
    if (e == 0.5f) return 1.0f - sqrtf(1.0f - a);
    return 1.0f - unit_pow(1.0f - a, e);
}

// One sample at q into acc; returns false once the ray is terminated.
// Non-finite values (NaN/Inf voxels in the stencil) are transparent.
template <typename T>
LFDVR_HD bool integrate_sample(const VoxelBlock<T>& b, const GridParams& g, const TFParams& tf, const MarchParams& m,
                               V3 q, V3 dir, Rgba& acc) {
    float v = trilinear(b, g, q);
    if (not_finite(v)) return true;
    Rgba c = tf_lookup(tf, v);
    if (c.a <= 0.0f) return true;
    float alpha = opacity_correct(c.a, m.opacity_exponent);
    if (m.shading.enabled) shade(m.shading, gradient(b, g, q), dir, c);
    float w = (1.0f - acc.a) * alpha;
    acc.r += w * c.r;
    acc.g += w * c.g;
    acc.b += w * c.b;
    acc.a += w;
    return acc.a < m.ert;
}

}  // namespace lfdvr
