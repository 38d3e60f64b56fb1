// What the CUDA backend uploads for one render, built by the same code that
// the CPU backend renders from: the launch parameters from the render's
// inputs, and the brick pass's records from its plan (entries grouped by
// entries_by_brick, the pool laid out by pool_layout).
#pragma once
#include <vector>

#include "core.h"
#include "cuda_launch.h"

namespace lfdvr {

struct LaunchArrays {
    std::vector<BrickLaunch> bricks;      // by render position
    std::vector<EntryLaunch> entries;     // grouped by render position, plan order within
    std::vector<i64> entry_index;         // plan entry of each launch entry
    std::vector<i64> pixel_start;         // entries + 1: prefix sum of the rectangles' areas
    std::vector<i64> brick_entry_offset;  // bricks + 1: the entries of render position k
    std::vector<SubBuffer> buffers;       // plan order, offsets in floats
    std::vector<i64> view_buffer_offset;  // views + 1
    i64 pool_voxels = 0;
    i64 sub_buffer_floats = 0;
};

LaunchParams make_launch_params(const RenderInputs& in);
LaunchArrays make_launch_arrays(const GridParams& g, const Plan& plan, int views, int apron);

// One field of a launch record as the host compiler lays it out: numpy's
// format ('<f4', '<i4', '<i8', '<u8'), its offset and its shape (count per
// axis), and its C++ member path (for the device compiler's check).
struct RecordField {
    std::string name, format, member;
    long offset;
    std::vector<long> shape;
};
struct RecordLayout {
    std::string name;
    long size;
    std::vector<RecordField> fields;
};
std::vector<RecordLayout> record_layouts();

}  // namespace lfdvr
