// The only nanobind file: unpacks Python arguments into the kernels' plain
// structs, releases the GIL around the work, and returns numpy arrays.
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/array.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/tuple.h>
#include <nanobind/stl/vector.h>
#include <omp.h>

#include <cstring>
#include <memory>
#include <stdexcept>

#include "big_buffer.h"
#include "brick_pool.h"
#include "core.h"
#include "launch_arrays.h"
#include "rank_render.h"
#include "voxel_types.h"
#include "simd_run.h"

namespace nb = nanobind;
using namespace lfdvr;

namespace {

using AnyArray = nb::ndarray<nb::ro, nb::c_contig, nb::device::cpu>;
using FloatArray = nb::ndarray<const float, nb::c_contig, nb::device::cpu>;
using IntArray = nb::ndarray<const int32_t, nb::c_contig, nb::device::cpu>;
using ByteArray = nb::ndarray<const uint8_t, nb::c_contig, nb::device::cpu>;

V3 vec(const std::vector<double>& v, size_t at) { return v3((float)v[at], (float)v[at + 1], (float)v[at + 2]); }
std::array<float, 3> arr(V3 v) { return {v.x, v.y, v.z}; }
V3 vec3(const std::array<float, 3>& a) { return v3(a[0], a[1], a[2]); }

GridParams grid_from(int nx, int ny, int nz, const std::vector<double>& spacing, const std::vector<double>& origin) {
    GridParams g;
    g.nx = nx, g.ny = ny, g.nz = nz;
    g.origin = vec(origin, 0);
    g.spacing = vec(spacing, 0);
    g.inv_spacing = v3(1.0f / g.spacing.x, 1.0f / g.spacing.y, 1.0f / g.spacing.z);
    return g;
}

VolumeRef volume_from(const AnyArray& a, const std::vector<double>& spacing, const std::vector<double>& origin) {
    if (a.ndim() != 3) throw std::invalid_argument("volume must be 3D");
    VolumeRef v;
    v.data = a.data();
    nb::dlpack::dtype dt = a.dtype();
    if (dt == nb::dtype<uint8_t>()) v.dtype = Dtype::U8;
    else if (dt == nb::dtype<uint16_t>()) v.dtype = Dtype::U16;
    else if (dt == nb::dtype<int8_t>()) v.dtype = Dtype::I8;
    else if (dt == nb::dtype<int16_t>()) v.dtype = Dtype::I16;
    else if (dt == nb::dtype<float>()) v.dtype = Dtype::F32;
    else if (dt.code == (uint8_t)nb::dlpack::dtype_code::Float && dt.bits == 16) v.dtype = Dtype::F16;
    else throw std::invalid_argument("volume dtype must be uint8, uint16, int8, int16, float16 or float32");
    v.grid = grid_from((int)a.shape(2), (int)a.shape(1), (int)a.shape(0), spacing, origin);
    return v;
}

TFParams tf_from(const FloatArray& table, double lo, double hi) {
    if (table.ndim() != 2 || table.shape(1) != 4 || table.shape(0) < 2)
        throw std::invalid_argument("transfer function table must be (N, 4), N >= 2");
    return TFParams{table.data(), (int)table.shape(0), (float)lo, (float)(1.0 / (hi - lo))};
}

// A volume as every binding takes it (as the camera is one argument): its voxels, which
// it keeps alive, with spacing and origin (x, y, z).
struct VolumeArgs {
    AnyArray data;
    std::vector<double> spacing, origin;
    VolumeArgs(AnyArray d, std::vector<double> s, std::vector<double> o)
        : data(std::move(d)), spacing(std::move(s)), origin(std::move(o)) {
        if (spacing.size() != 3 || origin.size() != 3)
            throw std::invalid_argument("spacing and origin must have 3 values (x, y, z)");
    }
    VolumeRef ref() const { return volume_from(data, spacing, origin); }
};

// A transfer function as every binding takes it: its (N, 4) table over [lo, hi].
struct TFArgs {
    FloatArray table;
    double lo, hi;
    TFArgs(FloatArray t, double l, double h) : table(std::move(t)), lo(l), hi(h) {
        if (!(hi > lo)) throw std::invalid_argument("transfer function range must have hi > lo");
    }
    TFParams params() const { return tf_from(table, lo, hi); }
};

nb::dict stats_dict(const RenderStats& s) {
    nb::dict d;
    d["t_ess"] = s.t_ess, d["t_order"] = s.t_order, d["t_lists"] = s.t_lists;
    d["t_minimise"] = s.t_minimise, d["t_transfer"] = s.t_transfer, d["t_render"] = s.t_render;
    d["t_composite"] = s.t_composite;
    d["samples"] = s.samples, d["bricks"] = s.bricks, d["nonempty_bricks"] = s.nonempty_bricks;
    d["sub_buffers"] = s.sub_buffers, d["sub_buffer_bytes"] = s.sub_buffer_bytes;
    d["pool_bytes"] = s.pool_bytes, d["octree_nodes"] = s.octree_nodes, d["empty_nodes"] = s.empty_nodes;
    return d;
}

template <typename T>
nb::ndarray<nb::numpy, T> owned_array(std::unique_ptr<T[]> data, std::initializer_list<size_t> shape) {
    T* raw = data.release();
    nb::capsule owner(raw, [](void* p) noexcept { delete[] static_cast<T*>(p); });
    return nb::ndarray<nb::numpy, T>(raw, shape, owner);
}

// A mapped buffer handed to numpy: the capsule unmaps it.
template <typename T>
nb::ndarray<nb::numpy, T> owned_array(BigBuffer<T> data, std::initializer_list<size_t> shape) {
    auto* region = new std::pair<T*, size_t>(data.release());
    nb::capsule owner(region, [](void* p) noexcept {
        auto* r = static_cast<std::pair<T*, size_t>*>(p);
        munmap(r->first, r->second);
        delete r;
    });
    return nb::ndarray<nb::numpy, T>(region->first, shape, owner);
}

// A render's light field handed to numpy: when numpy is done with it, its
// pages go back to the image cache for the next render (buffers.h).
nb::ndarray<nb::numpy, float> owned_image(BigBuffer<float> data, size_t count, std::initializer_list<size_t> shape) {
    struct Held {
        std::pair<float*, size_t> region;
        size_t count;
    };
    auto* held = new Held{data.release(), count};
    nb::capsule owner(held, [](void* p) noexcept {
        auto* h = static_cast<Held*>(p);
        BufferCache<float>::shared(BufferUse::image).give(BigBuffer<float>::adopt(h->region), (i64)h->count);
        delete h;
    });
    return nb::ndarray<nb::numpy, float>(held->region.first, shape, owner);
}

// Records handed to numpy as bytes; lfdvr/backends/cuda_memory.py views them
// with dtypes built from record_layouts().
template <typename R>
nb::ndarray<nb::numpy, uint8_t> record_bytes(const R* records, size_t count) {
    const size_t n = sizeof(R) * count;
    auto bytes = std::make_unique<uint8_t[]>(std::max<size_t>(n, 1));
    if (n) std::memcpy(bytes.get(), records, n);
    return owned_array(std::move(bytes), {n});
}

template <typename T>
nb::ndarray<nb::numpy, T> copy_array(const std::vector<T>& v) {
    auto a = std::make_unique<T[]>(std::max<size_t>(v.size(), 1));
    std::copy(v.begin(), v.end(), a.get());
    return owned_array(std::move(a), {v.size()});
}

nb::dict launch_dict(const LaunchArrays& L) {
    nb::dict d;
    d["bricks"] = record_bytes(L.bricks.data(), L.bricks.size());
    d["entries"] = record_bytes(L.entries.data(), L.entries.size());
    d["buffers"] = record_bytes(L.buffers.data(), L.buffers.size());
    d["entry_index"] = copy_array(L.entry_index);
    d["pixel_start"] = copy_array(L.pixel_start);
    d["brick_entry_offset"] = copy_array(L.brick_entry_offset);
    d["view_buffer_offset"] = copy_array(L.view_buffer_offset);
    d["pool_voxels"] = L.pool_voxels;
    d["sub_buffer_floats"] = L.sub_buffer_floats;
    return d;
}

void check_prepared_for(const PreparedBricks& p, const GridParams& g) {
    if (g.nx != p.grid.nx || g.ny != p.grid.ny || g.nz != p.grid.nz)
        throw std::invalid_argument("the prepared plan is for a volume of another shape");
}

nb::dict plan_to_dict(const Plan& p, const std::vector<u8>& empty) {
    const size_t m = p.entries.size(), s = p.buffers.size(), n = p.render_order.size();
    auto order = std::make_unique<int32_t[]>(std::max<size_t>(n, 1));
    for (size_t k = 0; k < n; ++k) order[k] = p.render_order[k];
    std::vector<PlanBuffer> buffers(s);
    for (size_t k = 0; k < s; ++k) buffers[k] = PlanBuffer{p.buffer_view[k], p.buffers[k].rect};
    auto flags = std::make_unique<uint8_t[]>(empty.size());
    std::copy(empty.begin(), empty.end(), flags.get());
    nb::dict d;
    d["brick_grid"] = nb::make_tuple(p.bricks.nb[0], p.bricks.nb[1], p.bricks.nb[2]);
    d["render_order"] = owned_array(std::move(order), {n});
    d["entries"] = record_bytes(p.entries.data(), m);  // PlanEntry and PlanBuffer records (record_layouts)
    d["buffers"] = record_bytes(buffers.data(), s);
    d["brick_empty"] = owned_array(std::move(flags), {empty.size()});
    d["sub_buffer_bytes"] = p.pool_floats * (i64)sizeof(float);
    return d;
}

// Rebuilds a Plan from the arrays of plan_to_dict (possibly edited by hand): entries and
// buffers are PlanEntry and PlanBuffer records, as bytes.
Plan plan_from_arrays(const BrickGrid& bg, int views, const IntArray& order, const ByteArray& entries,
                      const ByteArray& buffers) {
    Plan p;
    p.bricks = bg;
    p.render_index.assign(bg.count(), -1);
    for (size_t k = 0; k < order.shape(0); ++k) {
        int id = order.data()[k];
        if (id < 0 || id >= bg.count()) throw std::invalid_argument("render_order: brick id out of range");
        p.render_order.push_back(id);
        p.render_index[id] = (int)k;
    }
    if (entries.size() % sizeof(PlanEntry) || buffers.size() % sizeof(PlanBuffer))
        throw std::invalid_argument("entries and buffers must be PlanEntry and PlanBuffer records");
    const size_t m = entries.size() / sizeof(PlanEntry), s = buffers.size() / sizeof(PlanBuffer);
    std::vector<PlanBuffer> b(s);
    std::vector<PlanEntry> e(m);
    if (s) std::memcpy(b.data(), buffers.data(), s * sizeof(PlanBuffer));
    if (m) std::memcpy(e.data(), entries.data(), m * sizeof(PlanEntry));
    for (const PlanBuffer& r : b) {
        p.buffer_view.push_back(r.view);
        p.buffers.push_back(SubBuffer{r.rect, 0});
    }
    p.view_entry_offset.assign(views + 1, 0);
    for (size_t k = 0; k < m; ++k) {
        const PlanEntry& pe = e[k];
        if (pe.view < 0 || pe.view >= views || pe.brick < 0 || pe.brick >= bg.count() || pe.buffer < 0 ||
            pe.buffer >= (int)p.buffers.size())
            throw std::invalid_argument("entries: view, brick or buffer out of range");
        if (k > 0 && pe.view < p.entries.back().view) throw std::invalid_argument("entries must be grouped by view");
        p.entries.push_back(pe);
        p.view_entry_offset[pe.view + 1] = (i64)k + 1;
    }
    for (int v = 0; v < views; ++v)
        p.view_entry_offset[v + 1] = std::max(p.view_entry_offset[v + 1], p.view_entry_offset[v]);
    assign_buffer_offsets(p);
    return p;
}

// The plan, plus the in-brick skipping's leaf flags ((nz, ny, nx) leaves) when
// it was prepared with leaves: what the CUDA backend uploads.
nb::dict prepared_dict(const PreparedBricks& p) {
    nb::dict d = plan_to_dict(p.plan, p.brick_empty);
    if (!p.leaf_empty.empty()) {
        const BrickGrid& L = p.leaves;
        auto flags = std::unique_ptr<uint8_t[]>(new uint8_t[p.leaf_empty.size()]);
        std::copy(p.leaf_empty.begin(), p.leaf_empty.end(), flags.get());
        d["leaf_empty"] = owned_array(std::move(flags), {(size_t)L.nb[2], (size_t)L.nb[1], (size_t)L.nb[0]});
    }
    return d;
}

}  // namespace

NB_MODULE(_core, m) {
    m.doc() = "lfdvr's compiled core: the CPU backend over the shared kernel headers";

    // The kernels' parameter structs, filled by name from Python
    // (lfdvr/_params.py) and read by both backends: one writer of each.
    nb::class_<VolumeArgs>(m, "VolumeArgs", "A volume's voxels (kept alive) with spacing and origin (x, y, z).")
        .def(nb::init<AnyArray, std::vector<double>, std::vector<double>>(), nb::arg("data"), nb::arg("spacing"),
             nb::arg("origin"))
        .def_prop_ro("spacing", [](const VolumeArgs& v) { return v.spacing; })
        .def_prop_ro("origin", [](const VolumeArgs& v) { return v.origin; });
    nb::class_<TFArgs>(m, "TFArgs", "A transfer function's (N, 4) float32 table over [lo, hi].")
        .def(nb::init<FloatArray, double, double>(), nb::arg("table"), nb::arg("lo"), nb::arg("hi"))
        .def_ro("lo", &TFArgs::lo)
        .def_ro("hi", &TFArgs::hi);

    nb::class_<CameraParams>(m, "CameraParams", "kernels/shared.h CameraParams: the rig in its own frame.")
        .def(nb::init<>())
        .def_prop_rw(
            "center", [](const CameraParams& c) { return arr(c.center); },
            [](CameraParams& c, std::array<float, 3> v) { c.center = vec3(v); })
        .def_prop_rw(
            "forward", [](const CameraParams& c) { return arr(c.forward); },
            [](CameraParams& c, std::array<float, 3> v) { c.forward = vec3(v); })
        .def_prop_rw(
            "right", [](const CameraParams& c) { return arr(c.right); },
            [](CameraParams& c, std::array<float, 3> v) { c.right = vec3(v); })
        .def_prop_rw(
            "up", [](const CameraParams& c) { return arr(c.up); },
            [](CameraParams& c, std::array<float, 3> v) { c.up = vec3(v); })
        .def_rw("focus", &CameraParams::focus)
        .def_rw("half_w", &CameraParams::half_w)
        .def_rw("half_h", &CameraParams::half_h)
        .def_rw("bx", &CameraParams::bx)
        .def_rw("by", &CameraParams::by)
        .def_rw("nu", &CameraParams::nu)
        .def_rw("nv", &CameraParams::nv)
        .def_rw("width", &CameraParams::width)
        .def_rw("height", &CameraParams::height);

    nb::class_<MarchParams>(m, "MarchParams", "kernels/shared.h MarchParams: sampling, ERT and shading.")
        .def(nb::init<>())
        .def_rw("step", &MarchParams::step)
        .def_rw("opacity_exponent", &MarchParams::opacity_exponent)
        .def_rw("ert", &MarchParams::ert)
        .def_prop_rw(
            "jitter", [](const MarchParams& p) { return p.jitter != 0; },
            [](MarchParams& p, bool on) { p.jitter = on ? 1 : 0; })
        .def_prop_rw(
            "shading", [](const MarchParams& p) { return p.shading.enabled != 0; },
            [](MarchParams& p, bool on) { p.shading.enabled = on ? 1 : 0; })
        .def_prop_rw(
            "ka", [](const MarchParams& p) { return p.shading.ka; }, [](MarchParams& p, float v) { p.shading.ka = v; })
        .def_prop_rw(
            "kd", [](const MarchParams& p) { return p.shading.kd; }, [](MarchParams& p, float v) { p.shading.kd = v; })
        .def_prop_rw(
            "ks", [](const MarchParams& p) { return p.shading.ks; }, [](MarchParams& p, float v) { p.shading.ks = v; })
        .def_prop_rw(
            "shininess", [](const MarchParams& p) { return p.shading.shininess; },
            [](MarchParams& p, float v) { p.shading.shininess = v; });

    m.def(
        "render",
        [](const std::string& method, const VolumeArgs& volume, const TFArgs& tf, const CameraParams& camera,
           const MarchParams& march, int octree_leaf, const PreparedBricks* prepared, Progress* progress) {
            RenderInputs in{volume.ref(), tf.params(), march, camera, progress};
            const CameraParams& c = in.camera;
            const size_t nfloat = (size_t)c.nu * c.nv * c.height * c.width * 4;
            // Every renderer writes every pixel: the pages need no zeroing.
            BigBuffer<float> image = BufferCache<float>::shared(BufferUse::image).take((i64)nfloat, false);
            RenderStats st;
            {
                nb::gil_scoped_release release;
                if (method == "naive") render_naive(in, image.get(), st);
                else if (method == "octree") render_octree(in, octree_leaf, image.get(), st);
                else if (method == "bricked") {
                    // The planning half runs first (_core.prepare), so that its size can be checked.
                    if (!prepared) throw std::invalid_argument("method 'bricked' needs prepared= (_core.prepare)");
                    st = prepared->stats;
                    execute_bricked(in, *prepared, image.get(), st);
                } else throw std::invalid_argument("unknown method " + method);
            }
            auto arr = owned_image(std::move(image), nfloat,
                                   {(size_t)c.nv, (size_t)c.nu, (size_t)c.height, (size_t)c.width, 4});
            return nb::make_tuple(arr, stats_dict(st));
        },
        nb::arg("method"), nb::arg("volume"), nb::arg("tf"), nb::arg("camera"), nb::arg("march"),
        nb::arg("octree_leaf"), nb::arg("prepared") = nb::none(), nb::arg("progress") = nb::none());

    nb::class_<Progress>(m, "Progress", "How far a render has come: done of total work units, read from any thread.")
        .def(nb::init<>())
        .def_prop_ro("done", [](const Progress& p) { return p.done.load(std::memory_order_relaxed); })
        .def_prop_ro("total", [](const Progress& p) { return p.total.load(std::memory_order_relaxed); });

    nb::class_<PreparedBricks>(m, "PreparedBricks",
                               "The plan of one time step for the brick renderer (ESS, order, lists, sub-buffers).")
        .def_prop_ro("stats", [](const PreparedBricks& p) { return stats_dict(p.stats); })
        .def_prop_ro("brick_grid",
                     [](const PreparedBricks& p) {
                         return nb::make_tuple(p.plan.bricks.nb[0], p.plan.bricks.nb[1], p.plan.bricks.nb[2]);
                     })
        .def("to_dict", [](const PreparedBricks& p) { return prepared_dict(p); })
        .def(
            "launch_arrays",
            [](const PreparedBricks& p, int apron) {
                return launch_dict(make_launch_arrays(p.grid, p.plan, p.camera.nu * p.camera.nv, apron));
            },
            nb::arg("apron"), "The brick pass's launch records for the CUDA backend (cuda_launch.h), as bytes.");

    m.def(
        "prepare",
        [](const VolumeArgs& volume, const TFArgs& tf_args, const CameraParams& cam, int brick_size, int leaf_size) {
            VolumeRef v = volume.ref();
            TFParams tf = tf_args.params();
            nb::gil_scoped_release release;
            return new PreparedBricks(prepare_bricked(v, tf, cam, brick_size, leaf_size));
        },
        nb::arg("volume"), nb::arg("tf"), nb::arg("camera"), nb::arg("brick_size"), nb::arg("leaf_size") = 0);

    m.def(
        "pack_pool",
        [](const VolumeArgs& volume, const PreparedBricks& p, int apron) {
            VolumeRef v = volume.ref();
            check_prepared_for(p, v.grid);
            const PoolLayout layout = pool_layout(v.grid, p.plan, apron);
            // Bytes, viewed with the volume's dtype in Python (numpy has float16, nanobind not Half).
            const size_t bytes = (size_t)layout.size() * volume.data.itemsize();
            BigBuffer<uint8_t> pool(bytes);
            {
                nb::gil_scoped_release release;
                with_voxels(v, [&](auto data) {
                    using T = std::remove_const_t<std::remove_pointer_t<decltype(data)>>;
                    fill_pool(data, v.grid, layout, reinterpret_cast<T*>(pool.get()));
                    return 0;
                });
            }
            return owned_array(std::move(pool), {bytes});
        },
        nb::arg("volume"), nb::arg("prepared"), nb::arg("apron"),
        "The brick pool of a prepared plan (every non-empty brick with its apron, in render order), as "
        "bytes: the CPU's working set, for the CUDA backend to upload.");

    m.def(
        "launch_params",
        [](const VolumeArgs& volume, const TFArgs& tf, const CameraParams& camera, const MarchParams& march) {
            RenderInputs in{volume.ref(), tf.params(), march, camera};
            LaunchParams p = make_launch_params(in);
            return record_bytes(&p, 1);
        },
        nb::arg("volume"), nb::arg("tf"), nb::arg("camera"), nb::arg("march"),
        "kernels/cuda_launch.h LaunchParams of a render, as bytes.");

    m.def(
        "record_layouts",
        []() {
            nb::dict out;
            for (const RecordLayout& r : record_layouts()) {
                nb::list fields;
                for (const RecordField& f : r.fields) {
                    nb::list shape;
                    for (long n : f.shape) shape.append(n);
                    fields.append(nb::make_tuple(f.name, f.format, f.offset, nb::tuple(shape), f.member));
                }
                out[r.name.c_str()] = nb::make_tuple(r.size, fields);
            }
            return out;
        },
        "Every launch record's size and fields (name, numpy format, offset, shape, C++ member) as this "
        "compiler lays them out.");

    m.def(
        "plan",
        [](const VolumeArgs& volume, const TFArgs& tf_args, const CameraParams& cam, int brick_size, int leaf_size) {
            VolumeRef v = volume.ref();
            TFParams tf = tf_args.params();
            PreparedBricks p;
            {
                nb::gil_scoped_release release;
                p = prepare_bricked(v, tf, cam, brick_size, leaf_size);
            }
            return prepared_dict(p);
        },
        nb::arg("volume"), nb::arg("tf"), nb::arg("camera"), nb::arg("brick_size"), nb::arg("leaf_size") = 0);

    m.def(
        "check_plan",
        [](std::vector<int> shape_xyz, std::vector<double> spacing, std::vector<double> origin, const CameraParams& cam,
           const MarchParams& mp, int brick_size, IntArray order, ByteArray entries, ByteArray buffers,
           nb::ndarray<const uint8_t, nb::c_contig, nb::device::cpu> brick_empty, int max_report) {
            GridParams g = grid_from(shape_xyz[0], shape_xyz[1], shape_xyz[2], spacing, origin);
            BrickGrid bg = make_brick_grid(g, brick_size);
            if ((int)brick_empty.shape(0) != bg.count()) throw std::invalid_argument("brick_empty: wrong length");
            Plan p = plan_from_arrays(bg, cam.nu * cam.nv, order, entries, buffers);
            std::vector<u8> empty(brick_empty.data(), brick_empty.data() + bg.count());
            std::vector<std::string> report;
            i64 bad;
            {
                nb::gil_scoped_release release;
                bad = check_plan(g, mp, cam, p, empty, max_report, report);
            }
            return nb::make_tuple(bad, report);
        },
        nb::arg("shape_xyz"), nb::arg("spacing"), nb::arg("origin"), nb::arg("camera"), nb::arg("march"),
        nb::arg("brick_size"), nb::arg("render_order"), nb::arg("entries"), nb::arg("buffers"), nb::arg("brick_empty"),
        nb::arg("max_report") = 10);

    m.def(
        "octree",
        [](const VolumeArgs& volume, const TFArgs& tf_args, int leaf) {
            VolumeRef v = volume.ref();
            TFParams tf = tf_args.params();
            Octree o;
            {
                nb::gil_scoped_release release;
                o = build_octree(v, leaf);
                classify_octree(o, tf);
            }
            auto flags = std::make_unique<uint8_t[]>(o.empty.size());
            std::copy(o.empty.begin(), o.empty.end(), flags.get());
            OctreeParams rec = octree_params(o);
            rec.empty = nullptr;  // the device address of the flags, filled in by the CUDA backend
            nb::dict d;
            d["leaf"] = leaf, d["levels"] = o.levels;
            d["empty"] = owned_array(std::move(flags), {o.empty.size()});
            d["record"] = record_bytes(&rec, 1);
            return d;
        },
        nb::arg("volume"), nb::arg("tf"), nb::arg("leaf"),
        "The octree baseline's empty flags per node, level after level (level 0 = leaves), and its "
        "OctreeParams record.");

    m.def("max_threads", []() { return omp_get_max_threads(); });
    // OpenMP's thread count is per calling thread: a stream's planning thread
    // takes fewer, so that its team does not preempt the render's at barriers.
    m.def(
        "set_threads",
        [](int n) {
            if (n < 1) throw std::invalid_argument("threads must be at least 1");
            omp_set_num_threads(n);
        },
        nb::arg("n"));
    m.def(
        "simd_isa", []() { return std::string(simd_isa()); },
        "The instruction set of the CPU renderers' SIMD paths: 'avx512', 'avx2' or 'none' (scalar).");
    m.def("simd_isas", &simd_isas, "The instruction sets this CPU can run, 'none' (scalar) first.");
    m.def("set_simd", &set_simd, nb::arg("isa"),
          "Choose the SIMD instruction set: one of simd_isas() or 'auto' (the best); the images are bitwise "
          "the same with every choice. A render in progress keeps the set it started with.");

    // Distributed rendering (rank_render.cpp, lfdvr/distributed): one rank's bricks of the global grid.
    m.def(
        "render_rank",
        [](const VolumeArgs& block, std::array<int, 3> block_lo, std::array<int, 3> shape_xyz, const TFArgs& tf,
           const CameraParams& camera, const MarchParams& march, int brick_size, int leaf_size,
           std::array<int, 3> box_lo, std::array<int, 3> box_hi) {
            VolumeRef v = block.ref();
            LocalBlock b{{block_lo[0], block_lo[1], block_lo[2]}, {v.grid.nx, v.grid.ny, v.grid.nz}};
            v.grid = grid_from(shape_xyz[0], shape_xyz[1], shape_xyz[2], block.spacing, block.origin);
            RenderInputs in{v, tf.params(), march, camera};
            in.block = &b;
            const CameraParams& c = in.camera;
            const int views = c.nu * c.nv;
            BigBuffer<float> image((size_t)views * c.height * c.width * 4);
            RenderStats st;
            std::vector<PixelRect> bounds;
            {
                nb::gil_scoped_release release;
                PreparedBricks p =
                    prepare_rank(v, b, in.tf, camera, brick_size, leaf_size, box_lo.data(), box_hi.data());
                st = p.stats;
                execute_rank(in, p, image.get(), st);
                bounds = view_bounds(p.plan, views);
            }
            auto rects = std::make_unique<int32_t[]>((size_t)views * 4);
            for (int k = 0; k < views; ++k) {
                const PixelRect& r = bounds[k];
                int32_t row[4] = {r.x0, r.y0, r.x1, r.y1};
                std::copy(row, row + 4, &rects[(size_t)k * 4]);
            }
            auto arr =
                owned_array(std::move(image), {(size_t)c.nv, (size_t)c.nu, (size_t)c.height, (size_t)c.width, 4});
            return nb::make_tuple(arr, stats_dict(st), owned_array(std::move(rects), {(size_t)views, 4}));
        },
        nb::arg("block"), nb::arg("block_lo"), nb::arg("shape_xyz"), nb::arg("tf"), nb::arg("camera"), nb::arg("march"),
        nb::arg("brick_size"), nb::arg("leaf_size"), nb::arg("box_lo"), nb::arg("box_hi"),
        "One rank's bricks (box [box_lo, box_hi) of the global brick grid, x first) rendered from its block of "
        "voxels (at voxel block_lo of a volume of shape_xyz, with the whole volume's spacing and origin): per view the "
        "composite of its sub-buffers, the "
        "stats, and per view the pixel bounds (x0, y0, x1, y1) of its sub-buffers.");

    m.def(
        "view_eyes",
        [](std::vector<int> shape_xyz, std::vector<double> spacing, std::vector<double> origin,
           const CameraParams& camera) {
            GridParams g = grid_from(shape_xyz[0], shape_xyz[1], shape_xyz[2], spacing, origin);
            std::vector<float> e = view_eyes(g, camera);
            auto a = std::make_unique<float[]>(std::max<size_t>(e.size(), 1));
            std::copy(e.begin(), e.end(), a.get());
            return owned_array(std::move(a), {e.size() / 3, 3});
        },
        nb::arg("shape_xyz"), nb::arg("spacing"), nb::arg("origin"), nb::arg("camera"),
        "Every view's camera position in index space (views x 3, float32, as the kernels compute it).");

    m.def(
        "rank_brick_empty",
        [](const VolumeArgs& block, std::array<int, 3> block_lo, std::array<int, 3> shape_xyz, const TFArgs& tf_args,
           int brick_size, std::array<int, 3> box_lo, std::array<int, 3> box_hi) {
            VolumeRef v = block.ref();
            LocalBlock b{{block_lo[0], block_lo[1], block_lo[2]}, {v.grid.nx, v.grid.ny, v.grid.nz}};
            v.grid = grid_from(shape_xyz[0], shape_xyz[1], shape_xyz[2], block.spacing, block.origin);
            TFParams tf = tf_args.params();
            std::vector<u8> e;
            {
                nb::gil_scoped_release release;
                e = rank_brick_empty(v, b, tf, brick_size, box_lo.data(), box_hi.data());
            }
            return copy_array(e);
        },
        nb::arg("block"), nb::arg("block_lo"), nb::arg("shape_xyz"), nb::arg("tf"), nb::arg("brick_size"),
        nb::arg("box_lo"), nb::arg("box_hi"),
        "The empty flag of every brick of the global grid (brick id order), those of box [box_lo, box_hi) "
        "classified from the block, every other one 1.");
}
