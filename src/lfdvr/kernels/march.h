// Rays and ray segments. Samples sit at t_k = k * step along each ray; a
// region of the domain (the whole domain, a brick, an octree node) owns the
// samples whose index-space point q(k) falls in it. Every renderer computes
// q(k) with the same function and tests ownership per sample, so naive,
// octree and bricked renderers take exactly the same samples.
#pragma once
#include "sample.h"

namespace lfdvr {

// Origin and unit direction of pixel (x, y) of view (i, j): the camera sits
// on the rig plane and aims at that pixel's point of the shared window.
LFDVR_HD void view_ray(const CameraParams& c, int i, int j, int x, int y, V3& origin, V3& dir) {
    float ox = ((float)i - 0.5f * (float)(c.nu - 1)) * c.bx;
    float oy = -((float)j - 0.5f * (float)(c.nv - 1)) * c.by;
    float a = (2.0f * ((float)x + 0.5f) / (float)c.width - 1.0f) * c.half_w;
    float b = (1.0f - 2.0f * ((float)y + 0.5f) / (float)c.height) * c.half_h;
    origin = c.center + ox * c.right + oy * c.up;
    // The window point minus the camera position, without cancellation.
    dir = normalize(c.focus * c.forward + (a - ox) * c.right + (b - oy) * c.up);
}

// A ray in index space, advanced one sample at a time: q(k) = q0 + k * dq.
struct IndexRay {
    V3 q0, dq;
    V3 inv_dq;  // 1 / dq per axis (0 where dq = 0): ray-box estimates multiply
    V3 dir;     // world direction (shading)
    LFDVR_HD V3 at(int k) const { return q0 + (float)k * dq; }
};

LFDVR_HD float flush_tiny(float v) { return fabsf(v) < 1e-30f ? 0.0f : v; }
LFDVR_HD float inverse_or_zero(float v) { return v == 0.0f ? 0.0f : 1.0f / v; }

LFDVR_HD IndexRay index_ray(const GridParams& g, const MarchParams& m, V3 origin, V3 dir) {
    IndexRay r;
    r.q0 = mul(origin - g.origin, g.inv_spacing);
    r.dq = m.step * mul(dir, g.inv_spacing);
    // A component too small to invert finitely is exactly parallel (it moves
    // q by < 1e-20 over any ray); the same for every renderer.
    r.dq = v3(flush_tiny(r.dq.x), flush_tiny(r.dq.y), flush_tiny(r.dq.z));
    r.inv_dq = v3(inverse_or_zero(r.dq.x), inverse_or_zero(r.dq.y), inverse_or_zero(r.dq.z));
    r.dir = dir;
    return r;
}

// A fraction of a step in [0, 1), fixed per pixel (view, x, y): with jitter
// on, ray samples sit at t = (k + j) * step instead of k * step, which turns
// the wood-grain rings of view-aligned sampling into fine noise. An integer
// hash, so that every renderer and backend gives each ray the same offset.
LFDVR_HD float ray_jitter(int view, int x, int y) {
    unsigned h = (unsigned)view * 0x9E3779B1u ^ (unsigned)x * 0x85EBCA77u ^ (unsigned)y * 0xC2B2AE3Du;
    h ^= h >> 16;
    h *= 0x7FEB352Du;
    h ^= h >> 15;
    h *= 0x846CA68Bu;
    h ^= h >> 16;
    return (float)(h >> 8) * (1.0f / 16777216.0f);  // 24 bits: exact in float
}

// Moves the ray's first sample by j of a step along it.
LFDVR_HD void jitter_ray(IndexRay& r, float j) { r.q0 = r.q0 + j * r.dq; }

LFDVR_HD bool in_domain(const GridParams& g, V3 q) {
    return q.x >= 0.0f && q.y >= 0.0f && q.z >= 0.0f && q.x <= (float)(g.nx - 1) && q.y <= (float)(g.ny - 1) &&
           q.z <= (float)(g.nz - 1);
}

// Index of the region of size `size` that owns coordinate c >= 0 along an
// axis cut into `count` regions (the last one closed), as docs/conventions.md fixes.
// inv is exact_inverse(size): with it (not 0), region_index multiplies
// instead of dividing, the same number (scaling by a power of two rounds
// once, as the division does) at a fraction of the cost.
LFDVR_HD int region_index(float c, float size, float inv, int count) {
    return mini((int)floorf(inv != 0.0f ? c * inv : c / size), count - 1);
}
LFDVR_HD int region_index(float c, float size, int count) { return region_index(c, size, 0.0f, count); }

// 1 / size where that is exact (size a power of two), else 0.
LFDVR_HD float exact_inverse(float size) {
    const int n = (int)size;
    return (float)n == size && n > 0 && (n & (n - 1)) == 0 ? 1.0f / size : 0.0f;
}

struct DomainOwner {
    GridParams g;
    LFDVR_HD bool operator()(V3 q) const { return in_domain(g, q); }
};

// Owner of samples in brick (bx, by, bz) of a grid of nb bricks of size B.
struct BrickOwner {
    GridParams g;
    float size, inv;  // inv: exact_inverse(size)
    int nbx, nby, nbz, bx, by, bz;
    LFDVR_HD bool operator()(V3 q) const {
        return in_domain(g, q) && region_index(q.x, size, inv, nbx) == bx && region_index(q.y, size, inv, nby) == by &&
               region_index(q.z, size, inv, nbz) == bz;
    }
};

// Samples (in units of k) where the ray is inside the closed box [lo, hi]:
// an estimate, refined by ownership tests in march_owned.
LFDVR_HD bool box_range(const IndexRay& r, V3 lo, V3 hi, float& kmin, float& kmax) {
    kmin = 0.0f;
    kmax = 3.0e9f;
    for (int a = 0; a < 3; ++a) {
        float q0 = comp(r.q0, a), dq = comp(r.dq, a), l = comp(lo, a), h = comp(hi, a);
        if (dq == 0.0f) {
            if (q0 < l || q0 > h) return false;
            continue;
        }
        float inv = comp(r.inv_dq, a);  // an estimate: the marches settle the exact ends
        float t1 = (l - q0) * inv, t2 = (h - q0) * inv;
        kmin = maxf(kmin, minf(t1, t2));
        kmax = minf(kmax, maxf(t1, t2));
    }
    return kmin <= kmax + 2.0f;
}

// q(k) is monotone per axis, so the samples a box-shaped region owns are
// one run of k. From k (owned) and an estimate `klast` of the run's last
// sample, returns the end of the run (the first sample past k not owned),
// so that the samples in between need no ownership test.
template <class Owner>
LFDVR_HD int run_end(const IndexRay& r, int k, float klast, const Owner& owns) {
    // The first sample past an exact klast is floor(klast) + 1: with the
    // estimate's error far below a sample, the walks test two samples.
    int kn = maxi(k + 1, (int)minf(floorf(klast) + 1.0f, 2.0e9f));
    while (kn > k + 1 && !owns(r.at(kn - 1))) --kn;
    while (owns(r.at(kn))) ++kn;
    return kn;
}

// The first sample the owner owns from the estimate kmin on, or -1 when it
// owns none before kmax (+ 2 samples of slack).
template <class Owner>
LFDVR_HD int run_start(const IndexRay& r, float kmin, float kmax, const Owner& owns) {
    int k = (int)maxf(ceilf(kmin), 0.0f);
    int kend = (int)minf(floorf(kmax) + 2.0f, 2.0e9f);
    while (k > 0 && owns(r.at(k - 1))) --k;
    while (!owns(r.at(k))) {
        if (k >= kend) return -1;
        ++k;
    }
    return k;
}

// Samples k0 .. k1 - 1 through body(k, q) in order, each counted in `taken`;
// false once body returns false (early ray termination). A body's
// run(r, k0, k1, taken) is this, or a faster equal (the CPU's SIMD runs).
template <class Body>
LFDVR_HD bool run_each(Body& body, const IndexRay& r, int k0, int k1, int& taken) {
    for (int k = k0; k < k1; ++k) {
        ++taken;
        if (!body(k, r.at(k))) return false;
    }
    return true;
}

// Runs body front to back over every sample the owner owns, inside the
// estimated range [kmin, kmax]. Returns the number of samples taken.
template <class Owner, class Body>
LFDVR_HD int march_owned(const IndexRay& r, float kmin, float kmax, const Owner& owns, Body& body) {
    int k = run_start(r, kmin, kmax, owns);
    if (k < 0) return 0;
    int taken = 0;
    body.run(r, k, run_end(r, k, kmax, owns), taken);
    return taken;
}

// The body that integrates samples into an accumulator.
template <typename T>
struct IntegrateBody {
    const VoxelBlock<T>* block;
    const GridParams* grid;
    const TFParams* tf;
    const MarchParams* march;
    V3 dir;
    Rgba acc;
    LFDVR_HD bool operator()(int, V3 q) { return integrate_sample(*block, *grid, *tf, *march, q, dir, acc); }
    LFDVR_HD bool run(const IndexRay& r, int k0, int k1, int& taken) { return run_each(*this, r, k0, k1, taken); }
};

}  // namespace lfdvr
