// The one portability layer of the kernels: the qualifier macro and the few
// maths helpers that device code may use. Kernel headers include only each
// other and this file: no STL, no <cmath> outside this header, so that NVRTC
// (which has no standard headers) compiles exactly what the CPU compiles.
#pragma once

#if defined(__CUDACC__) || defined(__CUDACC_RTC__)
#define LFDVR_GPU 1
#define LFDVR_HD __host__ __device__ __forceinline__
#else
#include <math.h>
#if defined(__GNUC__)
// As __forceinline__ on the GPU: the per-sample functions must fold into the
// marching loops (GCC otherwise keeps trilinear as a call per sample).
#define LFDVR_HD inline __attribute__((always_inline))
#else
#define LFDVR_HD inline
#endif
#endif

namespace lfdvr {

typedef unsigned char u8;
typedef unsigned short u16;
typedef signed char i8;
typedef short i16;
typedef long long i64;

// float16 voxels are stored as raw bits; the conversion is exact on both sides.
struct Half {
    u16 bits;
};

LFDVR_HD float half_to_float(u16 h) {
    unsigned sign = (unsigned)(h & 0x8000u) << 16;
    unsigned exp = (h >> 10) & 0x1fu;
    unsigned mant = h & 0x3ffu;
    unsigned bits;
    if (exp == 0) {
        if (mant == 0) {
            bits = sign;
        } else {  // subnormal: normalise
            int e = -1;
            do {
                ++e;
                mant <<= 1;
            } while ((mant & 0x400u) == 0);
            bits = sign | ((unsigned)(112 - e) << 23) | ((mant & 0x3ffu) << 13);
        }
    } else if (exp == 31) {
        bits = sign | 0x7f800000u | (mant << 13);
    } else {
        bits = sign | ((exp + 112) << 23) | (mant << 13);
    }
    union {
        unsigned u;
        float f;
    } cvt;
    cvt.u = bits;
    return cvt.f;
}

LFDVR_HD float load_voxel(const float* p, i64 i) { return p[i]; }
LFDVR_HD float load_voxel(const u8* p, i64 i) { return (float)p[i]; }
LFDVR_HD float load_voxel(const u16* p, i64 i) { return (float)p[i]; }
LFDVR_HD float load_voxel(const i8* p, i64 i) { return (float)p[i]; }
LFDVR_HD float load_voxel(const i16* p, i64 i) { return (float)p[i]; }
LFDVR_HD float load_voxel(const Half* p, i64 i) { return half_to_float(p[i].bits); }

LFDVR_HD int clampi(int v, int lo, int hi) { return v < lo ? lo : (v > hi ? hi : v); }
LFDVR_HD int mini(int a, int b) { return a < b ? a : b; }
LFDVR_HD int maxi(int a, int b) { return a > b ? a : b; }
// Plain comparisons: fminf/fmaxf's NaN rules make x86 compilers call libm.
// minf/maxf are for operands that are never NaN; clampf maps NaN to lo
// (as fminf(fmaxf(v, lo), hi) does).
LFDVR_HD float minf(float a, float b) { return a < b ? a : b; }
LFDVR_HD float maxf(float a, float b) { return a > b ? a : b; }
LFDVR_HD float clampf(float v, float lo, float hi) { return v > lo ? (v < hi ? v : hi) : lo; }
// True for NaN and +-Inf (stays correct without -ffast-math, which we never use).
LFDVR_HD bool not_finite(float v) { return !(fabsf(v) <= 3.402823466e38f); }

struct V3 {
    float x, y, z;
};

LFDVR_HD V3 v3(float x, float y, float z) {
    V3 r;
    r.x = x;
    r.y = y;
    r.z = z;
    return r;
}
LFDVR_HD V3 operator+(V3 a, V3 b) { return v3(a.x + b.x, a.y + b.y, a.z + b.z); }
LFDVR_HD V3 operator-(V3 a, V3 b) { return v3(a.x - b.x, a.y - b.y, a.z - b.z); }
LFDVR_HD V3 operator*(float s, V3 a) { return v3(s * a.x, s * a.y, s * a.z); }
LFDVR_HD V3 mul(V3 a, V3 b) { return v3(a.x * b.x, a.y * b.y, a.z * b.z); }
LFDVR_HD float dot(V3 a, V3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
LFDVR_HD V3 normalize(V3 a) { return (1.0f / sqrtf(dot(a, a))) * a; }
LFDVR_HD float comp(V3 a, int axis) { return axis == 0 ? a.x : (axis == 1 ? a.y : a.z); }

}  // namespace lfdvr
