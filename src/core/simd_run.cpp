// The SIMD sample runs and ray packets (see simd_run.h): simd_kernels.inc
// compiled twice, for AVX2 and for AVX-512, each under its own target; the
// CPU's best set is picked once, at the first call. The rest of the module
// (and these entry points) is built for any x86-64 CPU.
#include "simd_run.h"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <stdexcept>

#if defined(__x86_64__) && defined(__GNUC__)
#define LFDVR_X86 1
#include "simd_ops.h"
#endif

namespace lfdvr {

namespace {

enum class Isa { none, avx2, avx512 };

Isa detected_isa() {
#ifdef LFDVR_X86
    static const Isa isa = __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512bw") ? Isa::avx512
                           : __builtin_cpu_supports("avx2")                                        ? Isa::avx2
                                                                                                   : Isa::none;
    return isa;
#else
    return Isa::none;
#endif
}

std::atomic<Isa> chosen{detected_isa()};

Isa cpu_isa() { return chosen.load(std::memory_order_relaxed); }

const char* isa_name(Isa isa) {
    switch (isa) {
        case Isa::avx512: return "avx512";
        case Isa::avx2: return "avx2";
        default: return "none";
    }
}

// 1 / x where x is a power of two whose inverse is a normal float, else 0:
// then d / x and d * (1 / x) round the same exact value, for every d.
float exact_reciprocal(float x) {
    int e;
    if (!(x > 0.0f) || std::frexp(x, &e) != 0.5f) return 0.0f;
    const float inv = 1.0f / x;
    return std::isnormal(inv) ? inv : 0.0f;
}

// The bits of a listing without LeafBits (never tested).
alignas(64) const unsigned kNoBits[16] = {};

}  // namespace

const char* simd_isa() { return isa_name(cpu_isa()); }

std::vector<std::string> simd_isas() {
    std::vector<std::string> out;
    for (Isa isa : {Isa::none, Isa::avx2, Isa::avx512})
        if (isa <= detected_isa()) out.push_back(isa_name(isa));
    return out;
}

void set_simd(const std::string& isa) {
    if (isa == "auto") return chosen.store(detected_isa());
    std::string names = "auto";
    for (Isa i : {Isa::none, Isa::avx2, Isa::avx512}) {
        if (i > detected_isa()) break;
        if (isa == isa_name(i)) return chosen.store(i);
        names += std::string(", ") + isa_name(i);
    }
    throw std::invalid_argument("SIMD instruction set '" + isa + "' is not available here; choose from " + names);
}

const SimdRun* simd_params(SimdRun& s, const GridParams& g, const TFParams& tf, const MarchParams& m, bool float_voxels,
                           i64 block_voxels) {
    if (cpu_isa() == Isa::none || !float_voxels || block_voxels >= (i64)1 << 31 || tf.n < 2) return nullptr;
    // The instruction set is read once per render: a change (set_simd) from
    // another thread takes effect from the next render, never inside one.
    const bool wide = cpu_isa() == Isa::avx512;
    s = SimdRun{g.nx,
                g.ny,
                g.nz,
                tf,
                m.opacity_exponent,
                m.ert,
                m.shading,
                2.0f * g.spacing.x,
                2.0f * g.spacing.y,
                2.0f * g.spacing.z,
                exact_reciprocal(2.0f * g.spacing.x),
                exact_reciprocal(2.0f * g.spacing.y),
                exact_reciprocal(2.0f * g.spacing.z),
                wide,
                wide ? 16 : 8,
                {}};
    s.tf_pairs.resize((size_t)8 * (tf.n - 1));
    for (int e = 0; e + 1 < tf.n; ++e)
        for (int c = 0; c < 4; ++c) {
            s.tf_pairs[8 * e + 2 * c] = tf.table[4 * e + c];
            s.tf_pairs[8 * e + 2 * c + 1] = tf.table[4 * e + 4 + c];
        }
    return &s;
}

void owned_leaves(const GridParams& g, const LeafMask& m, const BrickOwner& o, int lo[3], int hi[3]) {
    const float leaf = (float)m.leaf, inv = exact_inverse(leaf);
    const int nb[3] = {o.nbx, o.nby, o.nbz}, b[3] = {o.bx, o.by, o.bz}, nl[3] = {m.nx, m.ny, m.nz};
    const float dh[3] = {(float)(g.nx - 1), (float)(g.ny - 1), (float)(g.nz - 1)};
    for (int a = 0; a < 3; ++a) {
        // The lowest and highest coordinates the brick owns: its lower face
        // (a coordinate just below it where ownership divides, which may
        // round into the brick), and just below its upper face or the
        // domain's end. Leaf indices grow with the coordinate, so every
        // sample the brick owns lies in a leaf from lo to hi.
        const float face = (float)b[a] * o.size;
        const float first = b[a] == 0 ? 0.0f : o.inv != 0.0f ? face : std::nextafter(face, 0.0f);
        const float last =
            b[a] == nb[a] - 1 ? dh[a] : std::min(std::nextafter((float)(b[a] + 1) * o.size, 0.0f), dh[a]);
        lo[a] = region_index(first, leaf, inv, nl[a]);
        hi[a] = region_index(last, leaf, inv, nl[a]);
    }
}

bool brick_leaf_bits(const GridParams& g, const LeafMask& m, const BrickOwner& o, LeafBits& out) {
    if (!m.empty) return false;
    int hi[3];
    owned_leaves(g, m, o, out.lo, hi);
    for (int a = 0; a < 3; ++a)
        if (hi[a] - out.lo[a] >= 8) return false;
    std::fill(out.bits, out.bits + 16, 0u);
    out.full = true;
    for (int z = 0; z <= hi[2] - out.lo[2]; ++z)
        for (int y = 0; y <= hi[1] - out.lo[1]; ++y)
            for (int x = 0; x <= hi[0] - out.lo[0]; ++x) {
                const i64 id = ((i64)(out.lo[2] + z) * m.ny + out.lo[1] + y) * m.nx + out.lo[0] + x;
                const int bit = 64 * z + 8 * y + x;
                if (m.empty[id]) out.full = false;
                else out.bits[bit >> 5] |= 1u << (bit & 31);
            }
    return true;
}

#ifdef LFDVR_X86

#pragma GCC push_options
#pragma GCC target("avx2")
namespace avx2 {
using V = Avx2Ops;
#define LFDVR_MCA_ISA "avx2"
#include "simd_kernels.inc"
#undef LFDVR_MCA_ISA
}  // namespace avx2
#pragma GCC pop_options

#pragma GCC push_options
#pragma GCC target("avx512f,avx512bw")
namespace avx512 {
using V = Avx512Ops;
#define LFDVR_MCA_ISA "avx512"
#include "simd_kernels.inc"
#undef LFDVR_MCA_ISA
}  // namespace avx512
#pragma GCC pop_options

#define LFDVR_ISA_CALL(s, call) ((s).avx512 ? avx512::call : avx2::call)

#else

#define LFDVR_ISA_CALL(s, call) ((void)(s), 0)  // never called: simd_params gives nullptr

#endif

// Runs take AVX2 even where AVX-512 is there: a run is a leaf's ~10
// samples, and 16 lanes leave most of them idle (measured slower).
bool integrate_run_simd(const SimdRun& s, const VoxelBlock<float>& block, const IndexRay& r, int k0, int k1, Rgba& acc,
                        int& taken) {
#ifdef LFDVR_X86
    return avx2::integrate_run(s, block, r, k0, k1, acc, taken);
#else
    return false;
#endif
}

int list_samples_simd(const SimdRun& s, const ListParams& p, const IndexRay& r, int k0, int k1, int* runs, int& nruns) {
    return LFDVR_ISA_CALL(s, list_samples(p, r, k0, k1, runs, nruns));
}

int pixel_rays_simd(const SimdRun& s, const CameraParams& c, const GridParams& g, const MarchParams& m, int view,
                    const int* x, const int* y, int lanes, V3 q0, V3 lo, V3 hi, float* kmin, float* kmax,
                    float (*dq)[16], float (*inv_dq)[16], float (*dir)[16]) {
    return LFDVR_ISA_CALL(s, pixel_rays(c, g, m, view, x, y, lanes, q0, lo, hi, kmin, kmax, dq[0], inv_dq[0], dir[0]));
}

i64 sample_packet_simd(const SimdRun& s, const VoxelBlock<float>& block, RayBatch& batch, const int* rays, int lanes) {
    return LFDVR_ISA_CALL(s, sample_packet(s, block, batch, rays, lanes));
}

}  // namespace lfdvr
