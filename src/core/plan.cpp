// The per-time-step plan (the pipeline's steps 3-5, docs/architecture.md): global render order,
// per-view front-to-back lists and sub-buffer minimisation, and an exact,
// ray-by-ray checker of any plan. See docs/subbuffers.md for the proof that
// the plans made here keep front-to-back order for every pixel.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <queue>
#include <stdexcept>

#include "core.h"

namespace lfdvr {

namespace {

struct D3 {
    double x, y, z;
};
D3 d3(V3 v) { return D3{v.x, v.y, v.z}; }
D3 operator-(D3 a, D3 b) { return D3{a.x - b.x, a.y - b.y, a.z - b.z}; }
double ddot(D3 a, D3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }

// Index-space boundaries of the bricks along one axis: b*size, the last at n-1.
std::vector<double> brick_planes(int n, const BrickGrid& bg, int axis) {
    std::vector<double> p(bg.nb[axis] + 1);
    for (int b = 0; b < bg.nb[axis]; ++b) p[b] = (double)b * bg.size;
    p[bg.nb[axis]] = n - 1;
    return p;
}

// The geometry of one view: camera position and the mapping of world points to pixels.
struct ViewGeometry {
    D3 eye, f, r, u;
    double ox, oy, focus, half_w, half_h;
    int width, height;

    ViewGeometry(const CameraParams& c, int i, int j) {
        f = d3(c.forward), r = d3(c.right), u = d3(c.up);
        ox = (i - 0.5 * (c.nu - 1)) * c.bx;
        oy = -(j - 0.5 * (c.nv - 1)) * c.by;
        D3 cen = d3(c.center);
        eye = D3{cen.x + ox * r.x + oy * u.x, cen.y + ox * r.y + oy * u.y, cen.z + ox * r.z + oy * u.z};
        focus = c.focus, half_w = c.half_w, half_h = c.half_h;
        width = c.width, height = c.height;
    }
    // Depth and (for depth > 0) continuous pixel coordinates of a world point.
    void project(D3 p, double& px, double& py, double& depth) const {
        D3 rel = p - eye;
        depth = ddot(rel, f);
        px = py = 0.0;
        if (depth <= 0.0) return;
        double a = ox + focus * ddot(rel, r) / depth;
        double b = oy + focus * ddot(rel, u) / depth;
        px = (a / half_w + 1.0) * 0.5 * width - 0.5;
        py = (1.0 - b / half_h) * 0.5 * height - 0.5;
    }
};

// Conservative rectangle of the pixels whose rays can take samples in a box
// with these 8 projected corners; empty (x0 >= x1) when none can. `margin` is
// the pixel error of the float rays against this double-precision projection.
PixelRect corner_rect(const double* px, const double* py, const double* depth, double eye_error,
                      const ViewGeometry& vg) {
    double zmin = 1e300, zmax = -1e300;
    for (int c = 0; c < 8; ++c) zmin = std::min(zmin, depth[c]), zmax = std::max(zmax, depth[c]);
    if (zmax < 0.0) return PixelRect{0, 0, 0, 0};  // wholly behind the camera: rays go forward
    const double px_per_slope = 0.5 * vg.width * vg.focus / vg.half_w;
    const double margin = 1.0 + (eye_error / std::max(zmin, 1e-300) + 1e-6) * px_per_slope;
    if (zmin <= 0.0 || margin > vg.width + vg.height) return PixelRect{0, 0, vg.width, vg.height};
    double x0 = 1e300, x1 = -1e300, y0 = 1e300, y1 = -1e300;
    for (int c = 0; c < 8; ++c) {
        x0 = std::min(x0, px[c]), x1 = std::max(x1, px[c]);
        y0 = std::min(y0, py[c]), y1 = std::max(y1, py[c]);
    }
    auto lo = [&](double v, int n) { return (int)std::clamp(std::floor(v - margin), 0.0, (double)n); };
    auto hi = [&](double v, int n) { return (int)std::clamp(std::ceil(v + margin) + 1.0, 0.0, (double)n); };
    PixelRect r{lo(x0, vg.width), lo(y0, vg.height), hi(x1, vg.width), hi(y1, vg.height)};
    if (r.x0 >= r.x1 || r.y0 >= r.y1) r = PixelRect{0, 0, 0, 0};
    return r;
}

// The eye's brick as the kernels see it: the brick of q(0) (the float ray
// origin, computed exactly as index_ray does), clamped into the grid. Brick
// indices along any ray move monotonically away from it, axis by axis.
void eye_brick(const GridParams& g, const BrickGrid& bg, const CameraParams& cam, int i, int j, int e[3]) {
    V3 o, d;
    view_ray(cam, i, j, 0, 0, o, d);
    V3 q0 = mul(o - g.origin, g.inv_spacing);
    const int n[3] = {g.nx, g.ny, g.nz};
    for (int a = 0; a < 3; ++a) {
        float c = comp(q0, a);
        e[a] = c < 0.0f ? 0 : region_index(fminf(c, (float)n[a]), (float)bg.size, bg.nb[a]);
    }
}

// Front-to-back list of one view: a topological order of the "in front of"
// relation of the brick grid (flood fill from the eye's brick: a brick is
// ready once its neighbours towards the eye are done), taking among the
// ready bricks the one earliest in the global render order.
void view_list(const GridParams& g, const BrickGrid& bg, const std::vector<int>& render_index, const CameraParams& cam,
               int view, std::vector<PlanEntry>& out) {
    const int i = view % cam.nu, j = view / cam.nu;
    ViewGeometry vg(cam, i, j);
    const int n[3] = {g.nx, g.ny, g.nz};
    std::vector<double> planes[3];
    for (int a = 0; a < 3; ++a) planes[a] = brick_planes(n[a], bg, a);
    // Project the lattice of brick corners once.
    const int lx = bg.nb[0] + 1, ly = bg.nb[1] + 1, lz = bg.nb[2] + 1;
    std::vector<double> px((size_t)lx * ly * lz), py(px.size()), depth(px.size());
    double scale = std::max({std::fabs(vg.eye.x), std::fabs(vg.eye.y), std::fabs(vg.eye.z)});
    D3 org = d3(g.origin), sp = d3(g.spacing);
    for (int z = 0; z < lz; ++z)
        for (int y = 0; y < ly; ++y)
            for (int x = 0; x < lx; ++x) {
                size_t idx = ((size_t)z * ly + y) * lx + x;
                D3 p{org.x + planes[0][x] * sp.x, org.y + planes[1][y] * sp.y, org.z + planes[2][z] * sp.z};
                vg.project(p, px[idx], py[idx], depth[idx]);
                scale = std::max({scale, std::fabs(p.x), std::fabs(p.y), std::fabs(p.z)});
            }
    // Float positions err by a few ulps of the largest coordinate.
    const double eye_error = 1e-6 * (1.0 + scale);
    int e[3];
    eye_brick(g, bg, cam, i, j, e);
    const int count = bg.count();
    std::vector<signed char> indeg(count);
    for (int id = 0; id < count; ++id) {
        int c[3];
        bg.coords(id, c);
        indeg[id] = (c[0] != e[0]) + (c[1] != e[1]) + (c[2] != e[2]);
    }
    std::vector<int> pass;  // ready bricks that are empty or invisible: no list slot
    std::priority_queue<std::pair<int, int>, std::vector<std::pair<int, int>>, std::greater<>> ready;
    auto push = [&](int id, const PixelRect& rect) {
        if (render_index[id] < 0 || rect.x0 >= rect.x1) pass.push_back(id);
        else ready.push({render_index[id], id});
    };
    auto rect_of = [&](int id) {
        int c[3];
        bg.coords(id, c);
        double cx[8], cy[8], cd[8];
        for (int k = 0; k < 8; ++k) {
            size_t idx = ((size_t)(c[2] + (k >> 2)) * ly + (c[1] + ((k >> 1) & 1))) * lx + (c[0] + (k & 1));
            cx[k] = px[idx], cy[k] = py[idx], cd[k] = depth[idx];
        }
        return corner_rect(cx, cy, cd, eye_error, vg);
    };
    std::vector<PixelRect> rects(count, PixelRect{0, 0, 0, 0});
    int start = bg.id(e[0], e[1], e[2]);
    if (render_index[start] >= 0) rects[start] = rect_of(start);
    push(start, rects[start]);
    while (!pass.empty() || !ready.empty()) {
        int id;
        if (!pass.empty()) {
            id = pass.back();
            pass.pop_back();
        } else {
            id = ready.top().second;
            ready.pop();
            out.push_back(PlanEntry{view, id, -1, rects[id]});
        }
        int c[3];
        bg.coords(id, c);
        for (int a = 0; a < 3; ++a) {
            for (int s = -1; s <= 1; s += 2) {
                // Forward neighbours: one step further from the eye's brick.
                if (c[a] != e[a] && (c[a] - e[a] > 0) != (s > 0)) continue;
                int nc[3] = {c[0], c[1], c[2]};
                nc[a] += s;
                if (nc[a] < 0 || nc[a] >= bg.nb[a]) continue;
                int nid = bg.id(nc[0], nc[1], nc[2]);
                if (--indeg[nid] == 0) {
                    if (render_index[nid] >= 0) rects[nid] = rect_of(nid);
                    push(nid, rects[nid]);
                }
            }
        }
    }
}

PixelRect rect_union(PixelRect a, PixelRect b) {
    return PixelRect{std::min(a.x0, b.x0), std::min(a.y0, b.y0), std::max(a.x1, b.x1), std::max(a.y1, b.y1)};
}

}  // namespace

void assign_buffer_offsets(Plan& p) {
    i64 off = 0;
    for (SubBuffer& b : p.buffers) {
        b.offset = off;
        off += 4 * (i64)(b.rect.x1 - b.rect.x0) * (b.rect.y1 - b.rect.y0);
    }
    p.pool_floats = off;
}

Plan make_plan(const GridParams& g, const BrickGrid& bg, const std::vector<u8>& brick_empty, const CameraParams& cam) {
    Plan p;
    p.bricks = bg;
    const int views = cam.nu * cam.nv;
    double t0 = now_seconds();
    // Global render order: non-empty bricks by distance of their centre from the rig centre.
    std::vector<std::pair<double, int>> order;
    const int n[3] = {g.nx, g.ny, g.nz};
    for (int id = 0; id < bg.count(); ++id) {
        if (brick_empty[id]) continue;
        int c[3];
        bg.coords(id, c);
        double d2 = 0;
        for (int a = 0; a < 3; ++a) {
            double lo = (double)c[a] * bg.size;
            double hi = c[a] == bg.nb[a] - 1 ? n[a] - 1 : (double)(c[a] + 1) * bg.size;
            double w = comp(g.origin, a) + 0.5 * (lo + hi) * comp(g.spacing, a) - comp(cam.center, a);
            d2 += w * w;
        }
        order.push_back({d2, id});
    }
    std::sort(order.begin(), order.end());
    p.render_index.assign(bg.count(), -1);
    for (size_t k = 0; k < order.size(); ++k) {
        p.render_order.push_back(order[k].second);
        p.render_index[order[k].second] = (int)k;
    }
    double t1 = now_seconds();
    std::vector<std::vector<PlanEntry>> lists(views);
#pragma omp parallel for schedule(dynamic, 1)
    for (int v = 0; v < views; ++v) view_list(g, bg, p.render_index, cam, v, lists[v]);
    double t2 = now_seconds();
    // Sub-buffer minimisation: a view's list is cut into maximal runs whose
    // render indices increase; each run shares one sub-buffer sized to the
    // union of its bricks' projections (proof in docs/subbuffers.md).
    std::vector<std::vector<SubBuffer>> bufs(views);
#pragma omp parallel for schedule(dynamic, 4)
    for (int v = 0; v < views; ++v) {
        int prev = -1;
        for (PlanEntry& e : lists[v]) {
            int ri = p.render_index[e.brick];
            if (bufs[v].empty() || ri < prev) bufs[v].push_back(SubBuffer{e.rect, 0});
            else bufs[v].back().rect = rect_union(bufs[v].back().rect, e.rect);
            e.buffer = (int)bufs[v].size() - 1;  // local for now
            prev = ri;
        }
    }
    p.view_entry_offset.assign(views + 1, 0);
    p.view_buffer_offset.assign(views + 1, 0);
    for (int v = 0; v < views; ++v) {
        p.view_entry_offset[v + 1] = p.view_entry_offset[v] + (i64)lists[v].size();
        p.view_buffer_offset[v + 1] = p.view_buffer_offset[v] + (i64)bufs[v].size();
    }
    p.entries.reserve(p.view_entry_offset[views]);
    p.buffers.reserve(p.view_buffer_offset[views]);
    for (int v = 0; v < views; ++v) {
        for (PlanEntry e : lists[v]) {
            e.buffer += (int)p.view_buffer_offset[v];
            p.entries.push_back(e);
        }
        for (const SubBuffer& b : bufs[v]) {
            p.buffers.push_back(b);
            p.buffer_view.push_back(v);
        }
    }
    assign_buffer_offsets(p);
    double t3 = now_seconds();
    p.t_order = t1 - t0, p.t_lists = t2 - t1, p.t_minimise = t3 - t2;
    return p;
}

namespace {

// Follows one ray's samples and records each change of brick.
struct BrickTrace {
    GridParams g;
    const BrickGrid* bg;
    int last = -1;
    std::vector<int>* visited;
    bool operator()(int, V3 q) {
        const float s = (float)bg->size;
        int id =
            bg->id(region_index(q.x, s, bg->nb[0]), region_index(q.y, s, bg->nb[1]), region_index(q.z, s, bg->nb[2]));
        if (id != last) visited->push_back(id);
        last = id;
        return true;
    }
    bool run(const IndexRay& r, int k0, int k1, int& taken) { return run_each(*this, r, k0, k1, taken); }
};

}  // namespace

i64 check_plan(const GridParams& g, const MarchParams& m, const CameraParams& cam, const Plan& p,
               const std::vector<u8>& brick_empty, int max_report, std::vector<std::string>& report) {
    const int views = cam.nu * cam.nv;
    const BrickGrid& bg = p.bricks;
    i64 bad = 0;
    // The structure first: each entry renders into a sub-buffer of its own
    // view that holds its whole rectangle.
    for (const PlanEntry& e : p.entries) {
        const PixelRect& b = p.buffers[e.buffer].rect;
        if (p.buffer_view[e.buffer] != e.view || e.rect.x0 < b.x0 || e.rect.y0 < b.y0 || e.rect.x1 > b.x1 ||
            e.rect.y1 > b.y1) {
            if ((int)report.size() < max_report) {
                char msg[160];
                snprintf(msg, sizeof msg, "view %d: brick %d's rectangle is not inside its sub-buffer %d of that view",
                         e.view, e.brick, e.buffer);
                report.push_back(msg);
            }
            ++bad;
        }
    }
    for (int v = 0; v < views; ++v) {
        std::vector<int> entry_of(bg.count(), -1);
        for (i64 e = p.view_entry_offset[v]; e < p.view_entry_offset[v + 1]; ++e) entry_of[p.entries[e].brick] = (int)e;
        const int vi = v % cam.nu, vj = v / cam.nu;
        for (int y = 0; y < cam.height; ++y)
            for (int x = 0; x < cam.width; ++x) {
                V3 o, d;
                view_ray(cam, vi, vj, x, y, o, d);
                IndexRay r = index_ray(g, m, o, d);
                std::vector<int> visited;
                BrickTrace trace{g, &bg, -1, &visited};
                float kmin, kmax;
                V3 hi = v3((float)(g.nx - 1), (float)(g.ny - 1), (float)(g.nz - 1));
                if (box_range(r, v3(0, 0, 0), hi, kmin, kmax)) march_owned(r, kmin, kmax, DomainOwner{g}, trace);
                int prev_buf = -1, prev_brick = -1;
                std::string why;
                for (int id : visited) {
                    if (brick_empty[id]) continue;
                    char msg[256];
                    int e = entry_of[id];
                    if (e < 0) {
                        snprintf(msg, sizeof msg, "brick %d is sampled but not in the view's list", id);
                        why = msg;
                        break;
                    }
                    const PlanEntry& pe = p.entries[e];
                    if (x < pe.rect.x0 || x >= pe.rect.x1 || y < pe.rect.y0 || y >= pe.rect.y1) {
                        snprintf(msg, sizeof msg, "brick %d is sampled outside its projection rectangle", id);
                        why = msg;
                        break;
                    }
                    if (pe.buffer < prev_buf) {
                        snprintf(msg, sizeof msg,
                                 "brick %d (sub-buffer %d) lies behind brick %d (sub-buffer %d) "
                                 "but its sub-buffer is composited first",
                                 id, pe.buffer, prev_brick, prev_buf);
                        why = msg;
                        break;
                    }
                    if (pe.buffer == prev_buf && p.render_index[id] < p.render_index[prev_brick]) {
                        snprintf(msg, sizeof msg,
                                 "bricks %d then %d share sub-buffer %d but render in the "
                                 "opposite order",
                                 prev_brick, id, pe.buffer);
                        why = msg;
                        break;
                    }
                    prev_buf = pe.buffer, prev_brick = id;
                }
                if (!why.empty()) {
                    if ((int)report.size() < max_report) {
                        char head[96];
                        snprintf(head, sizeof head, "view (%d, %d) pixel (%d, %d): ", vi, vj, x, y);
                        report.push_back(head + why);
                    }
                    ++bad;
                }
            }
    }
    return bad;
}

}  // namespace lfdvr

namespace lfdvr {

std::vector<std::vector<i64>> entries_by_brick(const Plan& p) {
    std::vector<std::vector<i64>> out(p.render_order.size());
    for (i64 e = 0; e < (i64)p.entries.size(); ++e) {
        const int pos = p.render_index[p.entries[e].brick];
        if (pos < 0) throw std::invalid_argument("plan entry of a brick that is not in the render order");
        out[pos].push_back(e);
    }
    return out;
}

PoolLayout pool_layout(const GridParams& g, const Plan& plan, int apron) {
    PoolLayout layout;
    const size_t n = plan.render_order.size();
    layout.ranges.resize(n);
    layout.offset.assign(n + 1, 0);
    for (size_t k = 0; k < n; ++k) {
        const VoxelRange r = brick_voxels(g, plan.bricks, plan.render_order[k], apron);
        layout.ranges[k] = r;
        layout.offset[k + 1] =
            layout.offset[k] + (i64)(r.hi[0] - r.lo[0] + 1) * (r.hi[1] - r.lo[1] + 1) * (r.hi[2] - r.lo[2] + 1);
    }
    return layout;
}

}  // namespace lfdvr
