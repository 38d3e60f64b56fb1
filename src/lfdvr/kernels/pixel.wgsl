// Per-pixel bodies of the renderers: the WGSL twin of pixel.h.

fn pixel_ray(view: i32, x: i32, y: i32) -> Ray {
    var o: vec3<f32>;
    var d: vec3<f32>;
    view_ray(view % P.nu, view / P.nu, x, y, &o, &d);
    var r = index_ray(o, d);
    if (P.jitter != 0) { r.q0 = r.q0 + ray_jitter(view, x, y) * r.dq; }
    return r;
}

// The naive ray caster's march: every sample of the ray in the domain.
fn march_naive(r: Ray) {
    let range = box_range(r, vec3<f32>(0.0), domain_hi());
    if (!range.hit) { return; }
    march_owned(r, range.kmin, range.kmax, domain_owner());
}

fn store(view: i32, x: i32, y: i32) {
    let o = 4u * ((u32(view) * u32(P.height) + u32(y)) * u32(P.width) + u32(x));
    image[o] = acc.r;
    image[o + 1u] = acc.g;
    image[o + 2u] = acc.b;
    image[o + 3u] = acc.a;
}

// A brick of the brick grid: its closed index-space box (clamped to the
// domain) and the owner of its samples (brick_bounds).
struct BrickBounds {
    lo: vec3<f32>,
    hi: vec3<f32>,
    owner: Owner,
}

fn brick_bounds(size: i32, nb: vec3<i32>, b: vec3<i32>) -> BrickBounds {
    var bb: BrickBounds;
    bb.lo = vec3<f32>(f32(b.x * size), f32(b.y * size), f32(b.z * size));
    bb.hi = vec3<f32>(min(f32((b.x + 1) * size), f32(P.nx - 1)), min(f32((b.y + 1) * size), f32(P.ny - 1)),
                      min(f32((b.z + 1) * size), f32(P.nz - 1)));
    bb.owner = Owner(false, f32(size), exact_inverse(f32(size)), nb, 0u, b);
    return bb;
}

// One brick's samples of a ray into acc, less those in TF-empty leaves
// where leaf_size > 0 (march_brick).
fn march_brick(r: Ray, bb: BrickBounds, leaf_size: i32, nl: vec3<i32>) {
    let range = box_range(r, bb.lo, bb.hi);
    if (!range.hit) { return; }
    if (leaf_size > 0) {
        let k = run_start(r, range.kmin, range.kmax, bb.owner);
        if (k < 0) { return; }
        march_leaves_run(r, k, run_end(r, k, range.kmax, bb.owner), leaf_size, nl);
    } else {
        march_owned(r, range.kmin, range.kmax, bb.owner);
    }
}
