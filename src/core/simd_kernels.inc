// The SIMD kernels, written once against an operation set V (simd_ops.h)
// of V::W lanes. simd_run.cpp includes this file once per instruction set,
// inside a namespace that defines V and under that set's target pragma.
// Every kernel repeats the scalar kernels' operations in their order.

typedef V::F F;
typedef V::I I;
typedef V::M M;
constexpr int W = V::W;

#define LFDVR_INLINE static __attribute__((always_inline)) inline
#define LFDVR_RARELY(c) __builtin_expect(!!(c), 0)

// Marks of the hot loops' bodies for llvm-mca (bench/mca.py compiles this
// file with LFDVR_MCA to assembly and analyses what lies between them).
#ifdef LFDVR_MCA
#define LFDVR_MCA_BEGIN(name) __asm__ volatile("# LLVM-MCA-BEGIN " LFDVR_MCA_ISA "_" name)
#define LFDVR_MCA_END(name) __asm__ volatile("# LLVM-MCA-END " LFDVR_MCA_ISA "_" name)
#else
#define LFDVR_MCA_BEGIN(name)
#define LFDVR_MCA_END(name)
#endif

LFDVR_INLINE F lerp(F a, F b, F t) { return V::add(a, V::mul(t, V::sub(b, a))); }

// q(k) = q0 + (float)k * dq, as IndexRay::at.
LFDVR_INLINE F at(F q0, F k, F dq) { return V::add(q0, V::mul(k, dq)); }

// unit_pow(x, s) of sample.h in the lanes of O (V, or several of V's vectors at once):
// its operations in their order.
template <class O>
LFDVR_INLINE typename O::F unit_pow_of(typename O::F x, float s) {
    typedef typename O::F F;
    typedef typename O::I I;
    typedef typename O::M M;
    const F zero = O::f(0.0f), one = O::f(1.0f);
    const M tiny = O::lt(x, O::f(1.17549435e-38f));
    const F xn = O::select(tiny, x, O::mul(x, O::f(16777216.0f)));
    const I b = O::as_int(xn);
    F e = O::sub(O::to_f(O::sub(O::shr23(b), O::i(127))), O::select(tiny, zero, O::f(24.0f)));
    F m = O::as_float(O::bit_or(O::bit_and(b, O::i(0x007fffff)), O::i(0x3f800000)));
    const M high = O::gt(m, O::f(1.41421354f));
    m = O::select(high, m, O::mul(m, O::f(0.5f)));
    e = O::select(high, e, O::add(e, one));
    const F t = O::div(O::sub(m, one), O::add(m, one)), t2 = O::mul(t, t);
    F l = O::add(O::f(0.412198573f), O::mul(t2, O::f(0.320598877f)));
    l = O::add(O::f(0.577078009f), O::mul(t2, l));
    l = O::add(O::f(0.961796694f), O::mul(t2, l));
    l = O::mul(t, O::add(O::f(2.88539008f), O::mul(t2, l)));
    const F y = O::mul(O::f(s), O::add(e, l));
    const I n = O::floor_i(O::add(y, O::f(0.5f)));
    const F f = O::sub(y, O::to_f(n));
    F p = O::add(O::f(0.000154035304f), O::mul(f, O::f(1.52527336e-05f)));
    p = O::add(O::f(0.00133335581f), O::mul(f, p));
    p = O::add(O::f(0.00961812911f), O::mul(f, p));
    p = O::add(O::f(0.0555041087f), O::mul(f, p));
    p = O::add(O::f(0.240226507f), O::mul(f, p));
    p = O::add(O::f(0.693147182f), O::mul(f, p));
    p = O::add(one, O::mul(f, p));
    const F r = O::select(O::ge(y, O::f(-126.0f)), zero, O::mul(p, O::as_float(O::shl23(O::add(n, O::i(127))))));
    return O::select(O::gt(x, zero), O::f(s == 0.0f ? 1.0f : 0.0f), r);
}

// Two independent operands of B as one: an operation on it is B's on each,
// next to each other in the code, so that independent long chains of
// latencies (several steps' lighting) interleave rather than follow one
// another, further apart than the core looks ahead. V4 = four of V's vectors.
template <class B>
struct Pair {
    struct F {
        typename B::F a, b;
    };
    struct I {
        typename B::I a, b;
    };
    struct M {
        typename B::M a, b;
    };
    static F f(float x) { return {B::f(x), B::f(x)}; }
    static I i(int x) { return {B::i(x), B::i(x)}; }
#define LFDVR_PAIR2(T, R, name) \
    static R name(T x, T y) { return {B::name(x.a, y.a), B::name(x.b, y.b)}; }
#define LFDVR_PAIR1(T, R, name) \
    static R name(T x) { return {B::name(x.a), B::name(x.b)}; }
    LFDVR_PAIR2(F, F, add)
    LFDVR_PAIR2(F, F, sub)
    LFDVR_PAIR2(F, F, mul)
    LFDVR_PAIR2(F, F, div)
    LFDVR_PAIR2(F, F, min)
    LFDVR_PAIR2(F, F, max)
    LFDVR_PAIR2(F, M, lt)
    LFDVR_PAIR2(F, M, gt)
    LFDVR_PAIR2(F, M, ge)
    LFDVR_PAIR2(F, M, le)
    LFDVR_PAIR2(I, I, add)
    LFDVR_PAIR2(I, I, sub)
    LFDVR_PAIR2(I, I, bit_and)
    LFDVR_PAIR2(I, I, bit_or)
    LFDVR_PAIR2(M, M, both)
    LFDVR_PAIR1(F, F, sqrt)
    LFDVR_PAIR1(F, F, abs)
    LFDVR_PAIR1(F, I, as_int)
    LFDVR_PAIR1(I, F, as_float)
    LFDVR_PAIR1(I, F, to_f)
    LFDVR_PAIR1(F, I, floor_i)
    LFDVR_PAIR1(I, I, shr23)
    LFDVR_PAIR1(I, I, shl23)
#undef LFDVR_PAIR1
#undef LFDVR_PAIR2
    static F select(M m, F x, F y) { return {B::select(m.a, x.a, y.a), B::select(m.b, x.b, y.b)}; }
};
typedef Pair<Pair<V>> V4;

LFDVR_INLINE F unit_pow(F x, float s) { return unit_pow_of<V>(x, s); }

// region_index(c, size, inv, count) of W coordinates.
LFDVR_INLINE I region(F c, float size, float inv, I last) {
    const F t = inv != 0.0f ? V::mul(c, V::f(inv)) : V::div(c, V::f(size));
    return V::min(V::floor_i(t), last);
}

// W lanes of trilinear() + tf_lookup() + opacity_correct().
struct Sampler {
    I hix, hiy, hiz, bx0, by0, bz0, vsy, vsz, tf_hi;
    F lo, inv_range, last;
    F hx, hy, hz, two_sx, two_sy, two_sz;  // shading
    // 1 / (2 spacing) where 2 spacing is a power of two (else 0): the
    // gradient's division is then this exact multiplication, the same bits.
    float inv_two_sx, inv_two_sy, inv_two_sz;
    float shininess;
    float ka, kd, ks;
    const float* p;
    const float* t;  // the TF as pairs of entries (SimdRun::tf_pairs)
    float exponent;  // the opacity correction's
    // Where the block's strides and the grid's extents fit 15 bits, a cell's
    // row and layer offset is one 16-bit multiply-add of the packed
    // (row, layer) with the packed strides instead of two 32-bit multiplies.
    bool packed;
    I strides16;
    int sy, sz;  // the block's row and layer strides

    __attribute__((always_inline)) Sampler(const SimdRun& s, const VoxelBlock<float>& b) {
        sy = (int)b.stride_y, sz = (int)b.stride_z;
        hix = V::i(s.nx - 2), hiy = V::i(s.ny - 2), hiz = V::i(s.nz - 2);
        bx0 = V::i(b.x0), by0 = V::i(b.y0), bz0 = V::i(b.z0);
        vsy = V::i(sy), vsz = V::i(sz);
        lo = V::f(s.tf.lo), inv_range = V::f(s.tf.inv_range), last = V::f((float)(s.tf.n - 1));
        tf_hi = V::i(s.tf.n - 2);
        p = b.data, t = s.tf_pairs.data();
        exponent = s.opacity_exponent;
        hx = V::f((float)(s.nx - 1)), hy = V::f((float)(s.ny - 1)), hz = V::f((float)(s.nz - 1));
        two_sx = V::f(s.two_sx), two_sy = V::f(s.two_sy), two_sz = V::f(s.two_sz);
        inv_two_sx = s.inv_two_sx, inv_two_sy = s.inv_two_sy, inv_two_sz = s.inv_two_sz;
        shininess = s.shading.shininess;
        ka = s.shading.ka, kd = s.shading.kd, ks = s.shading.ks;
        packed = sy < 32768 && sz < 32768 && s.ny < 32768 && s.nz < 32768;
        strides16 = V::i(packed ? sy | (sz << 16) : 0);
    }

    // A sample's cell, kept for its gradient: the stencil's values along y
    // and z lie one row or layer over and share half of its rows.
    struct Cell {
        I j, l, cell;
        F fx, fy, fz;
        F c00, c10, c01, c11;  // the rows (j, l), (j + 1, l), (j, l + 1), (j + 1, l + 1) blended along x
    };

    // The value at q: the cell clamped into [0, n - 2], its eight corners.
    // Lanes outside `m` read none of their corners (their cells may lie
    // outside the block) and give 0.
    __attribute__((always_inline)) F value(F qx, F qy, F qz, M m, Cell* kept = nullptr) const {
        const I zero = V::i(0);
        const I i = V::min(V::max(V::floor_i(qx), zero), hix);
        const I j = V::min(V::max(V::floor_i(qy), zero), hiy);
        const I l = V::min(V::max(V::floor_i(qz), zero), hiz);
        const F fx = V::sub(qx, V::to_f(i)), fy = V::sub(qy, V::to_f(j)), fz = V::sub(qz, V::to_f(l));
        const I cell =
            packed ? V::add(V::madd16(V::bit_or(V::sub(j, by0), V::shl16(V::sub(l, bz0))), strides16), V::sub(i, bx0))
                   : V::add(V::add(V::mul(V::sub(l, bz0), vsz), V::mul(V::sub(j, by0), vsy)), V::sub(i, bx0));
        F c[8];  // c000, c100, c010, c110, c001, c101, c011, c111: x-neighbours in pairs
        V::corners(m, p, cell, sy, sz, c);
        const F c00 = lerp(c[0], c[1], fx), c10 = lerp(c[2], c[3], fx);
        const F c01 = lerp(c[4], c[5], fx), c11 = lerp(c[6], c[7], fx);
        if (kept) *kept = Cell{j, l, cell, fx, fy, fz, c00, c10, c01, c11};
        return lerp(lerp(c00, c10, fy), lerp(c01, c11, fy), fz);
    }

    // The gradient's values at q + (1, 0, 0) and q - (1, 0, 0) in the lanes
    // of `ok`: those where both lie in the centre's x-neighbours. Anything
    // elsewhere.
    struct XShifts {
        F xp, xm;
        M ok;
    };

    // value() from the cell's rows read from x - 1 to x + 2
    // (V::corner_quads), and from the same voxels the gradient's x-shifted
    // values (XShifts): each is value()'s arithmetic on value()'s corners, so
    // bitwise the same. Lanes outside m give 0 (and no shifted values). The
    // y- and z-shifted values share two of these rows each (value_shifted).
    __attribute__((always_inline)) F value_quads(F qx, F qy, F qz, M m, Cell& kept, XShifts& xs) const {
        const I zero = V::i(0), one_i = V::i(1);
        const I i = V::min(V::max(V::floor_i(qx), zero), hix);
        const I j = V::min(V::max(V::floor_i(qy), zero), hiy);
        const I l = V::min(V::max(V::floor_i(qz), zero), hiz);
        const F fx = V::sub(qx, V::to_f(i)), fy = V::sub(qy, V::to_f(j)), fz = V::sub(qz, V::to_f(l));
        const I cell =
            packed ? V::add(V::madd16(V::bit_or(V::sub(j, by0), V::shl16(V::sub(l, bz0))), strides16), V::sub(i, bx0))
                   : V::add(V::add(V::mul(V::sub(l, bz0), vsz), V::mul(V::sub(j, by0), vsy)), V::sub(i, bx0));
        F r[16];  // rows (j, l), (j + 1, l), (j, l + 1), (j + 1, l + 1), each at x = i - 1 .. i + 2
        V::corner_quads(m, p, cell, sy, sz, r);
        const F c00 = lerp(r[1], r[2], fx), c10 = lerp(r[5], r[6], fx);
        const F c01 = lerp(r[9], r[10], fx), c11 = lerp(r[13], r[14], fx);
        kept = Cell{j, l, cell, fx, fy, fz, c00, c10, c01, c11};
        // The shifted positions as shade() clamps them, their cells as value() finds them.
        const F one = V::f(1.0f);
        const F wp = clamp(V::add(qx, one), hx), wm = clamp(V::sub(qx, one), hx);
        const I ip = V::min(V::max(V::floor_i(wp), zero), hix), im = V::min(V::max(V::floor_i(wm), zero), hix);
        xs.ok = V::both(V::both(m, V::eq(ip, V::add(i, one_i))), V::eq(im, V::sub(i, one_i)));
        const F fp = V::sub(wp, V::to_f(ip)), fm = V::sub(wm, V::to_f(im));
        xs.xp = lerp(lerp(lerp(r[2], r[3], fp), lerp(r[6], r[7], fp), fy),
                     lerp(lerp(r[10], r[11], fp), lerp(r[14], r[15], fp), fy), fz);
        xs.xm = lerp(lerp(lerp(r[0], r[1], fm), lerp(r[4], r[5], fm), fy),
                     lerp(lerp(r[8], r[9], fm), lerp(r[12], r[13], fm), fy), fz);
        return lerp(lerp(c00, c10, fy), lerp(c01, c11, fy), fz);
    }

    // value() with the y coordinate (Z false) or the z coordinate (Z true)
    // moved to w = q + d clamped (d = +1 or -1): where w's cell index is c's
    // plus d, the rows it shares with c are c's and only the other two are
    // loaded; lanes where it is not (w clamped at the domain, or rounded onto
    // another cell) take value() itself. Bitwise value()'s.
    template <bool Z>
    __attribute__((always_inline)) F value_shifted(F qx, F qy, F qz, F w, M m, const Cell& c, int d) const {
        M ok;
        const F v = in_cells<Z>(c, w, d, m, ok);
        const M rest = V::but_not(m, ok);
        if (!LFDVR_RARELY(V::any(rest))) return v;
        return V::select(rest, v, Z ? value(qx, qy, w, rest) : value(qx, w, qz, rest));
    }

    // w's cell along the moved axis (value_shifted's), its blend fw, and
    // the lanes of m where that cell is c's plus d.
    template <bool Z>
    __attribute__((always_inline)) M shifted_cell(const Cell& c, F w, int d, M m, F& fw) const {
        const I k = V::min(V::max(V::floor_i(w), V::i(0)), Z ? hiz : hiy);
        fw = V::sub(w, V::to_f(k));
        return V::both(m, V::eq(k, V::add(Z ? c.l : c.j, V::i(d))));
    }

    // value_shifted's value from c's rows and the two new rows n0, n1 (at
    // the other axis' lower and upper index) blended along x.
    template <bool Z>
    __attribute__((always_inline)) static F shifted_value(const Cell& c, F fw, int d, F n0, F n1) {
        // The rows at the moved axis' lower and upper index (lo, hi) and at
        // the other axis' lower and upper index (0, 1).
        F lo0, lo1, hi0, hi1;
        if (d > 0) {
            lo0 = Z ? c.c01 : c.c10, lo1 = c.c11;
            hi0 = n0, hi1 = n1;
        } else {
            hi0 = c.c00, hi1 = Z ? c.c10 : c.c01;
            lo0 = n0, lo1 = n1;
        }
        // value()'s order: along y first, then z.
        return Z ? lerp(lerp(lo0, lo1, c.fy), lerp(hi0, hi1, c.fy), fw)
                 : lerp(lerp(lo0, hi0, fw), lerp(lo1, hi1, fw), c.fz);
    }

    // The first of value_shifted's new rows: `along` twice (d > 0) or once
    // back (d < 0) from the cell; the second is `across` from it.
    template <bool Z>
    __attribute__((always_inline)) int shifted_row(int d) const {
        return d > 0 ? 2 * (Z ? sz : sy) : -(Z ? sz : sy);
    }

    // value_shifted in the lanes `ok` of m where w's cell is c's plus d (anything elsewhere).
    template <bool Z>
    __attribute__((always_inline)) F in_cells(const Cell& c, F w, int d, M m, M& ok) const {
        F fw;
        ok = shifted_cell<Z>(c, w, d, m, fw);
        F n[4];
        V::row_pairs(ok, p, V::add(c.cell, V::i(shifted_row<Z>(d))), Z ? sy : sz, n);
        return shifted_value<Z>(c, fw, d, lerp(n[0], n[1], c.fx), lerp(n[2], n[3], c.fx));
    }

    // The y- and z-shifted values' central differences (gradient's gy, gz)
    // where, in every lane of m, all four shifted cells are c's neighbours
    // (false, and gy, gz unset, where not): then their eight new rows are
    // read from one copy of the cells' indices (V::rows_at), not four.
    __attribute__((always_inline)) bool yz_in_cells(F qy, F qz, M m, const Cell& c, F& gy, F& gz) const {
        const F one = V::f(1.0f);
        F fyp, fym, fzp, fzm;
        const M ok = V::both(V::both(shifted_cell<false>(c, clamp(V::add(qy, one), hy), 1, m, fyp),
                                     shifted_cell<false>(c, clamp(V::sub(qy, one), hy), -1, m, fym)),
                             V::both(shifted_cell<true>(c, clamp(V::add(qz, one), hz), 1, m, fzp),
                                     shifted_cell<true>(c, clamp(V::sub(qz, one), hz), -1, m, fzm)));
        const unsigned in = V::bits(m);
        if (LFDVR_RARELY(in == 0 || V::bits(ok) != in)) return false;  // rows_at needs a lane of m
        const int yp = shifted_row<false>(1), ym = shifted_row<false>(-1);
        const int zp = shifted_row<true>(1), zm = shifted_row<true>(-1);
        const int rows[8] = {yp, yp + sz, ym, ym + sz, zp, zp + sy, zm, zm + sy};
        F n[16];
        V::rows_at(m, p, c.cell, rows, n);
        F r[8];
        for (int i = 0; i < 8; ++i) r[i] = lerp(n[2 * i], n[2 * i + 1], c.fx);
        gy = over(V::sub(shifted_value<false>(c, fyp, 1, r[0], r[1]), shifted_value<false>(c, fym, -1, r[2], r[3])),
                  two_sy, inv_two_sy);
        gz = over(V::sub(shifted_value<true>(c, fzp, 1, r[4], r[5]), shifted_value<true>(c, fzm, -1, r[6], r[7])),
                  two_sz, inv_two_sz);
        return true;
    }

    // not_finite(v) is false.
    __attribute__((always_inline)) static M finite(F v) { return V::le(V::abs(v), V::f(3.402823466e38f)); }

    // tf_lookup's table position of v: u clamped to [0, 1], the entry below
    // (times 8: its first float in the pairs) and the blend towards the next.
    __attribute__((always_inline)) void position(F v, I& e8, F& f) const {
        const F u = V::min(V::max(V::mul(V::sub(v, lo), inv_range), V::f(0.0f)), V::f(1.0f));
        const F x = V::mul(u, last);
        const I e = V::min(V::floor_i(x), tf_hi);
        f = V::sub(x, V::to_f(e));
        e8 = V::shl3(e);
    }

    // tf_lookup of values v: all four channels of every lane, read as the
    // table's rows (V::table_rows; a lane the caller ignores reads a valid
    // entry too).
    struct Lookup {
        F f, lo[4], hi[4];
    };
    __attribute__((always_inline)) Lookup lookup(F v) const {
        Lookup l;
        I e8;
        position(v, e8, l.f);  // an entry of the table whatever v is (NaN included)
        V::table_rows(t, e8, l.lo, l.hi);
        return l;
    }
    __attribute__((always_inline)) static F alpha(const Lookup& l) { return lerp(l.lo[3], l.hi[3], l.f); }
    __attribute__((always_inline)) static void colour(const Lookup& l, F& r, F& g, F& b) {
        r = lerp(l.lo[0], l.hi[0], l.f), g = lerp(l.lo[1], l.hi[1], l.f), b = lerp(l.lo[2], l.hi[2], l.f);
    }

    // clampf(v, 0, hi): NaN gives 0.
    __attribute__((always_inline)) static F clamp(F v, F hi) { return V::min(V::max(v, V::f(0.0f)), hi); }

    // d / two, as a multiplication by inv where that is exact (inv != 0).
    __attribute__((always_inline)) static F over(F d, F two, float inv) {
        return inv != 0.0f ? V::mul(d, V::f(inv)) : V::div(d, two);
    }

    // gradient(b, g, q) of sample.h in the lanes of m: the central
    // differences of six trilinear values. With xs (value_quads'), the
    // x-shifted values are its own where their cells were the neighbours and
    // value()'s in the other lanes (at rounding edges and the domain's faces).
    __attribute__((always_inline)) void gradient(F qx, F qy, F qz, M m, const Cell& c, F& gx, F& gy, F& gz,
                                                 const XShifts* xs = nullptr) const {
        const F one = V::f(1.0f);
        const F px = clamp(V::add(qx, one), hx), mx = clamp(V::sub(qx, one), hx);
        F xp, xm;
        if (xs) {
            xp = xs->xp, xm = xs->xm;
            const M rest = V::but_not(m, xs->ok);
            if (LFDVR_RARELY(V::any(rest))) {
                xp = V::select(rest, xp, value(px, qy, qz, rest));
                xm = V::select(rest, xm, value(mx, qy, qz, rest));
            }
        } else {
            xp = value(px, qy, qz, m), xm = value(mx, qy, qz, m);
        }
        gx = over(V::sub(xp, xm), two_sx, inv_two_sx);
        if (xs && yz_in_cells(qy, qz, m, c, gy, gz)) return;
        gy = over(V::sub(value_shifted<false>(qx, qy, qz, clamp(V::add(qy, one), hy), m, c, 1),
                         value_shifted<false>(qx, qy, qz, clamp(V::sub(qy, one), hy), m, c, -1)),
                  two_sy, inv_two_sy);
        gz = over(V::sub(value_shifted<true>(qx, qy, qz, clamp(V::add(qz, one), hz), m, c, 1),
                         value_shifted<true>(qx, qy, qz, clamp(V::sub(qz, one), hz), m, c, -1)),
                  two_sz, inv_two_sz);
    }

    // shade(s, grad, dir, c) of sample.h: n.l and Blinn-Phong, in every lane.
    __attribute__((always_inline)) void light(F gx, F gy, F gz, F dx, F dy, F dz, F& r, F& g, F& b) const {
        light_of<V>(gx, gy, gz, dx, dy, dz, r, g, b);
    }
    // light() in the lanes of O (V, or V4: four steps' lighting at once).
    template <class O>
    __attribute__((always_inline)) void light_of(typename O::F gx, typename O::F gy, typename O::F gz, typename O::F dx,
                                                 typename O::F dy, typename O::F dz, typename O::F& r, typename O::F& g,
                                                 typename O::F& b) const {
        typedef typename O::F F;
        typedef typename O::M M;
        const F one = O::f(1.0f), zero = O::f(0.0f);
        const F len = O::sqrt(O::add(O::add(O::mul(gx, gx), O::mul(gy, gy)), O::mul(gz, gz)));
        const F gd = O::add(O::add(O::mul(gx, dx), O::mul(gy, dy)), O::mul(gz, dz));
        const M lit = O::both(O::gt(len, zero), O::le(O::abs(len), O::f(3.402823466e38f)));
        const F ndl = O::select(lit, one, O::min(O::div(O::abs(gd), len), one));
        const F spec = O::mul(O::f(ks), unit_pow_of<O>(ndl, shininess));
        const F diff = O::add(O::f(ka), O::mul(O::f(kd), ndl));
        auto clamp1 = [&](F v) __attribute__((always_inline)) { return O::min(O::max(v, zero), one); };
        r = clamp1(O::add(O::mul(r, diff), spec));
        g = clamp1(O::add(O::mul(g, diff), spec));
        b = clamp1(O::add(O::mul(b, diff), spec));
    }

    // shade(s, gradient(b, g, q), dir, c) of sample.h in the lanes of m.
    __attribute__((always_inline)) void shade(F qx, F qy, F qz, F dx, F dy, F dz, M m, const Cell& c, F& r, F& g,
                                              F& b) const {
        F gx, gy, gz;
        gradient(qx, qy, qz, m, c, gx, gy, gz);
        light(gx, gy, gz, dx, dy, dz, r, g, b);
    }

    // opacity_correct(a, exponent).
    __attribute__((always_inline)) F opacity(F a) const {
        if (exponent == 1.0f) return a;
        const F one = V::f(1.0f);
        if (exponent == 0.5f) return V::sub(one, V::sqrt(V::sub(one, a)));
        return V::sub(one, unit_pow(V::sub(one, a), exponent));
    }
};

// Along one ray: W consecutive samples at a time, composited in order.
bool integrate_run(const SimdRun& s, const VoxelBlock<float>& b, const IndexRay& r, int k0, int k1, Rgba& acc,
                   int& taken) {
    const Sampler smp(s, b);
    const F q0x = V::f(r.q0.x), q0y = V::f(r.q0.y), q0z = V::f(r.q0.z);
    const F dqx = V::f(r.dq.x), dqy = V::f(r.dq.y), dqz = V::f(r.dq.z);
    alignas(64) float A[W], R[W], G[W], B[W];
    for (int k = k0; k < k1; k += W) {
        const int lanes = k1 - k < W ? k1 - k : W;
        const M active = V::first(lanes);
        const F kf = V::to_f(V::add(V::i(k), V::iota()));
        const F qx = at(q0x, kf, dqx), qy = at(q0y, kf, dqy), qz = at(q0z, kf, dqz);
        Sampler::Cell cell;
        const F v = smp.value(qx, qy, qz, active, s.shading.enabled ? &cell : nullptr);
        const Sampler::Lookup at_v = smp.lookup(v);
        const F ca = smp.alpha(at_v);
        // Non-finite values and zero opacity are transparent.
        const M seen = V::both(V::both(active, Sampler::finite(v)), V::gt(ca, V::f(0.0f)));
        const unsigned visible = V::bits(seen);
        if (!visible) {
            taken += lanes;
            continue;
        }
        V::store(A, smp.opacity(ca));
        F cr, cg, cb;
        smp.colour(at_v, cr, cg, cb);
        if (s.shading.enabled)
            smp.shade(qx, qy, qz, V::f(r.dir.x), V::f(r.dir.y), V::f(r.dir.z), seen, cell, cr, cg, cb);
        V::store(R, cr);
        V::store(G, cg);
        V::store(B, cb);
        for (int n = 0; n < lanes; ++n) {  // front to back, as integrate_sample
            ++taken;
            if (!((visible >> n) & 1)) continue;
            const float w = (1.0f - acc.a) * A[n];
            acc.r += w * R[n];
            acc.g += w * G[n];
            acc.b += w * B[n];
            acc.a += w;
            if (!(acc.a < s.ert)) return false;
        }
    }
    return true;
}

// The rays of pixels (xs[l], ys[l]) of `view` (index_ray of view_ray; their
// origin, q0, is the view's), and which of the first `lanes` box_range(r,
// lo, hi) keeps, as bits, with their estimated [kmin, kmax]: computed here
// rather than stored, a brick pass touches no per-pixel memory but its
// sub-buffers. The lanes take pixels of several rows where an entry's rows
// are short (a brick's rectangle is a few pixels wide).
int pixel_rays(const CameraParams& c, const GridParams& g, const MarchParams& m, int view, const int* xs, const int* ys,
               int lanes, V3 q0, V3 lo, V3 hi, float* kmin_out, float* kmax_out, float* dq_out, float* idq_out,
               float* dir_out) {
    // view_ray(): the scalar parts, then the pixel's window point (a, b).
    const float ox = ((float)(view % c.nu) - 0.5f * (float)(c.nu - 1)) * c.bx;
    const float oy = -((float)(view / c.nu) - 0.5f * (float)(c.nv - 1)) * c.by;
    const F x = V::to_f(V::load(xs)), y = V::to_f(V::load(ys));
    const F half = V::f(0.5f), one = V::f(1.0f), two = V::f(2.0f);
    const F b = V::mul(V::sub(one, V::div(V::mul(two, V::add(y, half)), V::f((float)c.height))), V::f(c.half_h));
    const F a = V::mul(V::sub(V::div(V::mul(two, V::add(x, half)), V::f((float)c.width)), one), V::f(c.half_w));
    const F a_ox = V::sub(a, V::f(ox)), b_oy = V::sub(b, V::f(oy));
    const V3 f = c.focus * c.forward;
    // u = (b - oy) * up, added last
    const F vx = V::add(V::add(V::f(f.x), V::mul(a_ox, V::f(c.right.x))), V::mul(b_oy, V::f(c.up.x)));
    const F vy = V::add(V::add(V::f(f.y), V::mul(a_ox, V::f(c.right.y))), V::mul(b_oy, V::f(c.up.y)));
    const F vz = V::add(V::add(V::f(f.z), V::mul(a_ox, V::f(c.right.z))), V::mul(b_oy, V::f(c.up.z)));
    const F inv_len = V::div(V::f(1.0f), V::sqrt(V::add(V::add(V::mul(vx, vx), V::mul(vy, vy)), V::mul(vz, vz))));
    // index_ray(): dq = step * (dir * inv_spacing), tiny components flushed.
    const F dirs[3] = {V::mul(inv_len, vx), V::mul(inv_len, vy), V::mul(inv_len, vz)};
    const F zero = V::f(0.0f);
    F kmin = zero, kmax = V::f(3.0e9f);
    M miss = V::but_not(V::first(W), V::first(lanes));
    for (int axis = 0; axis < 3; ++axis) {
        F dq = V::mul(V::f(m.step), V::mul(dirs[axis], V::f(comp(g.inv_spacing, axis))));
        dq = V::select(V::lt(V::abs(dq), V::f(1e-30f)), dq, zero);
        const M still = V::eq(dq, zero);
        const F inv = V::select(still, V::div(V::f(1.0f), dq), zero);
        V::store(dq_out + 16 * axis, dq);  // rows of 16 lanes, whatever W
        V::store(idq_out + 16 * axis, inv);
        V::store(dir_out + 16 * axis, dirs[axis]);
        // box_range(): a ray not moving along the axis misses unless it lies in the slab.
        const F q = V::f(comp(q0, axis)), l = V::f(comp(lo, axis)), h = V::f(comp(hi, axis));
        miss = V::either(miss, V::both(still, V::either(V::lt(q, l), V::gt(q, h))));
        const F t1 = V::mul(V::sub(l, q), inv), t2 = V::mul(V::sub(h, q), inv);
        kmin = V::select(still, V::max(kmin, V::min(t1, t2)), kmin);
        kmax = V::select(still, V::min(kmax, V::max(t1, t2)), kmax);
    }
    V::store(kmin_out, kmin);
    V::store(kmax_out, kmax);
    return (int)V::bits(V::but_not(V::le(kmin, V::add(kmax, V::f(2.0f))), miss));
}

// The samples k0 .. k1 - 1 of r its brick owns in a non-empty leaf, W at a
// time, as runs of consecutive k.
int list_samples(const ListParams& p, const IndexRay& r, int k0, int k1, int* runs, int& nruns) {
    const BrickOwner& o = p.brick;
    const LeafMask& m = p.m;
    const F q0x = V::f(r.q0.x), q0y = V::f(r.q0.y), q0z = V::f(r.q0.z);
    const F dqx = V::f(r.dq.x), dqy = V::f(r.dq.y), dqz = V::f(r.dq.z);
    const F zero = V::f(0.0f);
    const F dhx = V::f((float)(o.g.nx - 1)), dhy = V::f((float)(o.g.ny - 1)), dhz = V::f((float)(o.g.nz - 1));
    const I bhx = V::i(o.nbx - 1), bhy = V::i(o.nby - 1), bhz = V::i(o.nbz - 1);
    const I bx = V::i(o.bx), by = V::i(o.by), bz = V::i(o.bz);
    // With a power-of-two brick size, region_index(c) == b is b * size <= c
    // < (b + 1) * size (the scaling is exact), the last brick closed by the
    // domain: two comparisons per axis instead of the index.
    const bool exact = o.inv != 0.0f;
    const float big = 3.0e38f;
    const F lox = V::f(o.bx * o.size), loy = V::f(o.by * o.size), loz = V::f(o.bz * o.size);
    const F hix = V::f(o.bx == o.nbx - 1 ? big : (o.bx + 1) * o.size);
    const F hiy = V::f(o.by == o.nby - 1 ? big : (o.by + 1) * o.size);
    const F hiz = V::f(o.bz == o.nbz - 1 ? big : (o.bz + 1) * o.size);
    const float leaf = (float)m.leaf, leaf_inv = exact_inverse(leaf);
    const I lhx = V::i(m.nx - 1), lhy = V::i(m.ny - 1), lhz = V::i(m.nz - 1), lnx = V::i(m.nx), lny = V::i(m.ny);
    // Leaves are tested where some are empty: in a register (LeafBits), or by their flags.
    const bool test_leaves = m.empty && !(p.leaves && p.leaves->full);
    const bool in_register = p.leaves != nullptr;
    const typename V::Bits bits = V::load_bits(in_register ? p.leaves->bits : kNoBits);
    const I llx = V::i(in_register ? p.leaves->lo[0] : 0), lly = V::i(in_register ? p.leaves->lo[1] : 0),
            llz = V::i(in_register ? p.leaves->lo[2] : 0);
    int n = 0, m_runs = 0;
    for (int k = k0; k < k1; k += W) {
        LFDVR_MCA_BEGIN("listing");
        const F kf = V::to_f(V::add(V::i(k), V::iota()));
        const F qx = at(q0x, kf, dqx), qy = at(q0y, kf, dqy), qz = at(q0z, kf, dqz);
        // BrickOwner: in the domain and in this brick.
        M keep = V::first(k1 - k);
        keep = V::both(keep, V::both(V::both(V::le(qx, dhx), V::le(qy, dhy)), V::le(qz, dhz)));
        if (exact) {
            keep = V::both(keep, V::both(V::both(V::ge(qx, lox), V::ge(qy, loy)), V::ge(qz, loz)));
            keep = V::both(keep, V::both(V::both(V::lt(qx, hix), V::lt(qy, hiy)), V::lt(qz, hiz)));
        } else {
            keep = V::both(keep, V::both(V::both(V::ge(qx, zero), V::ge(qy, zero)), V::ge(qz, zero)));
            keep = V::both(keep, V::both(V::both(V::eq(region(qx, o.size, o.inv, bhx), bx),
                                                 V::eq(region(qy, o.size, o.inv, bhy), by)),
                                         V::eq(region(qz, o.size, o.inv, bhz), bz)));
        }
        if (test_leaves && V::any(keep)) {  // and its leaf is not empty
            const I lx = region(qx, leaf, leaf_inv, lhx), ly = region(qy, leaf, leaf_inv, lhy),
                    lz = region(qz, leaf, leaf_inv, lhz);
            if (in_register) {
                const I bit = V::add(V::shl3(V::add(V::shl3(V::sub(lz, llz)), V::sub(ly, lly))), V::sub(lx, llx));
                keep = V::test_bit(keep, bits, bit);
            } else {
                const I id = V::add(V::mul(V::add(V::mul(lz, lny), ly), lnx), lx);
                keep = V::but_not(keep, V::lt(V::i(0), V::gather_u8(keep, m.empty, id)));
            }
        }
        // The kept lanes' runs, the first joined to the last run where it continues it.
        unsigned kept = V::bits(keep);
        n += __builtin_popcount(kept);
        while (kept) {
            const int a = __builtin_ctz(kept), len = __builtin_ctz(~(kept >> a));
            if (m_runs && runs[2 * m_runs - 1] == k + a) {
                runs[2 * m_runs - 1] = k + a + len;
            } else {
                runs[2 * m_runs] = k + a, runs[2 * m_runs + 1] = k + a + len;
                ++m_runs;
            }
            kept &= ~0u << (a + len);
        }
        LFDVR_MCA_END("listing");
    }
    nruns = m_runs;
    return n;
}

// A packet of up to W rays of the batch, each taking its n-th listed sample
// at step n; compositing blended into the visible lanes.
template <bool shaded>
i64 sample_packet_as(const SimdRun& s, const VoxelBlock<float>& b, RayBatch& batch, const int* rays, int lanes) {
    const Sampler smp(s, b);
    const F one = V::f(1.0f), ert = V::f(s.ert);
    alignas(64) int ray[W] = {};
    for (int l = 0; l < lanes; ++l) ray[l] = rays[l];
    const I id = V::load(ray);
    const M in_packet = V::first(lanes);
    const F q0x = V::gather(batch.q0x, id), q0y = V::gather(batch.q0y, id), q0z = V::gather(batch.q0z, id);
    const F dqx = V::gather(batch.dqx, id), dqy = V::gather(batch.dqy, id), dqz = V::gather(batch.dqz, id);
    F R = V::gather(batch.r, id), G = V::gather(batch.g, id), B = V::gather(batch.b, id), A = V::gather(batch.a, id);
    const F dx = shaded ? V::gather(batch.dirx, id) : V::f(0.0f), dy = shaded ? V::gather(batch.diry, id) : dx,
            dz = shaded ? V::gather(batch.dirz, id) : dx;
    int longest = 0;
    for (int l = 0; l < lanes; ++l) longest = batch.len[ray[l]] > longest ? batch.len[ray[l]] : longest;
    M alive = in_packet;
    I taken = V::i(0);
    // Each lane walks its runs: k up to the end of run `run`, the next run's
    // bounds loaded a run ahead, so that no step's k waits on a load.
    const int* runs = batch.runs.data();
    const I list = V::mul(id, V::i(batch.room)), one_i = V::i(1), two_i = V::i(2);
    const I nruns = V::select(in_packet, V::i(0), V::gather(batch.nruns, id));
    I run = V::i(0);
    M has = V::lt(run, nruns);
    I k = V::gather(has, runs, list), end = V::gather(has, runs, V::add(list, one_i));
    const M second = V::lt(one_i, nruns);
    I next_k = V::gather(second, runs, V::add(list, two_i)), next_end = V::gather(second, runs, V::add(list, V::i(3)));

    // A step's position and value are computed a step ahead: the next
    // step's voxel loads issue before this step's table lookups and
    // compositing, so that their latencies overlap. Lanes with a sample
    // load voxels whether terminated or not: masking the loads by
    // termination would chain each step to the last.
    struct Ahead {
        M in_run;
        F qx, qy, qz, v;
        Sampler::Cell cell;
        Sampler::XShifts xs;
    };
    auto fetch = [&](Ahead& a) __attribute__((always_inline)) {
        a.in_run = has;
        if (!V::any(has)) return;
        const F kf = V::to_f(k);
        // The next k: the run's next sample, or the next run's first.
        k = V::add(k, one_i);
        const M ended = V::both(has, V::eq(k, end));
        if (LFDVR_RARELY(V::any(ended))) {
            run = V::select(ended, run, V::add(run, one_i));
            k = V::select(ended, k, next_k), end = V::select(ended, end, next_end);
            has = V::lt(run, nruns);
            const M more = V::both(ended, V::lt(V::add(run, one_i), nruns));
            const I at = V::add(V::add(list, two_i), V::add(run, run));
            next_k = V::select(more, next_k, V::gather(more, runs, at));
            next_end = V::select(more, next_end, V::gather(more, runs, V::add(at, one_i)));
        }
        a.qx = at(q0x, kf, dqx), a.qy = at(q0y, kf, dqy), a.qz = at(q0z, kf, dqz);
        a.v =
            shaded ? smp.value_quads(a.qx, a.qy, a.qz, a.in_run, a.cell, a.xs) : smp.value(a.qx, a.qy, a.qz, a.in_run);
    };
    // Shaded, a step's lighting (a square root, two divisions and unit_pow:
    // a long chain of latencies, but none that the next step waits on, as
    // the opacity does not depend on it) is left to `light_steps`, a few
    // steps at a time: then the chains of several steps overlap instead of
    // each one holding up its own step (4 steps at a time, their chains
    // interleaved in the code: faster on a Zen 3 than 2, 8 or 16, or than
    // 2 or 8 interleaved).
    // Each lane's colours still add up in step order, so the sums are the
    // same.
    struct Lit {
        F gx, gy, gz, r, g, b, w;
        M visible;
    };
    constexpr int kLit = 4;  // flat packets defer nothing (pending stays 0)
    Lit lit[kLit];
    int pending = 0;
    auto light_steps = [&]() __attribute__((always_inline)) {
        auto add = [&](const Lit& s) __attribute__((always_inline)) {
            R = V::select(s.visible, R, V::add(R, V::mul(s.w, s.r)));
            G = V::select(s.visible, G, V::add(G, V::mul(s.w, s.g)));
            B = V::select(s.visible, B, V::add(B, V::mul(s.w, s.b)));
        };
        if (pending == 4) {  // a full batch: the four steps' lighting interleaved (V4)
            auto four = [&](F Lit::* f) __attribute__((always_inline)) {
                return V4::F{{lit[0].*f, lit[1].*f}, {lit[2].*f, lit[3].*f}};
            };
            auto all = [](F x) __attribute__((always_inline)) { return V4::F{{x, x}, {x, x}}; };
            V4::F r = four(&Lit::r), g = four(&Lit::g), b = four(&Lit::b);
            smp.light_of<V4>(four(&Lit::gx), four(&Lit::gy), four(&Lit::gz), all(dx), all(dy), all(dz), r, g, b);
            auto put = [&](F Lit::* f, const V4::F& v) __attribute__((always_inline)) {
                lit[0].*f = v.a.a, lit[1].*f = v.a.b, lit[2].*f = v.b.a, lit[3].*f = v.b.b;
            };
            put(&Lit::r, r), put(&Lit::g, g), put(&Lit::b, b);
        } else {
            for (int i = 0; i < pending; ++i)
                smp.light(lit[i].gx, lit[i].gy, lit[i].gz, dx, dy, dz, lit[i].r, lit[i].g, lit[i].b);
        }
        for (int i = 0; i < pending; ++i) add(lit[i]);
        pending = 0;
    };
    // One step: cur's samples integrated, next's fetched. The loop
    // alternates two Aheads in their roles rather than copying next into
    // cur (a copy of some twenty vectors through the stack every step).
    auto step = [&](Ahead& cur, Ahead& next) __attribute__((always_inline)) {
        if constexpr (shaded) LFDVR_MCA_BEGIN("packet_step_shaded");
        else LFDVR_MCA_BEGIN("packet_step_flat");
        const M live = V::both(cur.in_run, alive);
        if (!V::any(live)) return false;
        fetch(next);
        taken = V::count(taken, live);
        const F v = cur.v;
        const Sampler::Lookup at_v = smp.lookup(v);
        const F ca = smp.alpha(at_v);
        // Non-finite values and zero opacity are transparent.
        const M visible = V::both(V::both(live, Sampler::finite(v)), V::gt(ca, V::f(0.0f)));
        if (V::any(visible)) {
            // integrate_sample's compositing, in the visible lanes.
            const F w = V::mul(V::sub(one, A), smp.opacity(ca));
            F cr, cg, cb;
            smp.colour(at_v, cr, cg, cb);
            if constexpr (shaded) {
                Lit& s = lit[pending++];
                smp.gradient(cur.qx, cur.qy, cur.qz, visible, cur.cell, s.gx, s.gy, s.gz, &cur.xs);
                s.r = cr, s.g = cg, s.b = cb, s.w = w, s.visible = visible;
                if (pending == kLit) light_steps();
            } else {
                R = V::select(visible, R, V::add(R, V::mul(w, cr)));
                G = V::select(visible, G, V::add(G, V::mul(w, cg)));
                B = V::select(visible, B, V::add(B, V::mul(w, cb)));
            }
            A = V::select(visible, A, V::add(A, w));
            // A lane stops at the sample that takes it to the ERT threshold.
            alive = V::but_not(alive, V::both(visible, V::not_lt(A, ert)));
        }
        if constexpr (shaded) LFDVR_MCA_END("packet_step_shaded");
        else LFDVR_MCA_END("packet_step_flat");
        return true;
    };
    Ahead even, odd;
    fetch(even);
    for (int n = 0; n < longest; n += 2)
        if (!step(even, odd) || n + 1 == longest || !step(odd, even)) break;
    light_steps();
    alignas(64) float r[W], g[W], bl[W], a[W];
    alignas(64) int counts[W];
    V::store(r, R), V::store(g, G), V::store(bl, B), V::store(a, A), V::store(counts, taken);
    i64 total = 0;
    for (int l = 0; l < lanes; ++l) {
        const int i = ray[l];
        batch.r[i] = r[l], batch.g[i] = g[l], batch.b[i] = bl[l], batch.a[i] = a[l];
        total += counts[l];
    }
    return total;
}

i64 sample_packet(const SimdRun& s, const VoxelBlock<float>& b, RayBatch& batch, const int* rays, int lanes) {
    return s.shading.enabled ? sample_packet_as<true>(s, b, batch, rays, lanes)
                             : sample_packet_as<false>(s, b, batch, rays, lanes);
}

#undef LFDVR_INLINE
#undef LFDVR_RARELY
#undef LFDVR_MCA_BEGIN
#undef LFDVR_MCA_END
