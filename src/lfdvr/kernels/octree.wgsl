// The octree baseline and the brick renderer's leaf skipping: the WGSL twin
// of octree.h. Flags are bytes (one per node or leaf) packed four to a word.

// (One reader per buffer: WGSL functions cannot take storage arrays.)
fn octree_flag(i: u32) -> bool { return ((octree_empty[i >> 2u] >> ((i & 3u) * 8u)) & 0xffu) != 0u; }
fn leaf_flag(i: u32) -> bool { return ((leaf_empty[i >> 2u] >> ((i & 3u) * 8u)) & 0xffu) != 0u; }

fn node_empty(level: i32, x: i32, y: i32, z: i32) -> bool {
    let d0 = O.dims[3 * level];
    let d1 = O.dims[3 * level + 1];
    return octree_flag(O.offset[2 * level] + u32((z * d1 + y) * d0 + x));
}

// The index-space box of node (x, y, z) of `level`, clipped to the domain's upper corner.
fn node_lo(leaf: f32, level: i32, c: vec3<i32>) -> vec3<f32> {
    let span = leaf * f32(1 << u32(level));
    return vec3<f32>(f32(c.x) * span, f32(c.y) * span, f32(c.z) * span);
}
fn node_hi(leaf: f32, level: i32, c: vec3<i32>, dhi: vec3<f32>) -> vec3<f32> {
    let span = leaf * f32(1 << u32(level));
    return vec3<f32>(minf(f32(c.x + 1) * span, dhi.x), minf(f32(c.y + 1) * span, dhi.y),
                     minf(f32(c.z + 1) * span, dhi.z));
}

// Exit (in units of k) of the ray from the closed box [lo, hi].
fn box_exit(r: Ray, lo: vec3<f32>, hi: vec3<f32>) -> f32 {
    var t = 3.0e9;
    for (var a = 0; a < 3; a = a + 1) {
        let dq = r.dq[a];
        if (dq == 0.0) { continue; }
        let plane = select(lo[a], hi[a], dq > 0.0);
        t = minf(t, (plane - r.q0[a]) * r.inv_dq[a]);
    }
    return t;
}

fn domain_hi() -> vec3<f32> { return vec3<f32>(f32(P.nx - 1), f32(P.ny - 1), f32(P.nz - 1)); }

// One ray through the octree (march_octree).
fn march_octree(r: Ray) {
    let dhi = domain_hi();
    let range = box_range(r, vec3<f32>(0.0), dhi);
    if (!range.hit) { return; }
    let inside = domain_owner();
    var k = i32(maxf(ceil(range.kmin) - 2.0, 0.0));
    let kend = i32(minf(floor(range.kmax) + 2.0, 2.0e9));
    while (k > 0 && owns(inside, ray_at(r, k - 1))) { k = k - 1; }
    let leaf = f32(O.leaf);
    let inv = exact_inverse(leaf);
    let nl = vec3<i32>(O.dims[0], O.dims[1], O.dims[2]);
    var seen = false;
    loop {
        let q = ray_at(r, k);
        if (!owns(inside, q)) {
            if (seen || k >= kend) { break; }
            k = k + 1;
            continue;
        }
        seen = true;
        let l = vec3<i32>(region_index(q.x, leaf, inv, nl.x), region_index(q.y, leaf, inv, nl.y),
                          region_index(q.z, leaf, inv, nl.z));
        var level = -1;
        for (var lv = O.levels - 1; lv >= 0; lv = lv - 1) {
            if (node_empty(lv, l.x >> u32(lv), l.y >> u32(lv), l.z >> u32(lv))) {
                level = lv;
                break;
            }
        }
        if (level >= 0) {
            let c = vec3<i32>(l.x >> u32(level), l.y >> u32(level), l.z >> u32(level));
            let node = Owner(false, leaf, inv, nl, u32(level), c);
            k = run_end(r, k, box_exit(r, node_lo(leaf, level, c), node_hi(leaf, level, c, dhi)), node);
            continue;
        }
        let cell = Owner(false, leaf, inv, nl, 0u, l);
        let kn = run_end(r, k, box_exit(r, node_lo(leaf, 0, l), node_hi(leaf, 0, l, dhi)), cell);
        if (!integrate_run(r, k, kn)) { return; }
        k = kn;
    }
}

// The brick's run k .. kend - 1 less the samples in TF-empty leaves
// (march_leaves_run, one level of flags).
fn march_leaves_run(r: Ray, k_start: i32, kend: i32, leaf_size: i32, nl: vec3<i32>) {
    let leaf = f32(leaf_size);
    let inv = exact_inverse(leaf);
    let dhi = domain_hi();
    var k = k_start;
    while (k < kend) {
        let q = ray_at(r, k);
        let l = vec3<i32>(region_index(q.x, leaf, inv, nl.x), region_index(q.y, leaf, inv, nl.y),
                          region_index(q.z, leaf, inv, nl.z));
        let cell = Owner(false, leaf, inv, nl, 0u, l);
        let kn = mini(run_end(r, k, box_exit(r, node_lo(leaf, 0, l), node_hi(leaf, 0, l, dhi)), cell), kend);
        if (leaf_flag(u32((l.z * nl.y + l.y) * nl.x + l.x))) {
            k = kn;
            continue;
        }
        if (!integrate_run(r, k, kn)) { return; }
        k = kn;
    }
}
