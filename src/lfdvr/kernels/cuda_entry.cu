// The CUDA kernels: thin per-thread wrappers around the shared headers (the
// per-pixel bodies of pixel.h, IntegrateBody and composite_tile, which the
// CPU backend runs too). Compiled at run time
// by NVRTC (lfdvr/backends/cuda_compile.py), one module per variant:
//
//   -DLFDVR_SAMPLE_T=float|u8|u16|i8|i16|Half  voxel type of the volume / brick pool
//   -DLFDVR_SHADING=0|1                 headlight shading compiled out or in
//   -DLFDVR_TEXTURE=0|1                 software trilinear from global memory,
//                                       or hardware trilinear from a 3D texture
//
// Under a host compiler (no __CUDACC__) the file builds as a serial emulation
// of the launches for tests (tests/cuda_emulator.cpp); textures are GPU only.
#include "cuda_launch.h"

#ifndef LFDVR_SAMPLE_T
#define LFDVR_SAMPLE_T float
#endif
#ifndef LFDVR_SHADING
#define LFDVR_SHADING 0
#endif
#ifndef LFDVR_TEXTURE
#define LFDVR_TEXTURE 0
#endif

#if defined(LFDVR_GPU)
#define LFDVR_DEV __device__ __forceinline__
#else
#if LFDVR_TEXTURE
#error "LFDVR_TEXTURE needs a CUDA compiler"
#endif
// Serial emulation: the launcher sets these before each thread.
struct EmuDim {
    unsigned x, y, z;
};
static EmuDim blockIdx, threadIdx, blockDim, gridDim;
#define __global__
#define LFDVR_DEV inline
#endif

namespace lfdvr {

// The compiled core writes the launch records (src/core/launch_arrays.cpp);
// tests/test_nvrtc.py checks every field's offset under NVRTC against it.

typedef LFDVR_SAMPLE_T Voxel;

#if LFDVR_TEXTURE
// Hardware trilinear: a block is a region of a 3D texture (unnormalised
// coordinates, linear filtering, clamp addressing). Texel centres sit at
// integer + 0.5, so voxel index q maps to texel coordinate q + 0.5 (shifted by
// the block's place in the atlas). u8 / u16 volumes are read as normalised
// floats (v / 255, v / 65535) and scaled back; float16, int8 and int16
// volumes are uploaded as float32 (exact); float32 is read as is.
struct TexSample {};

template <typename T>
struct TexScale {
    static constexpr float value = 1.0f;
};
template <>
struct TexScale<u8> {
    static constexpr float value = 255.0f;
};
template <>
struct TexScale<u16> {
    static constexpr float value = 65535.0f;
};

template <>
struct VoxelBlock<TexSample> {
    cudaTextureObject_t tex;
    float ox, oy, oz;  // texel coordinate = q + o (o = atlas origin - block origin + 0.5)
    float scale;
};

// The one sampler that differs: everything else (TF, opacity, shading by
// central differences, compositing) is the shared code, instantiated for TexSample.
template <>
LFDVR_HD float trilinear<TexSample>(const VoxelBlock<TexSample>& b, const GridParams&, V3 q) {
    return b.scale * tex3D<float>(b.tex, q.x + b.ox, q.y + b.oy, q.z + b.oz);
}
typedef TexSample Sampler;
#else
typedef Voxel Sampler;
#endif

// Per-launch constants, read once per thread.
struct Context {
    CameraParams cam;
    GridParams g;
    MarchParams m;
    TFParams tf;
};

LFDVR_DEV Context context(const LaunchParams* P, const float* table) {
    Context c;
    c.cam = P->cam;
    c.g = P->grid;
    c.m = P->march;
    c.m.shading.enabled = LFDVR_SHADING;  // a compile-time constant: dead code when 0
    c.tf.table = table;
    c.tf.n = P->tf_n;
    c.tf.lo = P->tf_lo;
    c.tf.inv_range = P->tf_inv_range;
    return c;
}

// The voxels of a block: whole volume (x0 = 0, atlas origin 0) or a pooled brick.
LFDVR_DEV VoxelBlock<Sampler> block_of(const Voxel* voxels, unsigned long long tex, i64 offset, int x0, int y0, int z0,
                                       int sx, int sy, int ax, int ay, int az) {
    VoxelBlock<Sampler> b;
#if LFDVR_TEXTURE
    (void)voxels, (void)offset, (void)sx, (void)sy;
    b.tex = tex;
    b.ox = (float)(ax - x0) + 0.5f, b.oy = (float)(ay - y0) + 0.5f, b.oz = (float)(az - z0) + 0.5f;
    b.scale = TexScale<Voxel>::value;
#else
    (void)tex, (void)ax, (void)ay, (void)az;
    b.data = voxels + offset;
    b.x0 = x0, b.y0 = y0, b.z0 = z0;
    b.stride_y = sx, b.stride_z = (i64)sx * sy;
#endif
    return b;
}

// The integrating body of a ray through `vol`, over a transparent accumulator or `acc`.
struct BodyMaker {
    const Context* c;
    const VoxelBlock<Sampler>* vol;
    LFDVR_DEV IntegrateBody<Sampler> operator()(V3 dir, Rgba acc = {0.0f, 0.0f, 0.0f, 0.0f}) const {
        return IntegrateBody<Sampler>{vol, &c->g, &c->tf, &c->m, dir, acc};
    }
};
LFDVR_DEV BodyMaker body_maker(const Context& c, const VoxelBlock<Sampler>& vol) { return BodyMaker{&c, &vol}; }

// Adds each thread's sample count to a 64-bit counter: one atomic per warp.
// Every thread of the block must call it (block sizes are multiples of 32).
LFDVR_DEV void add_samples(unsigned long long* counter, int taken) {
#if defined(LFDVR_GPU)
    unsigned s = (unsigned)taken;
#if __CUDA_ARCH__ >= 800
    s = __reduce_add_sync(0xffffffffu, s);
#else
    for (int d = 16; d > 0; d >>= 1) s += __shfl_down_sync(0xffffffffu, s, d);
#endif
    unsigned lane = ((threadIdx.z * blockDim.y + threadIdx.y) * blockDim.x + threadIdx.x) & 31u;
    if (lane == 0) atomicAdd(counter, (unsigned long long)s);
#else
    *counter += (unsigned long long)taken;
#endif
}

// One brick's piece of the ray of pixel (x, y) of an entry (march_piece, pixel.h),
// composited under what its sub-buffer pixel holds (the bricks before it in render
// order). With a leaf mask, the TF-empty leaves inside the brick are skipped; with an
// ERT map (`ended`, or null), pieces behind a saturated sub-buffer are skipped.
LFDVR_DEV int brick_pixel(const Context& c, const BrickLaunch& b, const EntryLaunch& e, const SubBuffer& sb,
                          const Voxel* pool, unsigned long long tex, const LeafMask& leaves, float* subbuffers,
                          unsigned* ended, int x, int y) {
    const PiecePixel piece{subbuffers + sb.offset +
                               4 * ((i64)(y - sb.rect.y0) * (sb.rect.x1 - sb.rect.x0) + (x - sb.rect.x0)),
                           ended ? ended + ended_index(c.cam, e.view, x, y) : nullptr, (unsigned)e.buffer};
    if (piece_done(piece, c.m.ert)) return 0;
    const BrickBounds bb = brick_bounds(c.g, b.size, b.nbx, b.nby, b.nbz, b.bx, b.by, b.bz);
    const IndexRay r = pixel_ray(c.cam, c.g, c.m, e.view, x, y);
    VoxelBlock<Sampler> block = block_of(pool, tex, b.pool_offset, b.x0, b.y0, b.z0, b.sx, b.sy, b.ax, b.ay, b.az);
    return march_piece(r, bb, c.g, leaves, piece, c.m.ert, body_maker(c, block));
}

}  // namespace lfdvr

using namespace lfdvr;

// The ray casters' thread: pixel (x, y) of view blockIdx.z through the whole
// volume (grid: x tiles, y tiles, views), its samples counted.
template <class March>
LFDVR_DEV void ray_caster_thread(const Context& c, const Voxel* voxels, unsigned long long tex, float* image,
                                 unsigned long long* samples, const March& march) {
    int x = blockIdx.x * blockDim.x + threadIdx.x, y = blockIdx.y * blockDim.y + threadIdx.y;
    int taken = 0;
    if (x < c.cam.width && y < c.cam.height) {
        VoxelBlock<Sampler> vol = block_of(voxels, tex, 0, 0, 0, 0, c.g.nx, c.g.ny, 0, 0, 0);
        taken = cast_pixel(c.cam, c.g, c.m, (int)blockIdx.z, x, y, image, march, body_maker(c, vol));
    }
    add_samples(samples, taken);
}

// Naive ray caster: one thread per pixel.
extern "C" __global__ void lfdvr_naive(const LaunchParams* __restrict__ P, const float* __restrict__ table,
                                       const Voxel* __restrict__ voxels, unsigned long long tex, float* image,
                                       unsigned long long* samples) {
    Context c = context(P, table);
    ray_caster_thread(c, voxels, tex, image, samples, NaiveMarch{&c.g});
}

// Octree empty-space skipping: as naive, marching with march_octree.
extern "C" __global__ void lfdvr_octree(const LaunchParams* __restrict__ P, const float* __restrict__ table,
                                        const Voxel* __restrict__ voxels, unsigned long long tex,
                                        const OctreeParams* __restrict__ octree, float* image,
                                        unsigned long long* samples) {
    Context c = context(P, table);
    ray_caster_thread(c, voxels, tex, image, samples, OctreeMarch{&c.g, octree});
}

// Brick-major render of the entries [e0, e1) (one brick, or a wave of bricks
// whose pixels in shared sub-buffers are disjoint): one thread per pixel of
// their rectangles; pixel_start is the prefix sum of the rectangles' areas.
// With leaf > 0, leaf_empty flags the TF-empty leaves of `leaf` cells
// (lnx x lny x lnz of them, x fastest) that are skipped inside bricks.
// `ended` (views x height x width, or null where ERT is off) is the ERT map
// of brick_pixel, kept across the waves of a render.
extern "C" __global__ void lfdvr_bricked(const LaunchParams* __restrict__ P, const float* __restrict__ table,
                                         const Voxel* __restrict__ pool, unsigned long long tex,
                                         const BrickLaunch* __restrict__ bricks,
                                         const EntryLaunch* __restrict__ entries, const i64* __restrict__ pixel_start,
                                         i64 e0, i64 e1, const SubBuffer* __restrict__ buffers, float* subbuffers,
                                         unsigned* ended, const u8* __restrict__ leaf_empty, int leaf, int lnx, int lny,
                                         int lnz, unsigned long long* samples) {
    Context c = context(P, table);
    i64 p = pixel_start[e0] + (i64)blockIdx.x * blockDim.x + threadIdx.x;
    int taken = 0;
    if (p < pixel_start[e1]) {
        i64 lo = e0, hi = e1;  // the last entry whose first pixel is <= p
        while (hi - lo > 1) {
            i64 mid = lo + (hi - lo) / 2;
            if (pixel_start[mid] <= p) lo = mid;
            else hi = mid;
        }
        const EntryLaunch e = entries[lo];
        const int w = e.x1 - e.x0;
        const i64 local = p - pixel_start[lo];
        const int x = e.x0 + (int)(local % w), y = e.y0 + (int)(local / w);
        const LeafMask leaves = {leaf > 0 ? leaf_empty : nullptr, leaf, lnx, lny, lnz};
        taken = brick_pixel(c, bricks[e.render_pos], e, buffers[e.buffer], pool, tex, leaves, subbuffers, ended, x, y);
    }
    add_samples(samples, taken);
}

// Tile compositing: a thread block per 16 x 16 screen tile of a view, a
// thread per pixel, walking the view's sub-buffers front to back.
extern "C" __global__ void lfdvr_composite(const SubBuffer* __restrict__ buffers,
                                           const i64* __restrict__ view_buffer_offset,
                                           const float* __restrict__ subbuffers, int width, int height, float* image) {
    int x = blockIdx.x * blockDim.x + threadIdx.x, y = blockIdx.y * blockDim.y + threadIdx.y;
    int view = (int)blockIdx.z;
    if (x >= width || y >= height) return;
    i64 b0 = view_buffer_offset[view], b1 = view_buffer_offset[view + 1];
    PixelRect px = {x, y, x + 1, y + 1};
    composite_tile(buffers + b0, (int)(b1 - b0), subbuffers, px, width, image + 4 * (i64)view * width * height);
}
