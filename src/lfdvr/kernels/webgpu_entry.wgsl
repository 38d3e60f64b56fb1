// The WebGPU kernels: thin per-invocation wrappers around the shared WGSL
// files (sample, march, octree, pixel, composite), as cuda_entry.cu wraps
// the C++ headers. lfdvr/backends/webgpu_compile.py puts one module together:
// the variant's constants (VOXEL_KIND, SHADING), the launch records
// generated from the compiled core's layout table (LaunchParams,
// BrickLaunch, EntryLaunch, SubBuffer, OctreeParams), then these files.

@group(0) @binding(0) var<uniform> P: LaunchParams;
@group(0) @binding(1) var<storage, read> tf_table: array<f32>;
@group(0) @binding(2) var<storage, read> voxels: array<u32>;
@group(0) @binding(3) var<storage, read_write> image: array<f32>;
@group(0) @binding(4) var<storage, read_write> counters: array<atomic<u32>>;
@group(0) @binding(5) var<storage, read> octree_empty: array<u32>;
@group(0) @binding(6) var<storage, read> O: OctreeParams;
@group(0) @binding(7) var<storage, read> bricks: array<BrickLaunch>;
@group(0) @binding(8) var<storage, read> entries: array<EntryLaunch>;
@group(0) @binding(9) var<storage, read> pixel_start: array<u32>;
@group(0) @binding(10) var<storage, read> buffers: array<SubBuffer>;
@group(0) @binding(11) var<storage, read_write> subbuf: array<f32>;
@group(0) @binding(12) var<storage, read_write> ended: array<atomic<u32>>;
@group(0) @binding(13) var<storage, read> leaf_empty: array<u32>;
@group(0) @binding(14) var<storage, read> view_buffer_offset: array<u32>;

// One dispatch. A light field too large for one binding renders in batches
// of views [view0, view0 + views of the batch): the image, the sub-buffers
// and the ERT map hold the batch's views only. For the brick-major kernel,
// the entries [e0, e1) of a wave of bricks, whose pixels start at pixel p0
// of the prefix sums.
struct Wave {
    e0: u32, e1: u32, p0: u32, npix: u32,
    row: u32,        // invocations per row of the dispatch grid (x groups * 64)
    leaf: i32, lnx: i32, lny: i32, lnz: i32,
    has_ended: u32,  // 1: the ERT map is on
    view0: u32,      // the batch's first view
}
@group(1) @binding(0) var<uniform> W: Wave;

const COUNTERS = 256u;
var<workgroup> wg_taken: atomic<u32>;

// Zeroes the workgroup's sum (workgroup memory is not zeroed on every
// implementation); first thing in every counting kernel.
fn begin_count(local_index: u32) {
    taken = 0;
    if (local_index == 0u) { atomicStore(&wg_taken, 0u); }
    workgroupBarrier();
}

// Adds the invocations' sample counts into one of COUNTERS 32-bit counters
// (WGSL has no 64-bit atomics; the host adds them up). Every invocation of
// the workgroup calls it, in uniform control flow.
fn count_samples(local_index: u32, group: vec3<u32>, groups: vec3<u32>) {
    atomicAdd(&wg_taken, u32(taken));
    workgroupBarrier();
    if (local_index == 0u) {
        let g = group.x + groups.x * (group.y + groups.y * group.z);
        atomicAdd(&counters[g % COUNTERS], atomicLoad(&wg_taken));
    }
}

fn whole_volume() -> Block {
    return Block(0u, 0, 0, 0, u32(P.nx), u32(P.nx) * u32(P.ny), vec3<f32>(0.5));
}

// The ray of a ray caster's pixel, over a transparent accumulator (the
// kernels below march it and store; each kernel uses only its own buffers,
// which is what the pipelines' automatic layouts bind).
fn begin_pixel(view: i32, x: i32, y: i32) -> Ray {
    blk = whole_volume();
    let r = pixel_ray(view, x, y);
    acc = vec4<f32>(0.0);
    ray_dir = r.dir;
    return r;
}

// Naive ray caster: an invocation per pixel, the batch's views along z.
@compute @workgroup_size(8, 8, 1)
fn lfdvr_naive(@builtin(global_invocation_id) id: vec3<u32>, @builtin(local_invocation_index) li: u32,
               @builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    begin_count(li);
    if (i32(id.x) < P.width && i32(id.y) < P.height) {
        march_naive(begin_pixel(i32(W.view0 + id.z), i32(id.x), i32(id.y)));
        store(i32(id.z), i32(id.x), i32(id.y));
    }
    count_samples(li, wg, nwg);
}

// Octree empty-space skipping: as naive, marching with march_octree.
@compute @workgroup_size(8, 8, 1)
fn lfdvr_octree(@builtin(global_invocation_id) id: vec3<u32>, @builtin(local_invocation_index) li: u32,
                @builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    begin_count(li);
    if (i32(id.x) < P.width && i32(id.y) < P.height) {
        march_octree(begin_pixel(i32(W.view0 + id.z), i32(id.x), i32(id.y)));
        store(i32(id.z), i32(id.x), i32(id.y));
    }
    count_samples(li, wg, nwg);
}

// One brick's samples of pixel (x, y) of an entry, composited under what
// its sub-buffer pixel holds; pieces behind a saturated sub-buffer skipped
// where the ERT map is on (brick_pixel of cuda_entry.cu).
fn brick_pixel(b: BrickLaunch, e: EntryLaunch, sb: SubBuffer, x: i32, y: i32) {
    let px = sb.offset + 4u * (u32(y - sb.y0) * u32(sb.x1 - sb.x0) + u32(x - sb.x0));
    let pixel = ((u32(e.view) - W.view0) * u32(P.height) + u32(y)) * u32(P.width) + u32(x);
    if (subbuf[px + 3u] >= P.ert) { return; }
    if (W.has_ended != 0u && atomicLoad(&ended[pixel]) < u32(e.buffer)) { return; }
    let bb = brick_bounds(b.size, vec3<i32>(b.nbx, b.nby, b.nbz), vec3<i32>(b.bx, b.by, b.bz));
    let r = pixel_ray(e.view, x, y);
    let tex = vec3<f32>(f32(b.ax - b.x0) + 0.5, f32(b.ay - b.y0) + 0.5, f32(b.az - b.z0) + 0.5);
    blk = Block(b.pool_offset, b.x0, b.y0, b.z0, u32(b.sx), u32(b.sx) * u32(b.sy), tex);
    acc = vec4<f32>(subbuf[px], subbuf[px + 1u], subbuf[px + 2u], subbuf[px + 3u]);
    ray_dir = r.dir;
    march_brick(r, bb, W.leaf, vec3<i32>(W.lnx, W.lny, W.lnz));
    subbuf[px] = acc.r;
    subbuf[px + 1u] = acc.g;
    subbuf[px + 2u] = acc.b;
    subbuf[px + 3u] = acc.a;
    if (W.has_ended != 0u && acc.a >= P.ert) { atomicMin(&ended[pixel], u32(e.buffer)); }
}

// Brick-major render of a wave: an invocation per pixel of its entries'
// rectangles (a binary search finds the entry of a pixel).
@compute @workgroup_size(64, 1, 1)
fn lfdvr_bricked(@builtin(global_invocation_id) id: vec3<u32>, @builtin(local_invocation_index) li: u32,
                 @builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    begin_count(li);
    let t = id.x + id.y * W.row;
    if (t < W.npix) {
        let p = W.p0 + t;
        var lo = W.e0;
        var hi = W.e1;
        while (hi - lo > 1u) {
            let mid = lo + (hi - lo) / 2u;
            if (pixel_start[mid] <= p) { lo = mid; } else { hi = mid; }
        }
        let e = entries[lo];
        let w = u32(e.x1 - e.x0);
        let local = p - pixel_start[lo];
        brick_pixel(bricks[e.render_pos], e, buffers[e.buffer], e.x0 + i32(local % w), e.y0 + i32(local / w));
    }
    count_samples(li, wg, nwg);
}

// Tile compositing: an invocation per pixel, walking its view's sub-buffers
// front to back (views, sub-buffers and image of the batch).
@compute @workgroup_size(8, 8, 1)
fn lfdvr_composite(@builtin(global_invocation_id) id: vec3<u32>) {
    let x = i32(id.x);
    let y = i32(id.y);
    let view = id.z;
    if (x >= P.width || y >= P.height) { return; }
    let c = composite_pixel(view_buffer_offset[view], view_buffer_offset[view + 1u], x, y);
    let o = 4u * ((view * u32(P.height) + u32(y)) * u32(P.width) + u32(x));
    image[o] = c.r;
    image[o + 1u] = c.g;
    image[o + 2u] = c.b;
    image[o + 3u] = c.a;
}
