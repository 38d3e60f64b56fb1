// The octree empty-space-skipping baseline: a min/max pyramid over leaves of
// `leaf` cells; per ray, the coarsest empty node around the current sample is
// skipped to its exit, and non-empty leaves are marched sample by sample.
#pragma once
#include "march.h"

namespace lfdvr {

#define LFDVR_MAX_LEVELS 24

struct OctreeParams {
    const u8* empty;  // one flag per node, level after level (level 0 = leaves)
    int leaf;         // leaf size in cells
    int levels;
    int dims[LFDVR_MAX_LEVELS][3];
    i64 offset[LFDVR_MAX_LEVELS];
};

LFDVR_HD bool node_empty(const OctreeParams& o, int level, int x, int y, int z) {
    const int* d = o.dims[level];
    return o.empty[o.offset[level] + ((i64)z * d[1] + y) * d[0] + x] != 0;
}

// Owner of samples in node (x, y, z) of `level`: the same leaf indices as the
// leaf owner, shifted.
struct NodeOwner {
    GridParams g;
    float leaf, inv;  // inv: exact_inverse(leaf)
    int nlx, nly, nlz, shift, x, y, z;
    LFDVR_HD bool operator()(V3 q) const {
        return in_domain(g, q) && (region_index(q.x, leaf, inv, nlx) >> shift) == x &&
               (region_index(q.y, leaf, inv, nly) >> shift) == y && (region_index(q.z, leaf, inv, nlz) >> shift) == z;
    }
};

// Index-space box of node (x, y, z) of `level` (2^level leaves of `leaf`
// cells per axis), clipped to the domain's upper corner dhi.
LFDVR_HD void node_box(float leaf, int level, int x, int y, int z, V3 dhi, V3& lo, V3& hi) {
    const float span = leaf * (float)(1 << level);
    lo = v3(x * span, y * span, z * span);
    hi = v3(minf((x + 1) * span, dhi.x), minf((y + 1) * span, dhi.y), minf((z + 1) * span, dhi.z));
}

// Exit (in units of k) of the ray from the closed box [lo, hi].
LFDVR_HD float box_exit(const IndexRay& r, V3 lo, V3 hi) {
    float t = 3.0e9f;
    for (int a = 0; a < 3; ++a) {
        float dq = comp(r.dq, a);
        if (dq == 0.0f) continue;
        float plane = dq > 0.0f ? comp(hi, a) : comp(lo, a);
        t = minf(t, (plane - comp(r.q0, a)) * comp(r.inv_dq, a));
    }
    return t;
}

// One ray through the octree; body as in march_owned. Returns samples taken.
template <class Body>
LFDVR_HD int march_octree(const IndexRay& r, const GridParams& g, const OctreeParams& o, Body& body) {
    float kmin, kmax;
    V3 dlo = v3(0.0f, 0.0f, 0.0f);
    V3 dhi = v3((float)(g.nx - 1), (float)(g.ny - 1), (float)(g.nz - 1));
    if (!box_range(r, dlo, dhi, kmin, kmax)) return 0;
    DomainOwner inside = {g};
    int k = (int)maxf(ceilf(kmin) - 2.0f, 0.0f);
    int kend = (int)minf(floorf(kmax) + 2.0f, 2.0e9f);
    while (k > 0 && inside(r.at(k - 1))) --k;
    const float leaf = (float)o.leaf, inv = exact_inverse(leaf);
    const int nlx = o.dims[0][0], nly = o.dims[0][1], nlz = o.dims[0][2];
    int taken = 0;
    bool seen = false;
    while (true) {
        V3 q = r.at(k);
        if (!inside(q)) {
            if (seen || k >= kend) break;
            ++k;
            continue;
        }
        seen = true;
        int lx = region_index(q.x, leaf, inv, nlx), ly = region_index(q.y, leaf, inv, nly),
            lz = region_index(q.z, leaf, inv, nlz);
        int level = -1;
        for (int l = o.levels - 1; l >= 0; --l) {
            if (node_empty(o, l, lx >> l, ly >> l, lz >> l)) {
                level = l;
                break;
            }
        }
        if (level >= 0) {
            // Skip the empty node: jump near its exit, then settle on the
            // first sample it does not own.
            int nx = lx >> level, ny = ly >> level, nz = lz >> level;
            V3 lo, hi;
            node_box(leaf, level, nx, ny, nz, dhi, lo, hi);
            NodeOwner node = {g, leaf, inv, nlx, nly, nlz, level, nx, ny, nz};
            k = run_end(r, k, box_exit(r, lo, hi), node);
            continue;
        }
        // A non-empty leaf: its run of samples, without per-sample tests.
        NodeOwner cell = {g, leaf, inv, nlx, nly, nlz, 0, lx, ly, lz};
        V3 lo, hi;
        node_box(leaf, 0, lx, ly, lz, dhi, lo, hi);
        const int kn = run_end(r, k, box_exit(r, lo, hi), cell);
        if (!body.run(r, k, kn, taken)) return taken;
        k = kn;
    }
    return taken;
}

// Empty flags of the leaves (regions of `leaf` cells, owned as docs/conventions.md
// fixes) that the brick renderer skips inside a non-empty brick: the paper
// samples every cell of a non-empty brick; skipping the empty leaves takes
// the octree's samples at the brick renderer's memory locality.
struct LeafMask {
    const u8* empty;  // nx * ny * nz flags, x fastest; null: no skipping
    int leaf;
    int nx, ny, nz;
    // Optional second level: flags of the 2 x 2 x 2 groups of leaves (nx2 *
    // ny2 * nz2, x fastest), so that wide empty space costs one step, not eight.
    const u8* empty2;
    int nx2, ny2;
};

// The brick's run k .. kend - 1 (from run_start, run_end) less the samples in
// empty leaves, through body. Returns samples taken.
template <class Body>
LFDVR_HD int march_leaves_run(const IndexRay& r, int k, int kend, const GridParams& g, const LeafMask& m, Body& body) {
    const float leaf = (float)m.leaf, inv = exact_inverse(leaf);
    const V3 dhi = v3((float)(g.nx - 1), (float)(g.ny - 1), (float)(g.nz - 1));
    int taken = 0;
    while (k < kend) {
        V3 q = r.at(k);
        int lx = region_index(q.x, leaf, inv, m.nx), ly = region_index(q.y, leaf, inv, m.ny),
            lz = region_index(q.z, leaf, inv, m.nz);
        if (m.empty2) {
            const int gx = lx >> 1, gy = ly >> 1, gz = lz >> 1;
            if (m.empty2[((i64)gz * m.ny2 + gy) * m.nx2 + gx]) {
                // A wholly empty group of leaves: skip its run (the octree's
                // level-1 node, owned through the same leaf indices).
                NodeOwner group = {g, leaf, inv, m.nx, m.ny, m.nz, 1, gx, gy, gz};
                V3 glo, ghi;
                node_box(leaf, 1, gx, gy, gz, dhi, glo, ghi);
                k = mini(run_end(r, k, box_exit(r, glo, ghi), group), kend);
                continue;
            }
        }
        NodeOwner cell = {g, leaf, inv, m.nx, m.ny, m.nz, 0, lx, ly, lz};
        V3 lo, hi;
        node_box(leaf, 0, lx, ly, lz, dhi, lo, hi);
        // Brick and leaf runs both start at k: the samples of both are the shorter.
        const int kn = mini(run_end(r, k, box_exit(r, lo, hi), cell), kend);
        if (m.empty[((i64)lz * m.ny + ly) * m.nx + lx]) {
            k = kn;  // transparent samples: skipped
            continue;
        }
        if (!body.run(r, k, kn, taken)) return taken;
        k = kn;
    }
    return taken;
}

// The samples of `owns` (a brick) in [kmin, kmax] as march_owned takes
// them, less those in empty leaves: the samples skipped there are
// transparent, so the integral is the same. Returns samples taken.
template <class Owner, class Body>
LFDVR_HD int march_leaves(const IndexRay& r, float kmin, float kmax, const Owner& owns, const GridParams& g,
                          const LeafMask& m, Body& body) {
    int k = run_start(r, kmin, kmax, owns);
    if (k < 0) return 0;
    return march_leaves_run(r, k, run_end(r, k, kmax, owns), g, m, body);
}

}  // namespace lfdvr
