// One rank's part of a distributed render (rank_render.cpp, docs/distributed.md).
#pragma once
#include <vector>

#include "core.h"

namespace lfdvr {

// The plan of the bricks in box [box_lo, box_hi) (brick coordinates) of the
// global grid v.grid, classified from the block b of voxels that v.data holds;
// every other brick is empty. The block must hold the box's voxels up to and
// including the layer past its upper faces (std::invalid_argument otherwise).
PreparedBricks prepare_rank(const VolumeRef& v, const LocalBlock& b, const TFParams& tf, const CameraParams& cam,
                            int brick_size, int leaf_size, const int box_lo[3], const int box_hi[3]);
// The empty flags of every brick (1 outside the box), classified from the block.
std::vector<u8> rank_brick_empty(const VolumeRef& v, const LocalBlock& b, const TFParams& tf, int brick_size,
                                 const int box_lo[3], const int box_hi[3]);
// The brick pass of such a plan (in.block set): per view, the composite of
// the rank's own sub-buffers. With shading the block must also hold the apron.
void execute_rank(const RenderInputs& in, const PreparedBricks& prepared, float* image, RenderStats& st);
// The index-space ray origin q0 of every view (views x 3, as index_ray computes it).
std::vector<float> view_eyes(const GridParams& g, const CameraParams& cam);
// Per view, the union of the plan's sub-buffer rectangles (empty: all 0).
std::vector<PixelRect> view_bounds(const Plan& p, int views);

}  // namespace lfdvr
