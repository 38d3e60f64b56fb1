// The light field rendered in the page with WebGPU: the WebGPU backend's own WGSL module
// (served by the viewer, lfdvr/backends/webgpu_compile.py), its naive or octree ray caster
// (an invocation per pixel, the views along the dispatch's z), into the float RGBA image
// buffer the backend reads back; then a small pass of our own packs the views into RGBA8
// pixels of the server's atlas layout (grid, or Looking Glass quilt): all of it, or the tile
// of the one view rendered while the user drags; the page draws from its atlas canvas.
//
// The octree's empty flags depend on the transfer function: the page computes each node's
// value range once per volume (as the core's build_octree does) and classifies the nodes
// against the TF on every TF edit (the core's tf_range_empty), so an edit needs no server.
import { cameraParams, fillRecord, launchValues, marchParams, orbitCamera, tfTable } from "./camera.js";

// Bindings of webgpu_entry.wgsl (group 0): 0 LaunchParams, 1 TF table, 2 voxels, 3 image,
// 4 sample counters, 5 octree flags, 6 OctreeParams; group 1: the dispatch's Wave record,
// whose view0 is the first view of the dispatch (image slot z holds view view0 + z).
const COUNTERS_BYTES = 4 * 256;
const MAX_VIEWS = 65535;  // the dispatch's z
const MIN_BYTES = 16;

export class GpuUnavailable extends Error {}

const PACK_WGSL = `
struct Atlas { w: u32, h: u32, nu: u32, views: u32, cols: u32, rows: u32, quilt: u32, aw: u32, ah: u32,
               ox: u32, oy: u32, pw: u32, ph: u32 }  // the part packed: pw x ph pixels from (ox, oy)
@group(0) @binding(0) var<uniform> a: Atlas;
@group(0) @binding(1) var<storage, read> image: array<f32>;
@group(0) @binding(2) var<storage, read_write> atlas: array<u32>;
// encode.atlas: clip to [0, 1], * 255, + 0.5, truncated; premultiplied colour over black.
fn byte(v: f32) -> u32 { return u32(clamp(v, 0.0, 1.0) * 255.0 + 0.5); }
@compute @workgroup_size(8, 8, 1)
fn pack(@builtin(global_invocation_id) gid: vec3<u32>) {
  if (gid.x >= a.pw || gid.y >= a.ph) { return; }
  let id = vec2<u32>(gid.x + a.ox, gid.y + a.oy);
  if (id.x >= a.aw || id.y >= a.ah) { return; }
  let c = id.x / a.w;
  let r = id.y / a.h;
  var view = r * a.nu + c;                                  // grid: view (i, j) at column i, row j
  if (a.quilt == 1u) { view = (a.rows - 1u - r) * a.cols + c; }  // quilt: tile 0 bottom-left
  var px = 0xff000000u;
  if (c < a.cols && view < a.views) {
    let o = 4u * ((view * a.h + id.y % a.h) * a.w + id.x % a.w);
    px = byte(image[o]) | (byte(image[o + 1u]) << 8u) | (byte(image[o + 2u]) << 16u) | 0xff000000u;
  }
  atlas[gid.y * a.pw + gid.x] = px;
}`;

const TYPED = {
  float32: Float32Array, uint8: Uint8Array, uint16: Uint16Array, int8: Int8Array, int16: Int16Array,
  float16: Uint16Array,
};
const ITEMSIZE = { float32: 4, uint8: 1, uint16: 2, int8: 1, int16: 2, float16: 2 };

const mib = (n) => `${(n / 2 ** 20).toFixed(1)} MiB`;

// The byte offset of each field of the module's `struct Wave` (all 32-bit scalars).
export function waveLayout(code) {
  const m = /struct\s+Wave\s*\{([^}]*)\}/.exec(code.replace(/\/\/[^\n]*/g, ""));
  if (!m) throw new GpuUnavailable("the kernels have no Wave record");
  const names = m[1].split(",").map((f) => f.split(":")[0].trim()).filter(Boolean);
  return { size: 4 * names.length, offset: Object.fromEntries(names.map((n, k) => [n, 4 * k])) };
}

function softwareAdapter(adapter, info) {
  if (adapter.isFallbackAdapter || info.isFallbackAdapter) return true;
  return /swiftshader|llvmpipe|lavapipe|warp|software/i.test(`${info.vendor} ${info.architecture} ${info.device} ${info.description}`);
}

// The page's WebGPU device, or GpuUnavailable with the reason.
export async function openGpu() {
  if (!navigator.gpu) throw new GpuUnavailable("this browser has no WebGPU (navigator.gpu is missing)");
  let adapter = null;
  try { adapter = await navigator.gpu.requestAdapter({ powerPreference: "high-performance" }); }
  catch (err) { throw new GpuUnavailable(`requestAdapter failed: ${err.message}`); }
  if (!adapter) throw new GpuUnavailable("no WebGPU adapter (navigator.gpu.requestAdapter() gave none)");
  const info = adapter.info || {};
  const name = [info.vendor, info.architecture, info.device, info.description].filter(Boolean).join(" ") || "unnamed adapter";
  const software = softwareAdapter(adapter, info);
  const L = adapter.limits;
  const requiredLimits = {
    maxStorageBufferBindingSize: L.maxStorageBufferBindingSize,
    maxBufferSize: L.maxBufferSize,
  };
  const requiredFeatures = adapter.features.has("timestamp-query") ? ["timestamp-query"] : [];
  let device;
  try { device = await adapter.requestDevice({ requiredLimits, requiredFeatures }); }
  catch (err) { throw new GpuUnavailable(`requestDevice failed: ${err.message}`); }
  return new GpuRenderer(device, { name, software, storageBuffers: L.maxStorageBuffersPerShaderStage });
}

export class GpuRenderer {
  constructor(device, adapter) {
    this.device = device;
    this.adapter = adapter;
    this.limits = device.limits;
    this.timestamps = device.features.has("timestamp-query");
    this.pipelines = new Map();
    this.buffers = {};
    this.volume = null;      // {header, buffer, octree}
    this.flagsKey = null;
    this.onLost = null;
    this.destroyed = false;
    device.lost.then((info) => { if (!this.destroyed && this.onLost) this.onLost(info.message || info.reason || "device lost"); });
    const u = GPUBufferUsage;
    this.P = device.createBuffer({ size: 256, usage: u.UNIFORM | u.COPY_DST });
    this.A = device.createBuffer({ size: 64, usage: u.UNIFORM | u.COPY_DST });
    this.O = device.createBuffer({ size: 512, usage: u.STORAGE | u.COPY_DST });
    this.W = device.createBuffer({ size: 256, usage: u.UNIFORM | u.COPY_DST });
    this.counters = device.createBuffer({ size: COUNTERS_BYTES, usage: u.STORAGE | u.COPY_DST });
    if (this.timestamps) {
      this.querySet = device.createQuerySet({ type: "timestamp", count: 2 });
      this.resolve = device.createBuffer({ size: 16, usage: u.QUERY_RESOLVE | u.COPY_SRC });
      this.stamps = device.createBuffer({ size: 16, usage: u.COPY_DST | u.MAP_READ });
    }
  }

  destroy() { this.destroyed = true; this.device.destroy(); }

  cap() { return Math.min(this.limits.maxStorageBufferBindingSize, this.limits.maxBufferSize); }

  // Throws GpuUnavailable when `bytes` cannot be bound as one storage buffer.
  checkSize(bytes, what) {
    if (bytes > this.cap()) {
      throw new GpuUnavailable(`the ${what} needs ${mib(bytes)} in one buffer; this adapter binds at most ${mib(this.cap())}`);
    }
  }

  buffer(name, bytes, usage) {
    bytes = Math.max(MIN_BYTES, Math.ceil(bytes / 4) * 4);
    const old = this.buffers[name];
    if (old && old.size === bytes) return old;
    if (old) old.destroy();
    this.buffers[name] = this.device.createBuffer({ size: bytes, usage });
    return this.buffers[name];
  }

  // The ray caster of one variant from the served module (compiled once).
  async pipeline(url, dtype, shading, method) {
    const key = `${dtype}/${shading}/${method}`;
    if (this.pipelines.has(key)) return this.pipelines.get(key);
    const modKey = `${dtype}/${shading}`;
    let module = this.pipelines.get(modKey);
    if (!module) {
      const response = await fetch(url);
      if (!response.ok) throw new GpuUnavailable(`the kernels (${url}) gave HTTP ${response.status}`);
      const code = await response.text();
      this.wave = waveLayout(code);
      module = this.device.createShaderModule({ code, label: `lfdvr ${modKey}` });
      const errors = (await module.getCompilationInfo()).messages.filter((m) => m.type === "error");
      if (errors.length) throw new GpuUnavailable(`the kernels do not compile here: ${errors[0].lineNum}: ${errors[0].message}`);
      this.pipelines.set(modKey, module);
    }
    let pipe;
    try {
      pipe = await this.device.createComputePipelineAsync({ layout: "auto", compute: { module, entryPoint: `lfdvr_${method}` } });
    } catch (err) { throw new GpuUnavailable(`the ${method} kernel cannot run here: ${err.message}`); }
    this.pipelines.set(key, pipe);
    return pipe;
  }

  async packPipeline() {
    if (!this.pack) {
      const module = this.device.createShaderModule({ code: PACK_WGSL, label: "lfdvr atlas" });
      this.pack = await this.device.createComputePipelineAsync({ layout: "auto", compute: { module, entryPoint: "pack" } });
    }
    return this.pack;
  }

  // A volume message's header and its decompressed voxels (little-endian, C order).
  setVolume(header, bytes, leaf) {
    const t0 = performance.now();
    const [nz, ny, nx] = header.shape;
    if (!TYPED[header.dtype]) throw new GpuUnavailable(`voxels of type ${header.dtype} are not rendered here`);
    if (bytes.byteLength !== nx * ny * nz * ITEMSIZE[header.dtype]) throw new Error(`volume ${header.volume}: ${bytes.byteLength} bytes for shape ${header.shape}`);
    const padded = Math.ceil(bytes.byteLength / 4) * 4;
    this.checkSize(padded, "volume");
    const u = GPUBufferUsage;
    const voxels = this.buffer("voxels", padded, u.STORAGE | u.COPY_DST);
    this.device.queue.writeBuffer(voxels, 0, bytes, 0, bytes.byteLength & ~3);
    if (bytes.byteLength & 3) {  // the tail, padded to a word
      const tail = new Uint8Array(4);
      tail.set(new Uint8Array(bytes, bytes.byteLength & ~3));
      this.device.queue.writeBuffer(voxels, bytes.byteLength & ~3, tail);
    }
    const t1 = performance.now();
    const octree = octreeRanges(header.shape, new TYPED[header.dtype](bytes), header.dtype, leaf);
    this.volume = { header, octree };
    this.flagsKey = null;
    return { upload: t1 - t0, octree: performance.now() - t1 };
  }

  // Renders the light field of the current volume. `s`: {url, method, info (the server's
  // render info), orbit, tf {preset, range, points, edited}, base (the preset's table),
  // views, viewSize, layout, only, preview}. `only` (a view's index, or null) renders that
  // view alone (the dispatch's view0; the other views keep what they held): what the page
  // shows while the user drags. `preview` (with `only`): that view alone in a buffer of its
  // own, at `viewSize` (a reduced one), the full light field's buffer untouched. Returns
  // {pixels (RGBA8), part [x, y, w, h] of the atlas they cover, atlas [width, height],
  // only, timings}.
  async render(s) {
    if (!this.volume) throw new Error("no volume to render");
    const t0 = performance.now();
    const device = this.device, u = GPUBufferUsage;
    const h = this.volume.header, [W, H] = s.viewSize, [nu, nv] = s.views, views = nu * nv;
    if (views > MAX_VIEWS) throw new GpuUnavailable(`${views} views exceed the dispatch's ${MAX_VIEWS}`);
    const preview = s.preview && s.only != null;
    const imageBytes = (preview ? 1 : views) * W * H * 16, slot = W * H * 16;
    this.checkSize(imageBytes, "light field");
    let only = s.only;
    if (only != null && !preview && ((only * slot) % this.limits.minStorageBufferOffsetAlignment
      || !this.buffers.image || this.buffers.image.size !== imageBytes)) only = null;  // not bindable alone: all views
    const shading = s.info.march.shading ? "shaded" : "plain";
    const pipe = await this.pipeline(s.url(h.dtype, shading), h.dtype, shading, s.method);
    const packPipe = await this.packPipeline();

    // The launch record, from the page's rig and TF (no server round trip).
    const table = tfTable(s.base, s.tf.points, s.tf.edited);
    const tf = { n: table.length / 4, range: s.tf.range };
    const cam = cameraParams(orbitCamera(s.info.rig, s.orbit, s.views, s.viewSize), h);
    const march = marchParams(h.spacing, s.info.march);
    const params = fillRecord(s.info.records.LaunchParams, launchValues(cam, h, tf, march));
    device.queue.writeBuffer(this.P, 0, params);
    const tfBuf = this.buffer("tf", table.byteLength, u.STORAGE | u.COPY_DST);
    device.queue.writeBuffer(tfBuf, 0, table);
    const image = this.buffer(preview ? "preview" : "image", imageBytes, u.STORAGE | u.COPY_SRC);
    device.queue.writeBuffer(this.counters, 0, new Uint32Array(256));
    const binds = {
      0: this.P, 1: tfBuf, 2: this.buffers.voxels, 4: this.counters,
      3: only == null || preview ? image : { buffer: image, offset: only * slot, size: slot },
    };
    const wave = new ArrayBuffer(Math.max(this.wave.size, 16));
    new DataView(wave).setUint32(this.wave.offset.view0, only == null ? 0 : only, true);
    device.queue.writeBuffer(this.W, 0, wave);
    let tOctree = 0;
    if (s.method === "octree") {
      const t = performance.now();
      const o = this.volume.octree;
      const key = `${s.tf.preset}|${s.tf.range}|${s.tf.edited ? JSON.stringify(s.tf.points) : ""}`;
      const flags = this.buffer("flags", o.lo.length, u.STORAGE | u.COPY_DST);
      if (key !== this.flagsKey) {
        const f = classify(o, table, tf.range);
        device.queue.writeBuffer(flags, 0, f.buffer, 0, Math.ceil(f.length / 4) * 4);
        this.flagsKey = key;
        this.emptyNodes = f.reduce((a, b) => a + b, 0);
      }
      const dims = new Array(72).fill(0), offset = new Array(24).fill(0);
      o.dims.forEach((d, l) => { dims[3 * l] = d[0]; dims[3 * l + 1] = d[1]; dims[3 * l + 2] = d[2]; offset[l] = o.offset[l]; });
      device.queue.writeBuffer(this.O, 0, fillRecord(s.info.records.OctreeParams, { empty: 0, leaf: o.leaf, levels: o.levels, dims, offset }));
      binds[5] = flags; binds[6] = this.O;
      tOctree = performance.now() - t;
    }
    const L = s.layout, quilt = L.order === "quilt";
    const aw = L.cols * W, ah = L.rows * H;
    let part = [0, 0, aw, ah];  // the whole atlas, or the tile of the one view rendered
    if (only != null) {
      part = quilt ? [(only % L.cols) * W, (L.rows - 1 - Math.floor(only / L.cols)) * H, W, H]
        : [(only % nu) * W, Math.floor(only / nu) * H, W, H];
    }
    // The pack reads the image as an atlas: a preview's one view is an atlas of one tile.
    const packed = preview ? [W, H, 1, 1, 1, 1, 0, W, H, 0, 0, W, H]
      : [W, H, nu, views, L.cols, L.rows, quilt ? 1 : 0, aw, ah, ...part];
    device.queue.writeBuffer(this.A, 0, new Uint32Array(packed));
    const partBytes = part[2] * part[3] * 4;
    const atlas = this.buffer(only == null ? "atlas" : "tile", partBytes, u.STORAGE | u.COPY_SRC);
    const readback = this.buffer(only == null ? "readback" : "tileback", partBytes, u.MAP_READ | u.COPY_DST);

    device.pushErrorScope("validation");
    device.pushErrorScope("out-of-memory");
    const enc = device.createCommandEncoder();
    const pass = enc.beginComputePass(this.timestamps ? { timestampWrites: { querySet: this.querySet, beginningOfPassWriteIndex: 0, endOfPassWriteIndex: 1 } } : {});
    pass.setPipeline(pipe);
    pass.setBindGroup(0, bindGroup(device, pipe, binds));
    pass.setBindGroup(1, bindGroup(device, pipe, { 0: this.W }, 1));
    pass.dispatchWorkgroups(Math.ceil(W / 8), Math.ceil(H / 8), only == null ? views : 1);
    pass.end();
    const p2 = enc.beginComputePass();
    p2.setPipeline(packPipe);
    p2.setBindGroup(0, bindGroup(device, packPipe, { 0: this.A, 1: image, 2: atlas }));
    p2.dispatchWorkgroups(Math.ceil(part[2] / 8), Math.ceil(part[3] / 8), 1);
    p2.end();
    enc.copyBufferToBuffer(atlas, 0, readback, 0, partBytes);
    if (this.timestamps) {
      enc.resolveQuerySet(this.querySet, 0, 2, this.resolve, 0);
      enc.copyBufferToBuffer(this.resolve, 0, this.stamps, 0, 16);
    }
    const t1 = performance.now();
    device.queue.submit([enc.finish()]);
    const oom = await device.popErrorScope();
    const invalid = await device.popErrorScope();
    if (oom) throw new GpuUnavailable(`out of GPU memory: ${oom.message}`);
    if (invalid) throw new GpuUnavailable(`WebGPU refused the render: ${invalid.message}`);
    await readback.mapAsync(GPUMapMode.READ);
    const t2 = performance.now();
    const pixels = new Uint8ClampedArray(readback.getMappedRange(0, partBytes).slice(0));
    readback.unmap();
    let gpuMs = null;
    if (this.timestamps) {
      await this.stamps.mapAsync(GPUMapMode.READ);
      const [a, b] = new BigUint64Array(this.stamps.getMappedRange());
      gpuMs = Number(b - a) / 1e6;
      this.stamps.unmap();
    }
    return {
      pixels, part, atlas: [aw, ah], only,
      timings: { prepare: t1 - t0, octree: tOctree, render: t2 - t1, gpu: gpuMs },
    };
  }

  // The float RGBA light field of the last render, (views, H, W, 4), as base64 (tests).
  async readLightField() {
    const image = this.buffers.image;
    if (!image) return null;
    const u = GPUBufferUsage;
    const copy = this.device.createBuffer({ size: image.size, usage: u.MAP_READ | u.COPY_DST });
    const enc = this.device.createCommandEncoder();
    enc.copyBufferToBuffer(image, 0, copy, 0, image.size);
    this.device.queue.submit([enc.finish()]);
    await copy.mapAsync(GPUMapMode.READ);
    const bytes = new Uint8Array(copy.getMappedRange().slice(0));
    copy.destroy();
    let text = "";
    for (let i = 0; i < bytes.length; i += 0x8000) text += String.fromCharCode.apply(null, bytes.subarray(i, i + 0x8000));
    return btoa(text);
  }
}

function bindGroup(device, pipe, buffers, group = 0) {
  return device.createBindGroup({
    layout: pipe.getBindGroupLayout(group),
    entries: Object.entries(buffers).map(([b, r]) => ({ binding: Number(b), resource: r instanceof GPUBuffer ? { buffer: r } : r })),
  });
}

// --- the octree's value ranges (the core's build_octree) and its TF classification -------
let HALF = null;
function halfTable() {  // device.h's half_to_float for every 16-bit pattern
  if (HALF) return HALF;
  HALF = new Float32Array(65536);
  const dv = new DataView(new ArrayBuffer(4));
  for (let hbits = 0; hbits < 65536; hbits++) {
    const sign = (hbits & 0x8000) << 16, e = (hbits >> 10) & 0x1f;
    let mant = hbits & 0x3ff, bits;
    if (e === 0) {
      if (mant === 0) bits = sign;
      else {
        let n = -1;
        do { n += 1; mant <<= 1; } while ((mant & 0x400) === 0);
        bits = sign | ((112 - n) << 23) | ((mant & 0x3ff) << 13);
      }
    } else if (e === 31) bits = sign | 0x7f800000 | (mant << 13);
    else bits = sign | ((e + 112) << 23) | (mant << 13);
    dv.setUint32(0, bits >>> 0);
    HALF[hbits] = dv.getFloat32(0);
  }
  return HALF;
}

// Regions of `size` cells along an axis of n voxels: region c covers voxels
// [c size, (c + 1) size], the last one up to n - 1 (make_brick_grid, brick_voxels).
function regions(n, size) {
  const count = Math.max(1, Math.ceil((n - 1) / size));
  const lo = [], hi = [];
  for (let c = 0; c < count; c++) { lo.push(c * size); hi.push(c === count - 1 ? n - 1 : (c + 1) * size); }
  return { count, lo, hi };
}

// Every node's finite value range, leaves first then level after level (build_octree);
// min and max are separable, so three passes along x, y, z.
export function octreeRanges(shape, data, dtype, leaf) {
  const [nz, ny, nx] = shape;
  const half = dtype === "float16" ? halfTable() : null;
  const float = dtype === "float32" || dtype === "float16";
  const rx = regions(nx, leaf), ry = regions(ny, leaf), rz = regions(nz, leaf);
  const bx = rx.count, by = ry.count, bz = rz.count;
  // x: per voxel row, per leaf column
  const rowLo = new Float32Array(nz * ny * bx), rowHi = new Float32Array(nz * ny * bx);
  for (let row = 0; row < nz * ny; row++) {
    const base = row * nx;
    for (let c = 0; c < bx; c++) {
      let lo = Infinity, hi = -Infinity;
      for (let i = rx.lo[c]; i <= rx.hi[c]; i++) {
        const v = half ? half[data[base + i]] : data[base + i];
        if (float && v - v !== 0) continue;  // NaN and +-Inf are left out
        if (v < lo) lo = v;
        if (v > hi) hi = v;
      }
      rowLo[row * bx + c] = lo; rowHi[row * bx + c] = hi;
    }
  }
  // y
  const plLo = new Float32Array(nz * by * bx), plHi = new Float32Array(nz * by * bx);
  for (let k = 0; k < nz; k++)
    for (let c = 0; c < by; c++)
      for (let a = 0; a < bx; a++) {
        let lo = Infinity, hi = -Infinity;
        for (let j = ry.lo[c]; j <= ry.hi[c]; j++) {
          const at = (k * ny + j) * bx + a;
          if (rowLo[at] < lo) lo = rowLo[at];
          if (rowHi[at] > hi) hi = rowHi[at];
        }
        plLo[(k * by + c) * bx + a] = lo; plHi[(k * by + c) * bx + a] = hi;
      }
  // z, then the levels above the leaves
  const dims = [[bx, by, bz]], offset = [0];
  let total = bx * by * bz, d = [bx, by, bz];
  while (!(d[0] === 1 && d[1] === 1 && d[2] === 1)) {
    d = d.map((v) => (v + 1) >> 1);
    offset.push(total);
    dims.push(d);
    total += d[0] * d[1] * d[2];
  }
  const LO = new Float32Array(total), HI = new Float32Array(total);
  for (let c = 0; c < bz; c++)
    for (let b = 0; b < by; b++)
      for (let a = 0; a < bx; a++) {
        let lo = Infinity, hi = -Infinity;
        for (let k = rz.lo[c]; k <= rz.hi[c]; k++) {
          const at = (k * by + b) * bx + a;
          if (plLo[at] < lo) lo = plLo[at];
          if (plHi[at] > hi) hi = plHi[at];
        }
        LO[(c * by + b) * bx + a] = lo; HI[(c * by + b) * bx + a] = hi;
      }
  for (let l = 1; l < dims.length; l++) {
    const cd = dims[l - 1], pd = dims[l];
    for (let z = 0; z < pd[2]; z++)
      for (let y = 0; y < pd[1]; y++)
        for (let x = 0; x < pd[0]; x++) {
          let lo = Infinity, hi = -Infinity;
          for (let c = 0; c < 8; c++) {
            const cx = 2 * x + (c & 1), cy = 2 * y + ((c >> 1) & 1), cz = 2 * z + (c >> 2);
            if (cx >= cd[0] || cy >= cd[1] || cz >= cd[2]) continue;
            const at = offset[l - 1] + (cz * cd[1] + cy) * cd[0] + cx;
            if (LO[at] < lo) lo = LO[at];
            if (HI[at] > hi) hi = HI[at];
          }
          LO[offset[l] + (z * pd[1] + y) * pd[0] + x] = lo;
          HI[offset[l] + (z * pd[1] + y) * pd[0] + x] = hi;
        }
  }
  return { leaf, levels: dims.length, dims, offset, lo: LO, hi: HI };
}

// Empty flags (1: every value of the node maps to opacity 0), the core's tf_range_empty in
// float32: one table entry of slack either way.
export function classify(octree, table, range) {
  const f = Math.fround, n = table.length / 4;
  const tlo = f(range[0]), inv = f(1.0 / (range[1] - range[0]));
  const clamp = (v) => (v > 0 ? (v < 1 ? v : 1) : 0);
  const flags = new Uint8Array(Math.ceil(octree.lo.length / 4) * 4);
  for (let i = 0; i < octree.lo.length; i++) {
    const lo = octree.lo[i], hi = octree.hi[i];
    if (!(lo <= hi)) { flags[i] = 1; continue; }
    const u0 = clamp(f(f(lo - tlo) * inv)), u1 = clamp(f(f(hi - tlo) * inv));
    const i0 = Math.max(Math.floor(f(u0 * (n - 1))) - 1, 0);
    const i1 = Math.min(Math.floor(f(u1 * (n - 1))) + 2, n - 1);
    let empty = 1;
    for (let k = i0; k <= i1; k++) if (table[4 * k + 3] > 0) { empty = 0; break; }
    flags[i] = empty;
  }
  return flags;
}
