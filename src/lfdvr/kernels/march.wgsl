// Rays and ray segments: the WGSL twin of march.h. Samples sit at
// t_k = k * step; a region owns the samples whose index-space point q(k)
// falls in it, tested per sample with the same function by every renderer.

struct Ray {
    q0: vec3<f32>,
    dq: vec3<f32>,
    inv_dq: vec3<f32>,  // 1 / dq per axis (0 where dq = 0)
    dir: vec3<f32>,     // world direction (shading)
}

fn ray_at(r: Ray, k: i32) -> vec3<f32> { return r.q0 + f32(k) * r.dq; }

fn cam_center() -> vec3<f32> { return vec3<f32>(P.center_x, P.center_y, P.center_z); }
fn cam_forward() -> vec3<f32> { return vec3<f32>(P.forward_x, P.forward_y, P.forward_z); }
fn cam_right() -> vec3<f32> { return vec3<f32>(P.right_x, P.right_y, P.right_z); }
fn cam_up() -> vec3<f32> { return vec3<f32>(P.up_x, P.up_y, P.up_z); }

// Origin and unit direction of pixel (x, y) of view (i, j) (view_ray).
fn view_ray(i: i32, j: i32, x: i32, y: i32, origin: ptr<function, vec3<f32>>, dir: ptr<function, vec3<f32>>) {
    let ox = (f32(i) - 0.5 * f32(P.nu - 1)) * P.bx;
    let oy = -((f32(j) - 0.5 * f32(P.nv - 1)) * P.by);
    let a = (2.0 * (f32(x) + 0.5) / f32(P.width) - 1.0) * P.half_w;
    let b = (1.0 - 2.0 * (f32(y) + 0.5) / f32(P.height)) * P.half_h;
    *origin = cam_center() + ox * cam_right() + oy * cam_up();
    *dir = normalize3(P.focus * cam_forward() + (a - ox) * cam_right() + (b - oy) * cam_up());
}

fn flush_tiny(v: f32) -> f32 { return select(v, 0.0, abs(v) < 1e-30); }
fn inverse_or_zero(v: f32) -> f32 { return select(1.0 / v, 0.0, v == 0.0); }

fn index_ray(origin: vec3<f32>, dir: vec3<f32>) -> Ray {
    let org = vec3<f32>(P.origin_x, P.origin_y, P.origin_z);
    let inv = vec3<f32>(P.inv_spacing_x, P.inv_spacing_y, P.inv_spacing_z);
    var r: Ray;
    r.q0 = (origin - org) * inv;
    let dq = P.step * (dir * inv);
    r.dq = vec3<f32>(flush_tiny(dq.x), flush_tiny(dq.y), flush_tiny(dq.z));
    r.inv_dq = vec3<f32>(inverse_or_zero(r.dq.x), inverse_or_zero(r.dq.y), inverse_or_zero(r.dq.z));
    r.dir = dir;
    return r;
}

// The per-pixel jitter hash of march.h (ray_jitter), in 32-bit words.
fn ray_jitter(view: i32, x: i32, y: i32) -> f32 {
    var h = (u32(view) * 0x9E3779B1u) ^ (u32(x) * 0x85EBCA77u) ^ (u32(y) * 0xC2B2AE3Du);
    h = h ^ (h >> 16u);
    h = h * 0x7FEB352Du;
    h = h ^ (h >> 15u);
    h = h * 0x846CA68Bu;
    h = h ^ (h >> 16u);
    return f32(h >> 8u) * (1.0 / 16777216.0);
}

fn in_domain(q: vec3<f32>) -> bool {
    return q.x >= 0.0 && q.y >= 0.0 && q.z >= 0.0 && q.x <= f32(P.nx - 1) && q.y <= f32(P.ny - 1) &&
           q.z <= f32(P.nz - 1);
}

fn region_index(c: f32, size: f32, inv: f32, count: i32) -> i32 {
    return mini(i32(floor(select(c / size, c * inv, inv != 0.0))), count - 1);
}

fn exact_inverse(size: f32) -> f32 {
    let n = i32(size);
    let pow2 = f32(n) == size && n > 0 && (n & (n - 1)) == 0;
    return select(0.0, 1.0 / size, pow2);
}

// Every owner of march.h and octree.h in one record: the domain
// (whole = true), a brick (regions of the brick size, shift 0) or an octree
// node (regions of the leaf size, shifted by the node's level).
struct Owner {
    whole: bool,
    size: f32,
    inv: f32,        // exact_inverse(size)
    n: vec3<i32>,    // regions per axis
    shift: u32,
    c: vec3<i32>,    // the owning region (after the shift)
}

fn owns(o: Owner, q: vec3<f32>) -> bool {
    if (!in_domain(q)) { return false; }
    if (o.whole) { return true; }
    return (region_index(q.x, o.size, o.inv, o.n.x) >> o.shift) == o.c.x &&
           (region_index(q.y, o.size, o.inv, o.n.y) >> o.shift) == o.c.y &&
           (region_index(q.z, o.size, o.inv, o.n.z) >> o.shift) == o.c.z;
}

fn domain_owner() -> Owner {
    return Owner(true, 1.0, 1.0, vec3<i32>(1), 0u, vec3<i32>(0));
}

struct KRange {
    hit: bool,
    kmin: f32,
    kmax: f32,
}

// Samples (in units of k) where the ray is inside the closed box [lo, hi].
fn box_range(r: Ray, lo: vec3<f32>, hi: vec3<f32>) -> KRange {
    var kmin = 0.0;
    var kmax = 3.0e9;
    for (var a = 0; a < 3; a = a + 1) {
        let q0 = r.q0[a];
        let dq = r.dq[a];
        let l = lo[a];
        let h = hi[a];
        if (dq == 0.0) {
            if (q0 < l || q0 > h) { return KRange(false, kmin, kmax); }
            continue;
        }
        let inv = r.inv_dq[a];
        let t1 = (l - q0) * inv;
        let t2 = (h - q0) * inv;
        kmin = maxf(kmin, minf(t1, t2));
        kmax = minf(kmax, maxf(t1, t2));
    }
    return KRange(kmin <= kmax + 2.0, kmin, kmax);
}

// The end of the owner's run of samples from k (owned), given an estimate
// of its last sample (run_end).
fn run_end(r: Ray, k: i32, klast: f32, o: Owner) -> i32 {
    var kn = maxi(k + 1, i32(minf(floor(klast) + 1.0, 2.0e9)));
    while (kn > k + 1 && !owns(o, ray_at(r, kn - 1))) { kn = kn - 1; }
    while (owns(o, ray_at(r, kn))) { kn = kn + 1; }
    return kn;
}

// The first sample the owner owns from kmin on, or -1 (run_start).
fn run_start(r: Ray, kmin: f32, kmax: f32, o: Owner) -> i32 {
    var k = i32(maxf(ceil(kmin), 0.0));
    let kend = i32(minf(floor(kmax) + 2.0, 2.0e9));
    while (k > 0 && owns(o, ray_at(r, k - 1))) { k = k - 1; }
    while (!owns(o, ray_at(r, k))) {
        if (k >= kend) { return -1; }
        k = k + 1;
    }
    return k;
}

// Samples k0 .. k1 - 1 into acc, each counted in `taken`; false once the ray
// is terminated (run_each with IntegrateBody).
var<private> taken: i32;

fn integrate_run(r: Ray, k0: i32, k1: i32) -> bool {
    for (var k = k0; k < k1; k = k + 1) {
        taken = taken + 1;
        if (!integrate_sample(ray_at(r, k))) { return false; }
    }
    return true;
}

fn march_owned(r: Ray, kmin: f32, kmax: f32, o: Owner) {
    let k = run_start(r, kmin, kmax, o);
    if (k < 0) { return; }
    integrate_run(r, k, run_end(r, k, kmax, o));
}
