// The kernels' launch record from the page's own rig state, by the server's rules, so that
// an orbit, zoom, view-cone or TF edit is drawn with no round trip:
//   orbitCamera   lfdvr/viewer/rig.py Orbit.camera + lfdvr/_camera.py LightFieldCamera
//   cameraParams  lfdvr/_params.py camera_params (the rig moved into the volume's index frame)
//   marchParams   lfdvr/_params.py march_params
//   launchParams  the core's make_launch_params, laid out from the core's record table
//   tfTable       lfdvr/viewer/rig.py TFEdit.transfer_function (np.interp of the points)
// All in float64 as numpy computes it; the record stores float32 (tests compare the bytes
// with lfdvr._core.launch_params).

const radians = (d) => d * (Math.PI / 180);
const sub = (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
const add = (a, b) => [a[0] + b[0], a[1] + b[1], a[2] + b[2]];
const scale = (k, a) => [k * a[0], k * a[1], k * a[2]];
const norm = (a) => Math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]);
const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
const matvec = (m, v) => m.map((row) => row[0] * v[0] + row[1] * v[1] + row[2] * v[2]);

// The orbit's geometry, as lfdvr/_camera.py computes it (orbit_axes, orbit_direction,
// zoomed_fov, cone_baseline).
export function orbitAxes(up) {
  const ref = Math.abs(up[2]) < 0.9 ? [0, 0, 1] : [0, 1, 0];
  const d = ref[0] * up[0] + ref[1] * up[1] + ref[2] * up[2];
  let front = sub(ref, scale(d, up));
  front = scale(1 / norm(front), front);
  return [front, cross(up, front)];
}

export function orbitDirection(up, azimuth, elevation) {
  const [front, side] = orbitAxes(up);
  const c = Math.cos(elevation);
  return add(scale(c, add(scale(Math.cos(azimuth), front), scale(Math.sin(azimuth), side))),
    scale(Math.sin(elevation), up));
}

const zoomedFov = (fovY, zoom) => (2 * Math.atan(Math.tan(radians(fovY) / 2) / zoom)) * (180 / Math.PI);

function coneBaseline(cone, focus, [nu, nv]) {
  const spread = 2.0 * focus * Math.tan(radians(cone) / 2.0);
  return [nu > 1 ? spread / (nu - 1) : 0.0, nv > 1 ? spread / (nv - 1) : 0.0];
}

// rig: {target, distance, up, fov_y} of the server's orbit (Orbit.rig); orbit: {azimuth,
// elevation, zoom, cone}; views [nu, nv]; viewSize [W, H].
export function orbitCamera(rig, orbit, views, viewSize) {
  const dir = orbitDirection(rig.up, radians(orbit.azimuth), radians(orbit.elevation));
  return lightFieldCamera(add(rig.target, scale(rig.distance, dir)), rig.target, rig.up,
    views, viewSize, zoomedFov(rig.fov_y, orbit.zoom), coneBaseline(orbit.cone, rig.distance, views));
}

export function lightFieldCamera(center, lookAt, up, views, viewSize, fovY, baseline) {
  const view = sub(lookAt, center);
  const dist = norm(view);
  const forward = view.map((v) => v / dist);
  let right = cross(forward, up);
  const rn = norm(right);
  right = right.map((v) => v / rn);
  const trueUp = cross(right, forward);
  const focus = dist;
  const h = focus * Math.tan(radians(fovY) / 2.0);
  const [W, H] = viewSize;
  return {
    center, forward, right, up: trueUp, focus, half_w: (h * W) / H, half_h: h,
    bx: baseline[0], by: baseline[1], nu: views[0], nv: views[1], width: W, height: H,
  };
}

const isIdentity = (d) => d.every((row, i) => row.every((v, j) => v === (i === j ? 1 : 0)));

// volume: {direction (rows), origin} of the step rendered.
export function cameraParams(cam, volume) {
  if (!volume || !volume.direction || isIdentity(volume.direction)) return cam;
  // World p = origin + D q'; D orthonormal, so q' = D^T (p - origin).
  const D = volume.direction, rot = [0, 1, 2].map((i) => [D[0][i], D[1][i], D[2][i]]);
  const o = volume.origin;
  return {
    ...cam,
    center: add(o, matvec(rot, sub(cam.center, o))),
    forward: matvec(rot, cam.forward), right: matvec(rot, cam.right), up: matvec(rot, cam.up),
  };
}

// options: the server's march options {step, ref_step, ert, jitter, shading}; spacing (x, y, z).
export function marchParams(spacing, options) {
  const smallest = Math.min(...spacing);
  const step = options.step == null ? 0.5 * smallest : options.step;
  const ref = options.ref_step == null ? smallest : options.ref_step;
  const s = options.shading;
  return {
    step, opacity_exponent: step / ref, ert: options.ert, jitter: options.jitter ? 1 : 0,
    shading: s ? 1 : 0, ka: s ? s.ka : 0, kd: s ? s.kd : 0, ks: s ? s.ks : 0, shininess: s ? s.shininess : 0,
  };
}

// Fills a record from its layout ([size, [[name, numpy format, offset], ...]]) by name;
// `values` maps a field name to a number (missing fields stay 0).
export function fillRecord(layout, values, into = null) {
  const [size, fields] = layout;
  const buf = into || new ArrayBuffer(size);
  const dv = new DataView(buf);
  for (const [name, fmt, offset] of fields) {
    const value = values[name];
    if (value == null) continue;
    const items = Array.isArray(value) ? value : [value];  // an array field: its elements in order
    items.forEach((v, k) => {
      if (fmt === "<f4") dv.setFloat32(offset + 4 * k, v, true);
      else if (fmt === "<i4") dv.setInt32(offset + 4 * k, v, true);
      else if (fmt === "<u4") dv.setUint32(offset + 4 * k, v, true);
      else if (fmt === "<i8" || fmt === "<u8") {
        dv.setUint32(offset + 8 * k, v % 2 ** 32, true);
        dv.setUint32(offset + 8 * k + 4, Math.floor(v / 2 ** 32), true);
      } else throw new Error(`record field ${name}: format ${fmt} is not handled`);
    });
  }
  return buf;
}

// The LaunchParams of one render: cam from cameraParams, volume {shape [nz, ny, nx], spacing,
// origin}, tf {n, range [lo, hi]}, march from marchParams.
export function launchValues(cam, volume, tf, march) {
  const v = {};
  ["x", "y", "z"].forEach((a, k) => {
    v[`center_${a}`] = cam.center[k]; v[`forward_${a}`] = cam.forward[k];
    v[`right_${a}`] = cam.right[k]; v[`up_${a}`] = cam.up[k];
    v[`origin_${a}`] = volume.origin[k];
    const s = Math.fround(volume.spacing[k]);
    v[`spacing_${a}`] = s;
    v[`inv_spacing_${a}`] = Math.fround(1 / s);  // 1.0f / (float)spacing
  });
  for (const k of ["focus", "half_w", "half_h", "bx", "by", "nu", "nv", "width", "height"]) v[k] = cam[k];
  [v.nz, v.ny, v.nx] = volume.shape;
  Object.assign(v, march);
  const [lo, hi] = tf.range;
  v.tf_n = tf.n; v.tf_lo = lo; v.tf_inv_range = 1.0 / (hi - lo);
  return v;
}

// The 6-control-point opacity curve of the TF editor over a preset's table: np.interp of the
// points at u = linspace(0, 1, N), stored in float32 (TFEdit.transfer_function).
export function tfTable(base, points, edited) {
  const table = new Float32Array(base);
  if (!edited || !points || points.length === 0) return table;
  const n = table.length / 4, step = 1 / (n - 1);
  const xs = points.map((p) => p[0]), ys = points.map((p) => p[1]);
  for (let i = 0; i < n; i++) table[4 * i + 3] = interp(i === n - 1 ? 1 : i * step, xs, ys);
  return table;
}

// numpy's interp, its special cases included.
export function interp(x, xp, fp) {
  const last = xp.length - 1;
  if (x > xp[last]) return fp[last];
  if (x < xp[0]) return fp[0];
  let j = 0, hi = last;  // the last j with xp[j] <= x
  while (j < hi) { const m = (j + hi + 1) >> 1; if (xp[m] <= x) j = m; else hi = m - 1; }
  if (j === last) return fp[j];
  if (xp[j] === x) return fp[j];
  const slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j]);
  let r = slope * (x - xp[j]) + fp[j];
  if (Number.isNaN(r)) {
    r = slope * (x - xp[j + 1]) + fp[j + 1];
    if (Number.isNaN(r) && fp[j] === fp[j + 1]) r = fp[j];
  }
  return r;
}
