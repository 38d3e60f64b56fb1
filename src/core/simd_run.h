// Runs of samples eight at a time (AVX2) on the CPU. A run is consecutive
// samples k0 .. k1 - 1 of one ray inside one region (a leaf, a brick, the
// domain), as every renderer's march produces them: their reconstruction,
// transfer function and opacity are independent, so eight lanes compute
// them together; the compositing stays in order, one sample after another.
// Every operation is the scalar kernel's, in the same order and without fused
// multiply-adds, so the result is bitwise the scalar one (tests/test_simd.py).
#pragma once
#include <type_traits>
#include <vector>

#include "octree.h"

namespace lfdvr {

// What a SIMD run needs besides the ray and the voxels.
struct SimdRun {
    int nx, ny, nz;
    TFParams tf;
    float opacity_exponent, ert;
};

// Runs shorter than this take the scalar loop (a vector of mostly idle lanes
// costs more than the few scalar samples).
constexpr int kSimdMinRun = 3;

// The instruction set the runs use on this CPU ("avx2" or "none"), and
// whether they are on (set_simd(false) forces the scalar loop everywhere).
const char* simd_isa();
void set_simd(bool on);

// The SIMD parameters of a render, or nullptr where runs must stay scalar:
// no AVX2 here, SIMD switched off, voxels other than float32, shading (its
// gradient stencil is scalar), an opacity exponent other than 1 or 1/2, or
// blocks too big for 32-bit gather offsets (`block_voxels` is the largest).
const SimdRun* simd_params(SimdRun& storage, const GridParams& g, const TFParams& tf, const MarchParams& m,
                           bool float_voxels, i64 block_voxels);

// Samples k0 .. k1 - 1 of r from block into acc, as run_each with
// IntegrateBody; false once the ray is terminated.
bool integrate_run_avx2(const SimdRun& s, const VoxelBlock<float>& block, const IndexRay& r, int k0, int k1,
                        Rgba& acc, int& taken);

// Up to eight rays through one brick, one per lane: the brick renderer's
// packets. The march of each ray (march_leaves: which of its samples lie in
// the brick and outside empty leaves) lists them, lane by lane; the packet
// then samples lane l's n-th listed sample in every lane at once, so the
// sampling carries no chain of dependent steps from the walk. Neighbour rays
// (one rectangle of a view) take about as many samples, keeping lanes busy.
struct RayPacket {
    alignas(32) float q0x[8], q0y[8], q0z[8], dqx[8], dqy[8], dqz[8];
    alignas(32) int len[8];  // samples listed per lane
    alignas(32) float r[8], g[8], b[8], a[8];
    int lanes = 0;
    std::vector<int> ks;  // ks[8 * n + l]: lane l's n-th sample (k)

    // Makes room for `samples` samples in every lane.
    void reserve(int samples) {
        if ((size_t)8 * samples > ks.size()) ks.resize((size_t)8 * samples + 64);
    }
};

// The body that lists a lane's samples instead of integrating them.
struct ListBody {
    RayPacket* p;
    int lane;
    bool run(const IndexRay&, int k0, int k1, int& taken) {
        int* ks = p->ks.data();
        int& n = p->len[lane];
        for (int k = k0; k < k1; ++k) ks[8 * n++ + lane] = k;
        taken += k1 - k0;
        return true;
    }
};

// Integrates every lane's listed samples, front to back, as IntegrateBody
// would one ray after another, bitwise the same. Returns the samples taken
// (fewer than listed where early ray termination stopped a lane).
i64 sample_packet_avx2(const SimdRun& s, const VoxelBlock<float>& block, RayPacket& p);

// IntegrateBody whose runs go through the SIMD kernel where `simd` is set.
template <typename T>
struct CpuIntegrateBody : IntegrateBody<T> {
    const SimdRun* simd;
    bool run(const IndexRay& r, int k0, int k1, int& taken) {
        if constexpr (std::is_same_v<T, float>) {
            if (simd && k1 - k0 >= kSimdMinRun)
                return integrate_run_avx2(*simd, *this->block, r, k0, k1, this->acc, taken);
        }
        return run_each(*this, r, k0, k1, taken);
    }
};

template <typename T>
CpuIntegrateBody<T> cpu_body(const VoxelBlock<T>* block, const GridParams* g, const TFParams* tf,
                             const MarchParams* m, V3 dir, Rgba acc, const SimdRun* simd) {
    CpuIntegrateBody<T> b;
    b.block = block, b.grid = g, b.tf = tf, b.march = m, b.dir = dir, b.acc = acc;
    b.simd = simd;
    return b;
}

}  // namespace lfdvr
