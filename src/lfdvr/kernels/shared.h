// Plain parameter structs: the host fills them, kernels read only them.
#pragma once
#include "device.h"

namespace lfdvr {

// The light-field rig of docs/conventions.md, as unit vectors of the rig frame.
struct CameraParams {
    V3 center, forward, right, up;
    float focus, half_w, half_h;  // shared window on the focal plane
    float bx, by;                 // baseline between neighbouring cameras
    int nu, nv;                   // views: columns x rows
    int width, height;            // pixels per view
};

// The domain in index space: q = (p - origin) * inv_spacing, voxels at integer q.
struct GridParams {
    int nx, ny, nz;
    V3 origin, spacing, inv_spacing;
};

// A block of voxels [x0, x0 + sx) x ... stored C-order (z slowest); the whole
// volume is the block at 0 with the volume's size, a pooled brick is smaller.
template <typename T>
struct VoxelBlock {
    const T* data;
    int x0, y0, z0;
    i64 stride_y, stride_z;
};

struct TFParams {
    const float* table;  // n x 4 straight RGBA, alpha per reference step
    int n;
    float lo, inv_range;  // u = (v - lo) * inv_range
};

struct ShadingParams {
    int enabled;
    float ka, kd, ks, shininess;
};

struct MarchParams {
    float step;              // world distance between samples
    float opacity_exponent;  // step / ref_step
    float ert;               // stop once alpha >= ert (1 disables)
    int jitter;              // 1: each ray's samples start at its own fraction of a step (ray_jitter)
    ShadingParams shading;
};

// Premultiplied RGBA accumulated front to back.
struct Rgba {
    float r, g, b, a;
};

}  // namespace lfdvr
