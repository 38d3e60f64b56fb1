// Per-pixel bodies of the renderers, written once for the CPU backend's
// OpenMP loops (src/core/cpu_render.cpp) and the CUDA kernels
// (cuda_entry.cu): each backend only says which pixels a work item covers
// and how it integrates samples (its Body).
#pragma once
#include "octree.h"

namespace lfdvr {

// The last voxel centre of the domain, in index space.
LFDVR_HD V3 domain_hi(const GridParams& g) { return v3((float)(g.nx - 1), (float)(g.ny - 1), (float)(g.nz - 1)); }

// Writes one premultiplied RGBA pixel of a view of the light field.
LFDVR_HD void store(float* image, const CameraParams& c, int view, int x, int y, const Rgba& acc) {
    float* o = image + 4 * (((i64)view * c.height + y) * c.width + x);
    o[0] = acc.r, o[1] = acc.g, o[2] = acc.b, o[3] = acc.a;
}

// The index-space ray of pixel (x, y) of `view` (view = row * nu + column),
// its first sample jittered where the march asks for it.
LFDVR_HD IndexRay pixel_ray(const CameraParams& c, const GridParams& g, const MarchParams& m, int view, int x, int y) {
    V3 o, d;
    view_ray(c, view % c.nu, view / c.nu, x, y, o, d);
    IndexRay r = index_ray(g, m, o, d);
    if (m.jitter) jitter_ray(r, ray_jitter(view, x, y));
    return r;
}

// The naive ray caster's march: every sample of the ray in the domain.
struct NaiveMarch {
    const GridParams* g;
    template <class Body>
    LFDVR_HD int operator()(const IndexRay& r, Body& body) const {
        float kmin, kmax;
        if (!box_range(r, v3(0.0f, 0.0f, 0.0f), domain_hi(*g), kmin, kmax)) return 0;
        DomainOwner owner{*g};
        return march_owned(r, kmin, kmax, owner, body);
    }
};

// The octree baseline's march: the same samples less those in empty nodes.
struct OctreeMarch {
    const GridParams* g;
    const OctreeParams* o;
    template <class Body>
    LFDVR_HD int operator()(const IndexRay& r, Body& body) const {
        return march_octree(r, *g, *o, body);
    }
};

// One pixel of the ray casters (naive, octree): its ray marched through the
// whole volume and stored. make_body(dir) gives the backend's integrating
// body for a ray of world direction dir, over a transparent accumulator.
template <class March, class MakeBody>
LFDVR_HD int cast_pixel(const CameraParams& c, const GridParams& g, const MarchParams& m, int view, int x, int y,
                        float* image, const March& march, const MakeBody& make_body) {
    IndexRay r = pixel_ray(c, g, m, view, x, y);
    auto body = make_body(r.dir);
    int taken = march(r, body);
    store(image, c, view, x, y, body.acc);
    return taken;
}

// A brick of the brick grid: its closed index-space box (clamped to the
// domain) and the owner of its samples (half-open, the last brick closed).
struct BrickBounds {
    V3 lo, hi;
    BrickOwner owner;
};

LFDVR_HD BrickBounds brick_bounds(const GridParams& g, int size, int nbx, int nby, int nbz, int bx, int by, int bz) {
    BrickBounds b;
    b.lo = v3((float)(bx * size), (float)(by * size), (float)(bz * size));
    b.hi = v3(fminf((float)((bx + 1) * size), (float)(g.nx - 1)), fminf((float)((by + 1) * size), (float)(g.ny - 1)),
              fminf((float)((bz + 1) * size), (float)(g.nz - 1)));
    b.owner = BrickOwner{g, (float)size, exact_inverse((float)size), nbx, nby, nbz, bx, by, bz};
    return b;
}

// One brick's samples of a ray into body, less those in TF-empty leaves
// where `leaves` has flags (march_leaves takes march_owned's non-empty
// samples). Returns the samples taken.
template <class Body>
LFDVR_HD int march_brick(const IndexRay& r, const BrickBounds& b, const GridParams& g, const LeafMask& leaves,
                         Body& body) {
    float kmin, kmax;
    if (!box_range(r, b.lo, b.hi, kmin, kmax)) return 0;
    return leaves.empty ? march_leaves(r, kmin, kmax, b.owner, g, leaves, body)
                        : march_owned(r, kmin, kmax, b.owner, body);
}

// A brick's piece of one ray, on every backend alike: the ray's pixel in the piece's
// sub-buffer (`px`: what the bricks before this one in render order left there), the
// ray's word in the ended map (`ended`, or null without one: the frontmost sub-buffer
// whose piece of that ray saturated, all ones for none) and the piece's sub-buffer.
struct PiecePixel {
    float* px;
    unsigned* ended;
    unsigned buffer;
};

// A view pixel's word in the ended map (one word per pixel of every view).
LFDVR_HD i64 ended_index(const CameraParams& c, int view, int x, int y) {
    return ((i64)view * c.height + y) * c.width + x;
}

// Early ray termination across sub-buffers: a piece takes no sample where its own
// sub-buffer pixel saturated or a sub-buffer in front of it did. The map is only ever
// lowered: a piece that reads it before another piece of the same ray lowers it marches
// in vain, never wrongly (skipping behind A >= ert is the bound of one march).
LFDVR_HD bool piece_done(const PiecePixel& p, float ert) { return p.px[3] >= ert || (p.ended && *p.ended < p.buffer); }

// The piece's colour written back (unchanged where its ray missed the brick), and the
// ended map lowered where it saturated: atomically on the GPU, where the bricks of one
// wave run at once and may share a ray; plainly on the CPU, whose threads render one
// brick at a time (a brick has one piece of a ray, so one thread writes its word).
LFDVR_HD void piece_finish(const PiecePixel& p, const Rgba& acc, float ert) {
    p.px[0] = acc.r, p.px[1] = acc.g, p.px[2] = acc.b, p.px[3] = acc.a;
    if (!p.ended || acc.a < ert) return;
#if defined(LFDVR_GPU)
    atomicMin(p.ended, p.buffer);
#else
    if (p.buffer < *p.ended) *p.ended = p.buffer;
#endif
}

// One brick's piece of a ray: marched over what its sub-buffer pixel holds (make_body
// (dir, acc) gives the backend's integrating body) and written back. The caller has
// checked piece_done. Returns the samples taken.
template <class MakeBody>
LFDVR_HD int march_piece(const IndexRay& r, const BrickBounds& b, const GridParams& g, const LeafMask& leaves,
                         const PiecePixel& p, float ert, const MakeBody& make_body) {
    auto body = make_body(r.dir, Rgba{p.px[0], p.px[1], p.px[2], p.px[3]});
    const int taken = march_brick(r, b, g, leaves, body);
    piece_finish(p, body.acc, ert);
    return taken;
}

}  // namespace lfdvr
