#include "launch_arrays.h"

#include <cstddef>
#include <type_traits>

namespace lfdvr {

LaunchParams make_launch_params(const RenderInputs& in) {
    LaunchParams p;
    p.cam = in.camera;
    p.grid = in.volume.grid;
    p.march = in.march;
    p.tf_n = in.tf.n;
    p.tf_lo = in.tf.lo;
    p.tf_inv_range = in.tf.inv_range;
    return p;
}

LaunchArrays make_launch_arrays(const GridParams& g, const Plan& plan, int views, int apron) {
    LaunchArrays L;
    const BrickGrid& bg = plan.bricks;
    const PoolLayout layout = pool_layout(g, plan, apron);
    const size_t n = plan.render_order.size();
    L.bricks.resize(n);
    for (size_t k = 0; k < n; ++k) {
        const VoxelRange& r = layout.ranges[k];
        BrickLaunch& b = L.bricks[k];
        b = BrickLaunch{};
        b.pool_offset = layout.offset[k];
        b.x0 = r.lo[0], b.y0 = r.lo[1], b.z0 = r.lo[2];
        b.sx = r.hi[0] - r.lo[0] + 1, b.sy = r.hi[1] - r.lo[1] + 1, b.sz = r.hi[2] - r.lo[2] + 1;
        int c[3];
        bg.coords(plan.render_order[k], c);
        b.bx = c[0], b.by = c[1], b.bz = c[2];
        b.size = bg.size;
        b.nbx = bg.nb[0], b.nby = bg.nb[1], b.nbz = bg.nb[2];
    }
    L.pool_voxels = layout.size();

    const std::vector<std::vector<i64>> by_brick = entries_by_brick(plan);
    L.brick_entry_offset.assign(n + 1, 0);
    L.pixel_start.push_back(0);
    for (size_t k = 0; k < n; ++k) {
        for (i64 e : by_brick[k]) {
            const PlanEntry& pe = plan.entries[e];
            EntryLaunch el{};
            el.render_pos = (int)k, el.view = pe.view, el.buffer = pe.buffer;
            el.x0 = pe.rect.x0, el.y0 = pe.rect.y0, el.x1 = pe.rect.x1, el.y1 = pe.rect.y1;
            L.entries.push_back(el);
            L.entry_index.push_back(e);
            const i64 area = (i64)std::max(pe.rect.x1 - pe.rect.x0, 0) * std::max(pe.rect.y1 - pe.rect.y0, 0);
            L.pixel_start.push_back(L.pixel_start.back() + area);
        }
        L.brick_entry_offset[k + 1] = (i64)L.entries.size();
    }

    L.buffers = plan.buffers;
    L.sub_buffer_floats = plan.pool_floats;
    L.view_buffer_offset.assign(views + 1, 0);
    for (int v : plan.buffer_view) ++L.view_buffer_offset[v + 1];
    for (int v = 0; v < views; ++v) L.view_buffer_offset[v + 1] += L.view_buffer_offset[v];
    return L;
}

namespace {

template <typename T>
const char* format_of() {
    if constexpr (std::is_same_v<T, float>) return "<f4";
    else if constexpr (std::is_same_v<T, int>) return "<i4";
    else if constexpr (std::is_same_v<T, i64>) return "<i8";
    else {
        static_assert(std::is_same_v<T, unsigned long long> || std::is_pointer_v<T>, "unknown record field type");
        return "<u8";  // device addresses
    }
}

template <typename T>
void add_field(RecordLayout& r, const char* name, const std::string& member, long offset) {
    if constexpr (std::is_same_v<T, V3>) {
        for (int a = 0; a < 3; ++a)
            r.fields.push_back({std::string(name) + "_" + "xyz"[a],
                                "<f4",
                                member + "." + "xyz"[a],
                                offset + (long)(a * sizeof(float)),
                                {}});
    } else if constexpr (std::is_array_v<T>) {
        using E = std::remove_all_extents_t<T>;
        std::vector<long> shape{(long)std::extent_v<T, 0>};
        if (std::rank_v<T> == 2) shape.push_back((long)std::extent_v<T, 1>);
        r.fields.push_back({name, format_of<E>(), member, offset, shape});
    } else {
        r.fields.push_back({name, format_of<T>(), member, offset, {}});
    }
}

}  // namespace

// The table every reader of the records (numpy dtypes, the NVRTC layout
// check) is built from: the host compiler's sizeof and offsetof.
#define LFDVR_FIELD(S, name, member) \
    add_field<std::remove_cv_t<decltype(S::member)>>(r, name, #member, (long)offsetof(S, member))
#define LFDVR_NESTED(S, T, name, member)                                        \
    add_field<std::remove_cv_t<decltype(T::name)>>(r, #name, #member "." #name, \
                                                   (long)(offsetof(S, member) + offsetof(T, name)))

std::vector<RecordLayout> record_layouts() {
    std::vector<RecordLayout> out;
    {
        RecordLayout r{"LaunchParams", (long)sizeof(LaunchParams), {}};
        using C = CameraParams;
        using G = GridParams;
        using M = MarchParams;
        using S = ShadingParams;
        LFDVR_NESTED(LaunchParams, C, center, cam);
        LFDVR_NESTED(LaunchParams, C, forward, cam);
        LFDVR_NESTED(LaunchParams, C, right, cam);
        LFDVR_NESTED(LaunchParams, C, up, cam);
        LFDVR_NESTED(LaunchParams, C, focus, cam);
        LFDVR_NESTED(LaunchParams, C, half_w, cam);
        LFDVR_NESTED(LaunchParams, C, half_h, cam);
        LFDVR_NESTED(LaunchParams, C, bx, cam);
        LFDVR_NESTED(LaunchParams, C, by, cam);
        LFDVR_NESTED(LaunchParams, C, nu, cam);
        LFDVR_NESTED(LaunchParams, C, nv, cam);
        LFDVR_NESTED(LaunchParams, C, width, cam);
        LFDVR_NESTED(LaunchParams, C, height, cam);
        LFDVR_NESTED(LaunchParams, G, nx, grid);
        LFDVR_NESTED(LaunchParams, G, ny, grid);
        LFDVR_NESTED(LaunchParams, G, nz, grid);
        LFDVR_NESTED(LaunchParams, G, origin, grid);
        LFDVR_NESTED(LaunchParams, G, spacing, grid);
        LFDVR_NESTED(LaunchParams, G, inv_spacing, grid);
        LFDVR_NESTED(LaunchParams, M, step, march);
        LFDVR_NESTED(LaunchParams, M, opacity_exponent, march);
        LFDVR_NESTED(LaunchParams, M, ert, march);
        LFDVR_NESTED(LaunchParams, M, jitter, march);
        const long sh = (long)(offsetof(LaunchParams, march) + offsetof(M, shading));
        add_field<int>(r, "shading", "march.shading.enabled", sh + (long)offsetof(S, enabled));
        add_field<float>(r, "ka", "march.shading.ka", sh + (long)offsetof(S, ka));
        add_field<float>(r, "kd", "march.shading.kd", sh + (long)offsetof(S, kd));
        add_field<float>(r, "ks", "march.shading.ks", sh + (long)offsetof(S, ks));
        add_field<float>(r, "shininess", "march.shading.shininess", sh + (long)offsetof(S, shininess));
        LFDVR_FIELD(LaunchParams, "tf_n", tf_n);
        LFDVR_FIELD(LaunchParams, "tf_lo", tf_lo);
        LFDVR_FIELD(LaunchParams, "tf_inv_range", tf_inv_range);
        out.push_back(r);
    }
    {
        RecordLayout r{"BrickLaunch", (long)sizeof(BrickLaunch), {}};
        LFDVR_FIELD(BrickLaunch, "pool_offset", pool_offset);
        LFDVR_FIELD(BrickLaunch, "x0", x0);
        LFDVR_FIELD(BrickLaunch, "y0", y0);
        LFDVR_FIELD(BrickLaunch, "z0", z0);
        LFDVR_FIELD(BrickLaunch, "sx", sx);
        LFDVR_FIELD(BrickLaunch, "sy", sy);
        LFDVR_FIELD(BrickLaunch, "sz", sz);
        LFDVR_FIELD(BrickLaunch, "bx", bx);
        LFDVR_FIELD(BrickLaunch, "by", by);
        LFDVR_FIELD(BrickLaunch, "bz", bz);
        LFDVR_FIELD(BrickLaunch, "ax", ax);
        LFDVR_FIELD(BrickLaunch, "ay", ay);
        LFDVR_FIELD(BrickLaunch, "az", az);
        LFDVR_FIELD(BrickLaunch, "size", size);
        LFDVR_FIELD(BrickLaunch, "nbx", nbx);
        LFDVR_FIELD(BrickLaunch, "nby", nby);
        LFDVR_FIELD(BrickLaunch, "nbz", nbz);
        out.push_back(r);
    }
    {
        RecordLayout r{"EntryLaunch", (long)sizeof(EntryLaunch), {}};
        LFDVR_FIELD(EntryLaunch, "render_pos", render_pos);
        LFDVR_FIELD(EntryLaunch, "view", view);
        LFDVR_FIELD(EntryLaunch, "buffer", buffer);
        LFDVR_FIELD(EntryLaunch, "x0", x0);
        LFDVR_FIELD(EntryLaunch, "y0", y0);
        LFDVR_FIELD(EntryLaunch, "x1", x1);
        LFDVR_FIELD(EntryLaunch, "y1", y1);
        out.push_back(r);
    }
    {
        RecordLayout r{"SubBuffer", (long)sizeof(SubBuffer), {}};
        const long rect = (long)offsetof(SubBuffer, rect);
        add_field<int>(r, "x0", "rect.x0", rect + (long)offsetof(PixelRect, x0));
        add_field<int>(r, "y0", "rect.y0", rect + (long)offsetof(PixelRect, y0));
        add_field<int>(r, "x1", "rect.x1", rect + (long)offsetof(PixelRect, x1));
        add_field<int>(r, "y1", "rect.y1", rect + (long)offsetof(PixelRect, y1));
        LFDVR_FIELD(SubBuffer, "offset", offset);
        out.push_back(r);
    }
    // The plan's records (plan.py): its entries and sub-buffers.
    for (const char* name : {"PlanEntry", "PlanBuffer"}) {
        const bool entry = std::string(name) == "PlanEntry";
        RecordLayout r{name, entry ? (long)sizeof(PlanEntry) : (long)sizeof(PlanBuffer), {}};
        const long rect = entry ? (long)offsetof(PlanEntry, rect) : (long)offsetof(PlanBuffer, rect);
        if (entry) {
            LFDVR_FIELD(PlanEntry, "view", view);
            LFDVR_FIELD(PlanEntry, "brick", brick);
            LFDVR_FIELD(PlanEntry, "buffer", buffer);
        } else {
            LFDVR_FIELD(PlanBuffer, "view", view);
        }
        add_field<int>(r, "x0", "rect.x0", rect + (long)offsetof(PixelRect, x0));
        add_field<int>(r, "y0", "rect.y0", rect + (long)offsetof(PixelRect, y0));
        add_field<int>(r, "x1", "rect.x1", rect + (long)offsetof(PixelRect, x1));
        add_field<int>(r, "y1", "rect.y1", rect + (long)offsetof(PixelRect, y1));
        out.push_back(r);
    }
    {
        RecordLayout r{"OctreeParams", (long)sizeof(OctreeParams), {}};
        LFDVR_FIELD(OctreeParams, "empty", empty);
        LFDVR_FIELD(OctreeParams, "leaf", leaf);
        LFDVR_FIELD(OctreeParams, "levels", levels);
        LFDVR_FIELD(OctreeParams, "dims", dims);
        LFDVR_FIELD(OctreeParams, "offset", offset);
        out.push_back(r);
    }
    return out;
}

#undef LFDVR_FIELD
#undef LFDVR_NESTED

}  // namespace lfdvr
