// Per-sample work: the WGSL twin of sample.h (trilinear reconstruction,
// transfer function, opacity correction, headlight shading, one compositing
// step), operation for operation in the same order. WGSL has no templates:
// the voxel type is the module constant VOXEL_KIND (webgpu_compile.py), and
// the integrating body is the private accumulator `acc` of the ray.
//
// Voxels live in 32-bit words (WGSL storage has no narrower types): 8-bit
// voxels four to a word, 16-bit two to a word, little end first.

// The voxel block a ray samples: the whole volume (offset 0, origin 0) or a
// pooled brick (VoxelBlock<T> of shared.h), in voxels; with hardware
// sampling, where its voxels sit in the 3D texture (texel coordinate q + tex).
struct Block {
    offset: u32,
    x0: i32, y0: i32, z0: i32,
    stride_y: u32, stride_z: u32,
    tex: vec3<f32>,
}

var<private> blk: Block;
var<private> acc: vec4<f32>;      // premultiplied RGBA, front to back
var<private> ray_dir: vec3<f32>;  // world direction (shading)

fn float_bits(f: f32) -> u32 { return bitcast<u32>(f); }
fn bits_float(u: u32) -> f32 { return bitcast<f32>(u); }

// True for NaN and +-Inf, by the exponent bits (a comparison may be folded
// by a compiler that assumes finite maths).
fn not_finite(v: f32) -> bool { return (bitcast<u32>(v) & 0x7f800000u) == 0x7f800000u; }

fn minf(a: f32, b: f32) -> f32 { return select(b, a, a < b); }
fn maxf(a: f32, b: f32) -> f32 { return select(b, a, a > b); }
fn clampf(v: f32, lo: f32, hi: f32) -> f32 { return select(lo, select(hi, v, v < hi), v > lo); }
fn clampi(v: i32, lo: i32, hi: i32) -> i32 { return select(select(v, hi, v > hi), lo, v < lo); }
fn mini(a: i32, b: i32) -> i32 { return select(b, a, a < b); }
fn maxi(a: i32, b: i32) -> i32 { return select(b, a, a > b); }
fn dot3(a: vec3<f32>, b: vec3<f32>) -> f32 { return a.x * b.x + a.y * b.y + a.z * b.z; }
fn normalize3(a: vec3<f32>) -> vec3<f32> { return (1.0 / sqrt(dot3(a, a))) * a; }

// device.h's half_to_float, bit for bit.
fn half_to_float(h: u32) -> f32 {
    let sign = (h & 0x8000u) << 16u;
    let e = (h >> 10u) & 0x1fu;
    var mant = h & 0x3ffu;
    var bits: u32;
    if (e == 0u) {
        if (mant == 0u) {
            bits = sign;
        } else {
            var n = -1;
            loop {
                n = n + 1;
                mant = mant << 1u;
                if ((mant & 0x400u) != 0u) { break; }
            }
            bits = sign | (u32(112 - n) << 23u) | ((mant & 0x3ffu) << 13u);
        }
    } else if (e == 31u) {
        bits = sign | 0x7f800000u | (mant << 13u);
    } else {
        bits = sign | ((e + 112u) << 23u) | (mant << 13u);
    }
    return bitcast<f32>(bits);
}

// Voxel number i of the voxel buffer as a float (load_voxel of device.h).
fn load_voxel(i: u32) -> f32 {
    if (VOXEL_KIND == KIND_F32) {
        return bitcast<f32>(voxels[i]);
    }
    if (VOXEL_KIND == KIND_U8 || VOXEL_KIND == KIND_I8) {
        let b = (voxels[i >> 2u] >> ((i & 3u) * 8u)) & 0xffu;
        if (VOXEL_KIND == KIND_I8) { return f32((i32(b) << 24u) >> 24u); }
        return f32(b);
    }
    let h = (voxels[i >> 1u] >> ((i & 1u) * 16u)) & 0xffffu;
    if (VOXEL_KIND == KIND_I16) { return f32((i32(h) << 16u) >> 16u); }
    if (VOXEL_KIND == KIND_F16) { return half_to_float(h); }
    return f32(h);
}

// Trilinear value at index-space q; the cell floor(q) is clamped to [0, n-2].
// (The module's `trilinear` is this, or the texture's filter with hardware
// sampling: webgpu_compile.py writes it per variant.)
fn trilinear_software(q: vec3<f32>) -> f32 {
    let i = clampi(i32(floor(q.x)), 0, P.nx - 2);
    let j = clampi(i32(floor(q.y)), 0, P.ny - 2);
    let k = clampi(i32(floor(q.z)), 0, P.nz - 2);
    let fx = q.x - f32(i);
    let fy = q.y - f32(j);
    let fz = q.z - f32(k);
    let p = blk.offset + u32(k - blk.z0) * blk.stride_z + u32(j - blk.y0) * blk.stride_y + u32(i - blk.x0);
    let sy = blk.stride_y;
    let sz = blk.stride_z;
    let c000 = load_voxel(p);
    let c100 = load_voxel(p + 1u);
    let c010 = load_voxel(p + sy);
    let c110 = load_voxel(p + sy + 1u);
    let c001 = load_voxel(p + sz);
    let c101 = load_voxel(p + sz + 1u);
    let c011 = load_voxel(p + sz + sy);
    let c111 = load_voxel(p + sz + sy + 1u);
    let c00 = c000 + fx * (c100 - c000);
    let c10 = c010 + fx * (c110 - c010);
    let c01 = c001 + fx * (c101 - c001);
    let c11 = c011 + fx * (c111 - c011);
    let c0 = c00 + fy * (c10 - c00);
    let c1 = c01 + fy * (c11 - c01);
    return c0 + fz * (c1 - c0);
}

fn tf_lookup(v: f32) -> vec4<f32> {
    let u = clampf((v - P.tf_lo) * P.tf_inv_range, 0.0, 1.0);
    let x = u * f32(P.tf_n - 1);
    let i = mini(i32(floor(x)), P.tf_n - 2);
    let f = x - f32(i);
    let a = 4 * i;
    let b = a + 4;
    return vec4<f32>(tf_table[a] + f * (tf_table[b] - tf_table[a]),
                     tf_table[a + 1] + f * (tf_table[b + 1] - tf_table[a + 1]),
                     tf_table[a + 2] + f * (tf_table[b + 2] - tf_table[a + 2]),
                     tf_table[a + 3] + f * (tf_table[b + 3] - tf_table[a + 3]));
}

// Central differences one voxel either way, positions clamped into the
// domain, divided by 2 * spacing.
fn gradient(q: vec3<f32>) -> vec3<f32> {
    let hx = f32(P.nx - 1);
    let hy = f32(P.ny - 1);
    let hz = f32(P.nz - 1);
    let gx = trilinear(vec3<f32>(clampf(q.x + 1.0, 0.0, hx), q.y, q.z)) -
             trilinear(vec3<f32>(clampf(q.x - 1.0, 0.0, hx), q.y, q.z));
    let gy = trilinear(vec3<f32>(q.x, clampf(q.y + 1.0, 0.0, hy), q.z)) -
             trilinear(vec3<f32>(q.x, clampf(q.y - 1.0, 0.0, hy), q.z));
    let gz = trilinear(vec3<f32>(q.x, q.y, clampf(q.z + 1.0, 0.0, hz))) -
             trilinear(vec3<f32>(q.x, q.y, clampf(q.z - 1.0, 0.0, hz)));
    return vec3<f32>(gx / (2.0 * P.spacing_x), gy / (2.0 * P.spacing_y), gz / (2.0 * P.spacing_z));
}

// x^s for x in [0, 1], s >= 0: sample.h's unit_pow, the same series.
fn unit_pow(x: f32, s: f32) -> f32 {
    if (!(x > 0.0)) { return select(0.0, 1.0, s == 0.0); }
    let tiny = x < 1.17549435e-38;
    let xn = select(x, x * 16777216.0, tiny);
    let b = float_bits(xn);
    var e = f32(i32(b >> 23u) - 127) - select(0.0, 24.0, tiny);
    var m = bits_float((b & 0x007fffffu) | 0x3f800000u);
    if (m > 1.41421354) {
        m = m * 0.5;
        e = e + 1.0;
    }
    let t = (m - 1.0) / (m + 1.0);
    let t2 = t * t;
    let l = t * (2.88539008 + t2 * (0.961796694 + t2 * (0.577078009 + t2 * (0.412198573 + t2 * 0.320598877))));
    let y = s * (e + l);
    if (!(y >= -126.0)) { return 0.0; }
    let n = floor(y + 0.5);
    let f = y - n;
    let p = 1.0 + f * (0.693147182 + f * (0.240226507 + f * (0.0555041087 + f * (0.00961812911 +
            f * (0.00133335581 + f * (0.000154035304 + f * 1.52527336e-05))))));
    return p * bits_float(u32(i32(n) + 127) << 23u);
}

// Two-sided Blinn-Phong headlight (shade of sample.h).
fn shade(grad: vec3<f32>, dir: vec3<f32>, c: vec4<f32>) -> vec4<f32> {
    let len = sqrt(dot3(grad, grad));
    var ndl = 1.0;
    if (len > 0.0 && !not_finite(len)) { ndl = minf(abs(dot3(grad, dir)) / len, 1.0); }
    let spec = P.ks * unit_pow(ndl, P.shininess);
    let diff = P.ka + P.kd * ndl;
    return vec4<f32>(clampf(c.r * diff + spec, 0.0, 1.0), clampf(c.g * diff + spec, 0.0, 1.0),
                     clampf(c.b * diff + spec, 0.0, 1.0), c.a);
}

fn opacity_correct(a: f32, e: f32) -> f32 {
    if (e == 1.0) { return a; }
    if (e == 0.5) { return 1.0 - sqrt(1.0 - a); }
    return 1.0 - unit_pow(1.0 - a, e);
}

// One sample at q into acc; false once the ray is terminated. Non-finite
// values are transparent.
fn integrate_sample(q: vec3<f32>) -> bool {
    let v = trilinear(q);
    if (not_finite(v)) { return true; }
    var c = tf_lookup(v);
    if (c.a <= 0.0) { return true; }
    let alpha = opacity_correct(c.a, P.opacity_exponent);
    if (SHADING) { c = shade(gradient(q), ray_dir, c); }
    let w = (1.0 - acc.a) * alpha;
    acc = vec4<f32>(acc.r + w * c.r, acc.g + w * c.g, acc.b + w * c.b, acc.a + w);
    return acc.a < P.ert;
}
