// The planning half of the brick renderer (the paper's steps 2-5, docs/architecture.md) for one
// time step: ESS of bricks (and of the leaves skipped inside them), then the
// plan. It runs without the GIL, so a stream plans step t + 1 meanwhile.
#include "core.h"

namespace lfdvr {

namespace {

// The second level of the in-brick skipping: a group of 2 x 2 x 2 leaves is
// empty when all of its leaves are.
void group_leaves(PreparedBricks& p) {
    const int* nl = p.leaves.nb;
    for (int a = 0; a < 3; ++a) p.groups[a] = (nl[a] + 1) / 2;
    p.group_empty.assign((size_t)p.groups[0] * p.groups[1] * p.groups[2], 1);
    for (int z = 0; z < nl[2]; ++z)
        for (int y = 0; y < nl[1]; ++y)
            for (int x = 0; x < nl[0]; ++x)
                if (!p.leaf_empty[p.leaves.id(x, y, z)])
                    p.group_empty[((size_t)(z / 2) * p.groups[1] + y / 2) * p.groups[0] + x / 2] = 0;
}

}  // namespace

PreparedBricks prepare_bricked(const VolumeRef& v, const TFParams& tf, const CameraParams& cam, int brick_size,
                               int leaf_size) {
    PreparedBricks p;
    RenderStats& st = p.stats;
    double t0 = now_seconds();
    BrickGrid bg = make_brick_grid(v.grid, brick_size);
    std::vector<MinMax> mm;
    if (leaf_size > 0) {
        p.leaves = make_brick_grid(v.grid, leaf_size);
        std::vector<MinMax> leaf_mm = brick_minmax(v, p.leaves);
        p.leaf_empty.resize(leaf_mm.size());
        for (size_t i = 0; i < leaf_mm.size(); ++i) p.leaf_empty[i] = tf_range_empty(tf, leaf_mm[i].lo, leaf_mm[i].hi);
        // Leaves that tile the bricks give the bricks' ranges without a second pass.
        if (brick_size % leaf_size == 0) mm = merge_minmax(p.leaves, leaf_mm, bg);
    }
    if (mm.empty()) mm = brick_minmax(v, bg);
    p.brick_empty.resize(bg.count());
    for (int id = 0; id < bg.count(); ++id) p.brick_empty[id] = tf_range_empty(tf, mm[id].lo, mm[id].hi);
    st.t_ess = now_seconds() - t0;
    plan_prepared(p, v.grid, bg, cam);
    return p;
}

void plan_prepared(PreparedBricks& p, const GridParams& g, const BrickGrid& bg, const CameraParams& cam) {
    RenderStats& st = p.stats;
    if (!p.leaf_empty.empty()) group_leaves(p);
    p.plan = make_plan(g, bg, p.brick_empty, cam);
    st.t_order = p.plan.t_order, st.t_lists = p.plan.t_lists, st.t_minimise = p.plan.t_minimise;
    st.bricks = bg.count();
    st.nonempty_bricks = (i64)p.plan.render_order.size();
    st.sub_buffers = (i64)p.plan.buffers.size();
    st.sub_buffer_bytes = p.plan.pool_floats * (i64)sizeof(float);
    p.grid = g;
    p.camera = cam;
}

}  // namespace lfdvr
