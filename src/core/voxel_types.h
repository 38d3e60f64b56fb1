// The typed voxels of a VolumeRef: with_voxels calls f with a pointer of the volume's sample type
// (one template instance per dtype), whole_volume makes its block.
#pragma once
#include "core.h"

namespace lfdvr {

template <class F>
auto with_voxels(const VolumeRef& v, F&& f) {
    switch (v.dtype) {
        case Dtype::U8: return f(static_cast<const u8*>(v.data));
        case Dtype::U16: return f(static_cast<const u16*>(v.data));
        case Dtype::I8: return f(static_cast<const i8*>(v.data));
        case Dtype::I16: return f(static_cast<const i16*>(v.data));
        case Dtype::F16: return f(static_cast<const Half*>(v.data));
        default: return f(static_cast<const float*>(v.data));
    }
}

template <typename T>
VoxelBlock<T> whole_volume(const T* data, const GridParams& g) {
    return VoxelBlock<T>{data, 0, 0, 0, (i64)g.nx, (i64)g.nx * g.ny};
}

}  // namespace lfdvr
