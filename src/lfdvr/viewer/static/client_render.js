// Client rendering: which side draws this page's light field, and the page's side of it.
// The server's info message says the mode ("server", "client", "auto"); in client and
// auto modes the page opens WebGPU, tells the server {"type": "render", "side": ...}, and
// then receives each step's volume once (b"LFVV" messages, lfdvr/viewer/volume_wire.py),
// acknowledges it once it is on the GPU (at most 2 unacknowledged, as frames: the next
// one arrives while this one renders, and a slow render never looks like a stalled
// page), renders it and draws the atlas.
// Orbit, zoom, view cone and TF edits re-render here at once; they still go to the server,
// which keeps the other pages in step. Any failure falls back to server frames, its reason
// in the overlay.
import { GpuUnavailable, openGpu } from "./gpu_render.js";

const MAGIC = "LFVV";
const HOLD_MS = 800;  // a local edit wins over the server's echo of older values this long
const REFINE_MS = 300;  // while the user drags only the view shown is drawn; all of them after this
const PREVIEW_SCALE = 0.25;  // of the view size: a page's first preview, before its device is timed
const PREVIEW_MS = 50;  // what a preview's render may take: its size follows the device's speed
const PREVIEW_MIN = 0.125;  // the smallest preview, of the view size
const SLOW_MS = 150;  // an edit is drawn in the view shown first where every view takes longer

export function isVolumeMessage(buf) {
  const b = new Uint8Array(buf, 0, 4);
  return String.fromCharCode(...b) === MAGIC;
}

function decodeFloats(b64) {
  const s = atob(b64), bytes = new Uint8Array(s.length);
  for (let i = 0; i < s.length; i++) bytes[i] = s.charCodeAt(i);
  return new Float32Array(bytes.buffer);
}

async function inflate(bytes) {
  const stream = new Blob([bytes]).stream().pipeThrough(new DecompressionStream("deflate"));
  return new Response(stream).arrayBuffer();
}

function unshuffle(planes, itemsize) {
  if (itemsize === 1) return planes;
  const src = new Uint8Array(planes), n = src.length / itemsize, out = new Uint8Array(src.length);
  for (let k = 0; k < itemsize; k++) {
    const plane = src.subarray(k * n, (k + 1) * n);
    for (let i = 0, o = k; i < n; i++, o += itemsize) out[o] = plane[i];
  }
  return out.buffer;
}

// What of the camera or TF state the picture depends on (the editor's points only when
// they replace the preset's opacity).
function drawnBy(part, v) {
  if (part === "camera") return JSON.stringify([v.azimuth, v.elevation, v.zoom, v.cone]);
  return JSON.stringify([v.preset, v.range, !!v.edited, v.edited ? v.points : null]);
}

const ITEMSIZE = { float32: 4, uint8: 1, uint16: 2, int8: 1, int16: 2, float16: 2 };

export class ClientRender {
  // S: the page's shared state (window.lfv); hooks: {send, draw, overlay, step, histogram,
  // token, serverState}
  constructor(S, hooks) {
    this.S = S;
    this.hooks = hooks;
    this.gpu = null;
    this.local = null;        // {camera, tf}: what the page renders
    this.touched = { camera: -1e9, tf: -1e9 };
    this.pending = [];        // volume messages received, not yet rendered
    this.busy = false;
    this.want = null;         // the render owed: "full", "view" (the view shown only), "preview" (it, reduced) or null
    this.then = [];           // the renders owed after this one: finer ones of the same edit
    this.fullMs = 0;          // the last whole light field's time
    this.previewScale = PREVIEW_SCALE;  // of the view size: the next preview's
    this.refine = null;
    this.drawnAt = [];
    Object.assign(S, {
      side: "server", sideReason: "", adapter: null, renders: 0, volumes: 0, volumeBytes: null,
      rawBytes: null, renderTimings: null, editToPixelsMs: null, editToFullMs: null, lastRender: null,
    });
    S.readLightField = () => (this.gpu ? this.gpu.readLightField() : Promise.resolve(null));
    S.client = this;  // (tests and the benchmark)
  }

  get active() { return this.S.side === "client"; }

  // The info message: starts WebGPU where the server's mode allows it.
  async start(info) {
    const r = info.render || { mode: "server" };
    this.info = r;
    this.views = info.views; this.viewSize = info.view_size; this.layout = info.layout;
    if (r.mode === "server") { this.S.sideReason = "the viewer runs with render='server'"; return; }
    this.S.side = "probing";
    this.base = Object.fromEntries(Object.entries(r.tf_tables).map(([k, v]) => [k, decodeFloats(v)]));
    this.local = { camera: { ...info.camera }, tf: { ...info.tf } };
    try {
      this.gpu = await openGpu();
      this.S.adapter = `${this.gpu.adapter.name}${this.gpu.adapter.software ? " (software)" : ""}`;
      if (this.gpu.adapter.software && r.mode === "auto") {
        throw new GpuUnavailable(`only a software WebGPU adapter (${this.gpu.adapter.name}); render='client' takes it`);
      }
      this.gpu.onLost = (why) => this.fallback(`the WebGPU device was lost: ${why}`);
      const shading = r.march.shading ? "shaded" : "plain";
      await this.gpu.pipeline(this.url("float32", shading), "float32", shading, r.method);  // compiles here, or falls back
    } catch (err) {
      this.fallback(err instanceof GpuUnavailable ? err.message : `WebGPU failed: ${err.message}`);
      return;
    }
    this.S.side = "client";
    this.S.sideReason = "";
    this.hooks.send({ type: "render", side: "client", adapter: this.S.adapter.slice(0, 300) });
    this.hooks.overlay();
  }

  url(dtype, shading) {
    const token = this.hooks.token;
    return this.info.kernels.replace("{dtype}", dtype).replace("{shading}", shading) +
      (token ? `?token=${encodeURIComponent(token)}` : "");
  }

  fallback(reason) {
    const wasClient = this.S.side === "client" || this.S.side === "probing";
    this.S.side = "server";
    this.S.sideReason = reason;
    this.pending = [];
    if (this.gpu) { try { this.gpu.destroy(); } catch (_) { /* already gone */ } this.gpu = null; }
    if (wasClient) this.hooks.send({ type: "render", side: "server", reason: reason.slice(0, 300) });
    this.hooks.overlay();
  }

  // --- volumes ---------------------------------------------------------------------
  onVolume(buf) {
    const n = new DataView(buf).getUint32(4, true);
    const header = JSON.parse(new TextDecoder().decode(new Uint8Array(buf, 8, n)));
    if (!this.active) return;  // sent before the page fell back: not awaited any more
    this.S.volumes += 1;
    this.S.volumeBytes = buf.byteLength;
    this.S.rawBytes = header.bytes;
    this.pending.push({ header, payload: new Uint8Array(buf, 8 + n) });
    if (!this.want) this.want = this.refine ? "preview" : "full";
    this.pump();
  }

  // Local camera or TF changes (from the page's own controls).
  setCamera(camera, interacting = false) {
    if (!this.local) return;
    this.local.camera = { ...camera };
    this.touched.camera = this.editAt = performance.now();
    this.changed(interacting);
  }
  setTF(tf, interacting = false) {
    if (!this.local) return;
    const own = this.info.tf_ranges && this.info.tf_ranges[tf.preset];
    if (tf.preset && tf.preset !== this.local.tf.preset && own) tf = { ...tf, range: own };  // as the server
    this.local.tf = { ...this.local.tf, ...tf };
    this.touched.tf = this.editAt = performance.now();
    this.changed(interacting);
  }

  // A server state message: taken where the page has not just edited that part itself
  // (the server may still echo older values); held back until then otherwise, so that what
  // the server decided (another page's edit, a preset's own range, a refusal) wins in the end.
  syncState(st, holding) {
    if (!this.local) return;
    const now = performance.now();
    let changed = false, later = false;
    for (const part of ["camera", "tf"]) {
      if (drawnBy(part, st[part]) === drawnBy(part, this.local[part])) { this.local[part] = { ...st[part] }; continue; }
      if (holding[part] || now - this.touched[part] < HOLD_MS) { later = true; continue; }
      this.local[part] = { ...st[part] };
      changed = true;
    }
    clearTimeout(this.resync);
    if (later) this.resync = setTimeout(() => this.syncState(this.hooks.serverState(), this.hooks.holding()), HOLD_MS);
    if (changed) this.changed(false);
  }

  // While the user drags (in the one-view display), only the view shown is drawn, at
  // PREVIEW_SCALE of its size as the server does; the whole light field once the input has
  // paused for REFINE_MS. Where the whole light field takes longer than SLOW_MS, any other
  // edit too draws the view shown first (reduced, then at full size), then every view.
  changed(interacting) {
    if (!this.active || !this.gpu || !this.gpu.volume) return;
    const oneView = this.S.mode === "view" && this.views[0] * this.views[1] > 1;
    clearTimeout(this.refine);
    this.refine = null;
    this.then = [];
    if (oneView && interacting) {
      this.want = "preview";
      this.refine = setTimeout(() => { this.refine = null; this.want = "full"; this.pump(); }, REFINE_MS);
    } else if (oneView && this.fullMs > SLOW_MS) {
      this.want = "preview";
      this.then = ["view", "full"];
    } else this.want = "full";
    this.pump();
  }

  // Dynamic resolution while the user drags: the next preview's size is the one whose
  // render would take PREVIEW_MS at this one's cost per pixel (a fast GPU previews at full
  // size, a software one smaller), so that a drag is drawn at the pace of the input.
  fitPreview(renderMs, [w, h]) {
    if (!(renderMs > 0)) return;
    const [W, H] = this.viewSize;
    const fit = Math.sqrt((PREVIEW_MS / renderMs) * (w * h) / (W * H));
    this.previewScale = Math.min(1, Math.max(PREVIEW_MIN, 0.5 * this.previewScale + 0.5 * fit));
  }

  // One thing at a time: the newest volume (older ones acknowledged unrendered), else a
  // re-render when the rig or TF changed meanwhile.
  async pump() {
    if (this.busy) return;
    this.busy = true;
    try {
      while (this.active && (this.pending.length || this.want)) {
        let volume = null;
        if (this.pending.length) {
          const skipped = this.pending.splice(0, this.pending.length - 1);
          for (const v of skipped) this.hooks.send({ type: "ack", frame: v.header.volume });
          this.S.clientDropped += skipped.length;
          volume = this.pending.shift();
        }
        const mode = this.want || "full";
        this.want = null;
        await this.renderOnce(volume, mode);
        if (!this.want && this.then.length) this.want = this.then.shift();
      }
    } catch (err) {
      this.fallback(err instanceof GpuUnavailable ? err.message : `the page's render failed: ${err.message}`);
    } finally {
      this.busy = false;
    }
  }

  async renderOnce(volume, mode) {
    const S = this.S, t0 = performance.now();
    let load = null;
    if (volume) {
      const h = volume.header;
      let bytes = h.codec === "deflate" ? await inflate(volume.payload) : volume.payload.slice().buffer;
      if (h.shuffle) bytes = unshuffle(bytes, ITEMSIZE[h.dtype]);
      const t1 = performance.now();
      load = { decode: t1 - t0, ...this.gpu.setVolume(h, bytes, this.info.octree_leaf) };
      this.hooks.send({ type: "ack", frame: h.volume });  // on the GPU: its bytes are freed
    }
    const h = this.gpu.volume.header, L = this.local;
    const edit = this.editAt;
    const preview = mode === "preview";
    const viewSize = preview
      ? this.viewSize.map((n) => Math.max(8, Math.round(n * this.previewScale))) : this.viewSize;
    const only = mode === "full" ? null : S.view[1] * this.views[0] + S.view[0];
    const out = await this.gpu.render({
      url: (dtype, shading) => this.url(dtype, shading), method: this.info.method, info: this.info,
      orbit: L.camera, tf: L.tf, base: this.base[L.tf.preset] || this.base.fire,
      views: this.views, viewSize, layout: this.layout, only, preview,
    });
    if (preview) this.fitPreview(out.timings.render, viewSize);
    const [aw, ah] = out.atlas, [px, py, pw, ph] = out.part;
    // A preview goes to an atlas of its own size, in the tile of the view shown.
    const key = preview ? "previewCanvas" : "canvas";
    if (!this[key] || this[key].width !== aw || this[key].height !== ah) {
      this[key] = new OffscreenCanvas(aw, ah);
      this[key + "Ctx"] = this[key].getContext("2d");
    }
    this[key + "Ctx"].putImageData(new ImageData(out.pixels, pw, ph), px, py);
    if (S.atlas && S.atlas !== this.canvas && S.atlas !== this.previewCanvas && S.atlas.close) S.atlas.close();
    S.atlas = this[key];  // the page's atlas: drawn from as a server frame's would be
    S.header = {
      frame: h.volume, step: h.step, steps: h.steps, first: h.first, time: h.time, stamp: h.stamp,
      done: h.done, views: this.views, view_size: viewSize, layout: this.layout, full: !preview,
      playing: h.playing, dropped: h.dropped || 0, histogram: h.histogram, timings: {}, quality: null,
    };
    this.hooks.draw();
    S.renders += 1;
    S.renderTimings = { ...(S.renderTimings || {}), ...(load || {}), ...out.timings, total: performance.now() - t0 };
    // From the newest edit to its first pixels, and to the whole light field.
    if (edit != null && edit === this.editAt) {
      const ms = performance.now() - edit;
      if (edit !== this.shownEdit) { S.editToPixelsMs = ms; this.shownEdit = edit; }
      if (out.only == null) { S.editToFullMs = ms; this.editAt = null; }
    }
    S.lastRender = { only: out.only, at: performance.now(), viewSize };
    if (out.only == null) this.fullMs = performance.now() - t0;
    this.drawnAt.push(performance.now());
    if (this.drawnAt.length > 30) this.drawnAt.shift();
    if (volume) {
      S.fromSource.push(performance.timeOrigin + performance.now() - 1000 * h.stamp);  // step left the source
      if (S.fromSource.length > 1000) S.fromSource.shift();
      this.hooks.histogram(h.histogram);
      this.hooks.step(S.header);
    }
    this.hooks.overlay();
  }

  rate() {
    const d = this.drawnAt;
    return d.length > 1 ? (1000 * (d.length - 1)) / (d[d.length - 1] - d[0]) : 0;
  }

  // The overlay's lines in client mode.
  overlayText() {
    const S = this.S, t = S.renderTimings || {}, f = (x) => (x == null ? "-" : x.toFixed(1));
    const mb = (n) => (n == null ? "-" : `${(n / 2 ** 20).toFixed(2)} MiB`);
    return `page renders (WebGPU ${this.info.method}): ${S.adapter}\n` +
      `${this.rate().toFixed(1)} light fields/s   render ${f(t.render)} ms   GPU ${t.gpu == null ? "n/a" : `${f(t.gpu)} ms`}   ` +
      `edit to pixels ${f(S.editToPixelsMs)} ms (all views ${f(S.editToFullMs)})\n` +
      `step on the wire ${mb(S.volumeBytes)} (voxels ${mb(S.rawBytes)})   decode ${f(t.decode)}  upload ${f(t.upload)}  ` +
      `octree ${f(t.octree)} ms   dropped ${S.clientDropped} volumes\n` +
      `view ${S.view[0]},${S.view[1]}  switch ${f(S.switchMs)} ms  ${this.viewSize[0]}x${this.viewSize[1]}`;
  }
}
