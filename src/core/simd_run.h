// SIMD on the CPU: W = 16 lanes with AVX-512, 8 with AVX2 (simd_ops.h).
// - Runs (every renderer): consecutive samples k0 .. k1 - 1 of one ray inside
//   one region (a leaf, the domain), as the marches produce them; their
//   reconstruction, transfer function and opacity are independent, so the
//   lanes compute them together, and the compositing stays in order.
// - Packets (the brick renderer): W rays through one brick, one per lane.
// Every operation is the scalar kernel's, in the same order and without fused
// multiply-adds, so the result is bitwise the scalar one (tests/test_simd.py).
#pragma once
#include <algorithm>
#include <string>
#include <type_traits>
#include <vector>

#include "octree.h"

namespace lfdvr {

// What a SIMD run needs besides the ray and the voxels.
struct SimdRun {
    int nx, ny, nz;
    TFParams tf;
    float opacity_exponent, ert;
    ShadingParams shading;  // shading.enabled: the gradient and Blinn-Phong on the lanes
    float two_sx, two_sy, two_sz;  // 2 * spacing: the gradient's divisors
    float inv_two_sx, inv_two_sy, inv_two_sz;  // their inverses where exact (powers of two), else 0
    bool avx512;  // the instruction set, chosen once per render
    int lanes;    // rays per packet: 16 with AVX-512, 8 with AVX2
    // The table as pairs of neighbouring entries per channel: entry e holds
    // r[e], r[e+1], g[e], g[e+1], b[e], b[e+1], a[e], a[e+1], so that a
    // lane's lookup of one channel is one 64-bit load (half the loads of
    // two gathers of the n x 4 table).
    std::vector<float> tf_pairs;
};

// Runs shorter than this take the scalar loop (a vector of mostly idle lanes
// costs more than the few scalar samples).
constexpr int kSimdMinRun = 3;

// The instruction set the SIMD paths use ("avx512", "avx2" or "none": the
// scalar loops), the sets this CPU has, and the choice of one of them
// ("auto": the best; anything else raises std::invalid_argument). A render
// reads the choice once, in simd_params.
const char* simd_isa();
std::vector<std::string> simd_isas();
void set_simd(const std::string& isa);

// The SIMD parameters of a render, or nullptr where it must stay scalar: no
// AVX2 here or set_simd("none"), voxels other than float32, or blocks too
// big for 32-bit gather offsets (`block_voxels` is the largest).
const SimdRun* simd_params(SimdRun& storage, const GridParams& g, const TFParams& tf, const MarchParams& m,
                           bool float_voxels, i64 block_voxels);

// Samples k0 .. k1 - 1 of r from block into acc, as run_each with
// IntegrateBody; false once the ray is terminated.
bool integrate_run_simd(const SimdRun& s, const VoxelBlock<float>& block, const IndexRay& r, int k0, int k1, Rgba& acc,
                        int& taken);

// Rays through one brick, marched W at a time, one per lane: the brick
// renderer's packets. First each ray lists its samples: those of its run in
// the brick whose leaf is not TF-empty (march_leaves' samples, found by
// testing each sample's leaf, W samples at a time), as runs of consecutive
// samples; then a packet of W rays takes each one's n-th listed sample at
// once, so the sampling carries no chain of dependent steps from a walk. A
// batch holds up to 64 rays and packs them by their number of samples,
// keeping the lanes busy.
struct RayBatch {
    static constexpr int kRays = 64;
    alignas(32) float q0x[kRays], q0y[kRays], q0z[kRays], dqx[kRays], dqy[kRays], dqz[kRays];
    alignas(32) int len[kRays];    // samples listed per ray
    alignas(32) int nruns[kRays];  // and the runs they form
    alignas(32) float r[kRays], g[kRays], b[kRays], a[kRays];
    alignas(32) float dirx[kRays], diry[kRays], dirz[kRays];  // world direction (shading)
    int rays = 0;
    int room = 0;           // ints a ray's runs hold
    std::vector<int> runs;  // runs[room * i + 2 n], [.. + 2 n + 1]: ray i's n-th run, its first k and its end

    // Room for the runs of a ray of `samples` samples (at most one run per
    // two samples); runs already listed are kept.
    void reserve(int samples) {
        if (samples + 2 <= room) return;
        const int grown = samples + 64;
        std::vector<int> more((size_t)kRays * grown);
        for (int i = 0; i < rays; ++i)
            std::copy(runs.begin() + (size_t)room * i, runs.begin() + (size_t)room * i + 2 * nruns[i],
                      more.begin() + (size_t)grown * i);
        runs.swap(more);
        room = grown;
    }
    int* list(int ray) { return runs.data() + (size_t)room * ray; }
    // The rays in packing order: longest lists first, so that each W
    // consecutive ones take about as many samples.
    void packing_order(int* order) const {
        for (int i = 0; i < rays; ++i) order[i] = i;
        std::sort(order, order + rays, [&](int x, int y) { return len[x] > len[y]; });
    }
};

// A brick's leaves as 512 bits, where the brick's samples fall in at most 8
// leaves per axis from `lo` (64^3 bricks of 8^3 leaves): bit 64 z + 8 y + x
// is set where leaf lo + (x, y, z) is not empty. The listing then tests a
// sample's leaf in a register instead of loading its flag.
struct LeafBits {
    bool full = false;  // no leaf of the brick is empty
    int lo[3] = {0, 0, 0};
    alignas(64) unsigned bits[16] = {};
};

// The leaves the samples of the brick `owner` can lie in: lo[a] .. hi[a]
// along each axis (the leaves of its faces where ownership rounds across
// them included, the next brick's first leaf not).
void owned_leaves(const GridParams& g, const LeafMask& m, const BrickOwner& owner, int lo[3], int hi[3]);

// The leaves of the brick `owner` as bits, or false where its samples span
// more than 8 leaves along an axis (or nothing is skipped: m.empty null).
bool brick_leaf_bits(const GridParams& g, const LeafMask& m, const BrickOwner& owner, LeafBits& out);

// The samples a packet lists for a ray: those its brick owns (BrickOwner)
// in a leaf that is not TF-empty (m.empty null: every leaf counts).
struct ListParams {
    BrickOwner brick;
    LeafMask m;  // m.empty readable 3 bytes past its last flag (32-bit gathers)
    const LeafBits* leaves;  // the brick's leaves as bits, or null: m's flags are loaded
};

// Lists at `runs` the samples of r in k0 .. k1 - 1 that p takes, in order, as
// runs of consecutive k (first, end), and returns how many samples, their
// runs in `nruns`; runs has room for k1 - k0 + 2 ints. Every sample is
// tested, so any range holding the brick's non-empty samples lists exactly
// march_leaves' samples.
int list_samples_simd(const SimdRun& s, const ListParams& p, const IndexRay& r, int k0, int k1, int* runs, int& nruns);

// The index-space rays (index_ray of view_ray) of the pixels (x[l], y[l])
// of `view`, l < W, whose origin is q0, into dq[axis][lane],
// inv_dq[axis][lane] and dir[axis][lane] (the world direction), and which of
// the first `lanes` box_range(r, lo, hi) keeps, as bits, with each one's
// estimated [kmin, kmax]: the scalar operations, W pixels at a time.
int pixel_rays_simd(const SimdRun& s, const CameraParams& c, const GridParams& g, const MarchParams& m, int view,
                    const int* x, const int* y, int lanes, V3 q0, V3 lo, V3 hi, float* kmin, float* kmax,
                    float (*dq)[16], float (*inv_dq)[16], float (*dir)[16]);

// Integrates the listed samples of the batch's rays rays[0 .. lanes - 1]
// (lanes <= W) into their accumulators, front to back, as IntegrateBody
// would one ray after another, bitwise the same. Returns the samples taken
// (fewer than listed where early ray termination stopped a ray).
i64 sample_packet_simd(const SimdRun& s, const VoxelBlock<float>& block, RayBatch& batch, const int* rays, int lanes);

// IntegrateBody whose runs go through the SIMD kernel where `simd` is set.
template <typename T>
struct CpuIntegrateBody : IntegrateBody<T> {
    const SimdRun* simd;
    bool run(const IndexRay& r, int k0, int k1, int& taken) {
        if constexpr (std::is_same_v<T, float>) {
            if (simd && k1 - k0 >= kSimdMinRun)
                return integrate_run_simd(*simd, *this->block, r, k0, k1, this->acc, taken);
        }
        return run_each(*this, r, k0, k1, taken);
    }
};

template <typename T>
CpuIntegrateBody<T> cpu_body(const VoxelBlock<T>* block, const GridParams* g, const TFParams* tf, const MarchParams* m,
                             V3 dir, Rgba acc, const SimdRun* simd) {
    CpuIntegrateBody<T> b;
    b.block = block, b.grid = g, b.tf = tf, b.march = m, b.dir = dir, b.acc = acc;
    b.simd = simd;
    return b;
}

}  // namespace lfdvr
