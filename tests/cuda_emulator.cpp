// Serial host emulation of the CUDA kernels (tests/test_cuda_host.py): the
// very source of src/lfdvr/kernels/cuda_entry.cu, built by g++ with its
// launch grids run thread by thread, so the kernels' indexing, launch
// records and brick-major order are tested without a GPU. Built with
// -ffp-contract=off like the CPU backend (and --fmad=false on the GPU).
#include <cstddef>

#include "cuda_entry.cu"

namespace {

// Runs every thread of the grid one after another, in reverse order: threads
// of one launch must not depend on each other (a wave holding two bricks that
// share a pixel would composite them back to front here and fail the tests).
template <class F>
void launch(unsigned gx, unsigned gy, unsigned gz, unsigned bx, unsigned by, unsigned bz, F&& kernel) {
    gridDim = EmuDim{gx, gy, gz};
    blockDim = EmuDim{bx, by, bz};
    const unsigned long long blocks = (unsigned long long)gx * gy * gz, threads = (unsigned long long)bx * by * bz;
    for (unsigned long long b = blocks; b-- > 0;)
        for (unsigned long long t = threads; t-- > 0;) {
            blockIdx = EmuDim{(unsigned)(b % gx), (unsigned)(b / gx % gy), (unsigned)(b / gx / gy)};
            threadIdx = EmuDim{(unsigned)(t % bx), (unsigned)(t / bx % by), (unsigned)(t / bx / by)};
            kernel();
        }
}

}  // namespace

extern "C" {

// Each emu_<kernel> takes the launch's grid and block dimensions, then the
// kernel's own arguments verbatim, so the backend's launch code drives it
// unchanged (tests/cuda_emu.py). Textures are GPU only: tex must be 0.
#define DIMS unsigned gx, unsigned gy, unsigned gz, unsigned bx, unsigned by, unsigned bz

void emu_naive(DIMS, const LaunchParams* P, const float* table, const Voxel* voxels, unsigned long long tex,
               float* image, unsigned long long* samples) {
    launch(gx, gy, gz, bx, by, bz, [&] { lfdvr_naive(P, table, voxels, tex, image, samples); });
}

void emu_octree(DIMS, const LaunchParams* P, const float* table, const Voxel* voxels, unsigned long long tex,
                const OctreeParams* octree, float* image, unsigned long long* samples) {
    launch(gx, gy, gz, bx, by, bz, [&] { lfdvr_octree(P, table, voxels, tex, octree, image, samples); });
}

void emu_bricked(DIMS, const LaunchParams* P, const float* table, const Voxel* pool, unsigned long long tex,
                 const BrickLaunch* bricks, const EntryLaunch* entries, const i64* pixel_start, i64 e0, i64 e1,
                 const SubBuffer* buffers, float* subbuffers, unsigned* ended, const u8* leaf_empty, int leaf, int lnx,
                 int lny, int lnz, unsigned long long* samples) {
    launch(gx, gy, gz, bx, by, bz, [&] {
        lfdvr_bricked(P, table, pool, tex, bricks, entries, pixel_start, e0, e1, buffers, subbuffers, ended, leaf_empty,
                      leaf, lnx, lny, lnz, samples);
    });
}

void emu_composite(DIMS, const SubBuffer* buffers, const i64* view_buffer_offset, const float* subbuffers, int width,
                   int height, float* image) {
    launch(gx, gy, gz, bx, by, bz,
           [&] { lfdvr_composite(buffers, view_buffer_offset, subbuffers, width, height, image); });
}
#undef DIMS

}  // extern "C"
