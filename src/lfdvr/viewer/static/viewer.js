// The lfdvr viewer page: receives light-field frames (one JPEG atlas of all views),
// shows one view chosen by the pointer (no round trip), steers playback, camera and TF.
import { Lenticular, defaultOptions, parseCalibration } from "./lenticular.js";
import { TFEditor } from "./tfeditor.js";
import { ClientRender, isVolumeMessage } from "./client_render.js";

const $ = (id) => document.getElementById(id);
const view = $("view"), ctx = view.getContext("2d");

// Shared with tests and the benchmark (window.lfv).
const S = window.lfv = {
  info: null, header: null, atlas: null, state: null,
  view: [0, 0], mode: "view", frames: 0, drawn: [], latencies: [], clientDropped: 0, stats: {},
  switchMs: null, lastError: null, calibration: null, lenticular: null, lkgOptions: {}, fromSource: [],
  frameBytes: null,
};

// --- connection -------------------------------------------------------------------
const token = new URLSearchParams(location.search).get("token");
const wsUrl = `${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws` +
  (token ? `?token=${encodeURIComponent(token)}` : "");
const ws = new WebSocket(wsUrl);
ws.binaryType = "arraybuffer";
const send = (msg) => { if (ws.readyState === WebSocket.OPEN) ws.send(JSON.stringify(msg)); };
S.send = send;
ws.onclose = () => { $("overlay").textContent = "disconnected"; };
ws.onmessage = (e) => (typeof e.data === "string" ? onText(JSON.parse(e.data))
  : isVolumeMessage(e.data) ? client.onVolume(e.data) : onFrame(e.data));

// The page's own WebGPU render (client_render.js), where the server's mode allows it.
const client = new ClientRender(S, {
  send, token, draw: () => draw(), overlay: () => showOverlay(), step: (h) => showStep(h),
  histogram: (h) => tfEditor.setHistogram(h), serverState: () => S.state,
  holding: () => ({ camera: !!dragging, tf: tfEditor.dragging !== null }),
});

function onText(msg) {
  if (msg.type === "info") { S.info = msg; onInfo(msg); onState(msg); client.start(msg); }
  else if (msg.type === "state") onState(msg);
  else if (msg.type === "stats") S.stats = msg;
  else if (msg.type === "cast") { $("caststatus").textContent = msg.message; $("cast").disabled = false; }
  else if (msg.type === "error") {
    S.lastError = msg; $("error").textContent = msg.message;
    if (msg.request === "cast") { $("caststatus").textContent = ""; $("cast").disabled = false; }
  }
}

let decoding = Promise.resolve();
function onFrame(buf) {
  if (client.active) return;  // sent before the server knew this page renders: not awaited
  const n = new DataView(buf).getUint32(4, true);
  const header = JSON.parse(new TextDecoder().decode(new Uint8Array(buf, 8, n)));
  const blob = new Blob([new Uint8Array(buf, 8 + n)], { type: "image/jpeg" });
  // Decode in order; acknowledge once the frame is on screen (that is what bounds the flow).
  decoding = decoding.then(async () => {
    const atlas = await createImageBitmap(blob);
    if (S.header && header.frame > S.header.frame + 1) S.clientDropped += header.frame - S.header.frame - 1;
    if (S.atlas && S.atlas.close) S.atlas.close();  // (the page's own render draws from a canvas)
    S.atlas = atlas;
    S.header = header;
    draw();
    S.frames += 1;
    S.drawn.push(performance.now());
    if (S.drawn.length > 30) S.drawn.shift();
    // Render done on the server to drawn here (one clock on loopback).
    S.latencies.push(performance.timeOrigin + performance.now() - 1000 * header.done);
    S.fromSource.push(performance.timeOrigin + performance.now() - 1000 * header.stamp);  // step left the source
    if (S.fromSource.length > 1000) S.fromSource.shift();
    S.frameBytes = buf.byteLength;
    if (S.latencies.length > 1000) S.latencies.shift();
    send({ type: "ack", frame: header.frame });
    tfEditor.setHistogram(header.histogram);
    showStep(header);
    showOverlay();
  }).catch((err) => { $("error").textContent = `frame ${header.frame}: ${err}`; });
}

// --- drawing ------------------------------------------------------------------------
function tileRect(i, j) {
  const h = S.header, [W, H] = h.view_size, L = h.layout;
  if (L.order === "quilt") return [(i % L.cols) * W, (L.rows - 1 - Math.floor(i / L.cols)) * H, W, H];
  return [i * W, j * H, W, H];
}

function draw() {
  if (!S.atlas) return;
  if (S.mode === "lkg") return drawLenticular();
  const [fw, fh] = S.info.view_size, L = S.header.layout;
  if (S.mode === "quilt") {
    resize(view, fw * L.cols, fh * L.rows);
    ctx.drawImage(S.atlas, 0, 0, view.width, view.height);
  } else {
    resize(view, fw, fh);
    ctx.drawImage(S.atlas, ...tileRect(...S.view), 0, 0, fw, fh);
  }
}

function resize(canvas, w, h) {
  if (canvas.width !== w || canvas.height !== h) { canvas.width = w; canvas.height = h; }
}

function drawLenticular() {
  const canvas = $("lkg");
  if (!S.calibration) { $("error").textContent = "Looking Glass mode needs a calibration (visual.json)"; return; }
  if (!S.lenticular) S.lenticular = new Lenticular(canvas);
  resize(canvas, S.calibration.screenW, S.calibration.screenH);
  const L = S.header.layout;
  S.lenticular.setCalibration(S.calibration, S.lkgOptions);
  S.lenticular.setQuilt(S.atlas, L.cols, L.rows, S.header.views[0] * S.header.views[1]);
  S.lenticular.draw();
}

function setView(i, j, eventTime) {
  const [nu, nv] = S.info.views;
  i = Math.max(0, Math.min(nu - 1, i));
  j = Math.max(0, Math.min(nv - 1, j));
  if (i === S.view[0] && j === S.view[1]) return;
  S.view = [i, j];
  draw();
  S.switchMs = performance.now() - (eventTime ?? performance.now());
  $("viewlabel").textContent = `view ${i}, ${j} of ${nu} x ${nv}`;
  showOverlay();
}

// --- overlay and labels -------------------------------------------------------------
function showOverlay() {
  if (client.active) { $("overlay").textContent = client.overlayText(); return; }
  const why = S.sideReason ? `server renders: ${S.sideReason}\n` : "";
  const h = S.header; if (!h) { if (why) $("overlay").textContent = why; return; }
  const d = S.drawn, rate = d.length > 1 ? (1000 * (d.length - 1)) / (d[d.length - 1] - d[0]) : 0;
  const t = h.timings, f = (x) => (x == null ? "-" : x.toFixed(1));
  $("overlay").textContent = why +
    `${rate.toFixed(1)} light fields/s   latency ${f(S.stats.latency_ms)} ms   ` +
    `dropped ${h.dropped} steps + ${S.clientDropped} frames\n` +
    `ingest ${f(t.ingest)}  prepare ${f(t.prepare)}  render ${f(t.render)}  ` +
    `encode ${f(t.encode)}  send ${f(S.stats.send_ms)} ms\n` +
    `view ${S.view[0]},${S.view[1]}  switch ${f(S.switchMs)} ms  ` +
    `${h.view_size[0]}x${h.view_size[1]} q${h.quality}${h.full ? "" : " (reduced)"}`;
}

function showStep(h) {
  $("steplabel").textContent = `step ${h.step} / ${h.steps - 1}   t = ${h.time.toFixed(3)}   ` +
    new Date(h.stamp * 1000).toLocaleTimeString();
  const scrub = $("scrub");
  scrub.min = h.first; scrub.max = Math.max(h.steps - 1, h.first);
  if (!scrubbing) scrub.value = h.step;
}

function onInfo(info) {
  $("preset").replaceChildren(...info.presets.map((p) => new Option(p, p)));
  if (info.calibration) setCalibration(info.calibration);
  $("cast").hidden = info.layout.order !== "quilt";  // Bridge shows quilts
  S.view = [Math.floor(info.views[0] / 2), Math.floor(info.views[1] / 2)];
}

function onState(st) {
  if (dragging && S.state) st.camera = S.state.camera;  // the drag goes on from the page's own
  S.state = st;
  client.syncState(st, { camera: !!dragging, tf: tfEditor.dragging !== null });  // (the page's render)
  $("play").textContent = st.playing ? "pause" : "play";
  for (const k of ["azimuth", "elevation", "zoom", "cone"]) if (!dragging) $(k).value = st.camera[k];
  if (!tfEditor.dragging) {
    $("preset").value = st.tf.preset;
    $("lo").value = st.tf.range[0];
    $("hi").value = st.tf.range[1];
    tfEditor.setPoints(st.tf.points, st.tf.range);
  }
}

// --- input: view choice, orbit, zoom ------------------------------------------------
let dragging = null;
view.addEventListener("pointermove", (e) => {
  if (!S.info) return;
  const r = view.getBoundingClientRect();
  if (dragging) {
    const dx = e.clientX - dragging.x, dy = e.clientY - dragging.y;
    dragging.x = e.clientX; dragging.y = e.clientY;
    const cam = S.state.camera;
    cam.azimuth = (cam.azimuth - 0.5 * dx + 360) % 360;
    cam.elevation = Math.max(-85, Math.min(85, cam.elevation + 0.3 * dy));
    sendCamera(true);
    return;
  }
  if (S.mode !== "view") return;
  const [nu, nv] = S.info.views;
  setView(Math.floor(((e.clientX - r.left) / r.width) * nu),
    Math.floor(((e.clientY - r.top) / r.height) * nv), e.timeStamp);
});
view.addEventListener("pointerdown", (e) => {
  if (!S.state) return;
  dragging = { x: e.clientX, y: e.clientY };
  view.setPointerCapture(e.pointerId);
});
const endDrag = () => { if (dragging) { dragging = null; sendCamera(false); } };
view.addEventListener("pointerup", endDrag);
view.addEventListener("pointercancel", endDrag);
view.addEventListener("wheel", (e) => {
  e.preventDefault();
  const cam = S.state.camera;
  cam.zoom = Math.max(0.1, Math.min(10, cam.zoom * Math.exp(-0.001 * e.deltaY)));
  sendCamera(true);
  clearTimeout(wheelTimer);
  wheelTimer = setTimeout(() => sendCamera(false), 250);
}, { passive: false });
let wheelTimer = null;

let pendingCamera = null;
function sendCamera(interacting) {
  // Coalesced to one message per animation frame while dragging.
  const c = S.state.camera;
  client.setCamera(c, interacting);  // drawn here at once where the page renders
  const msg = { type: "camera", azimuth: c.azimuth, elevation: c.elevation, zoom: c.zoom, cone: c.cone, interacting };
  if (!interacting) { pendingCamera = null; send(msg); return; }
  if (!pendingCamera) requestAnimationFrame(() => { if (pendingCamera) send(pendingCamera); pendingCamera = null; });
  pendingCamera = msg;
}

document.addEventListener("keydown", (e) => {
  if (e.target.tagName === "INPUT" || !S.info) return;
  const moves = { ArrowLeft: [-1, 0], ArrowRight: [1, 0], ArrowUp: [0, -1], ArrowDown: [0, 1] };
  if (moves[e.key]) {
    e.preventDefault();
    setView(S.view[0] + moves[e.key][0], S.view[1] + moves[e.key][1], e.timeStamp);
  } else if (e.key === " ") { e.preventDefault(); $("play").click(); }
});

for (const k of ["azimuth", "elevation", "zoom", "cone"]) {
  $(k).addEventListener("input", () => { S.state.camera[k] = Number($(k).value); sendCamera(true); });
  $(k).addEventListener("change", () => sendCamera(false));
}

// --- playback -----------------------------------------------------------------------
let scrubbing = false;
$("play").onclick = () => send({ type: S.state && S.state.playing ? "pause" : "play" });
$("prev").onclick = () => { send({ type: "pause" }); send({ type: "step", delta: -1 }); };
$("next").onclick = () => { send({ type: "pause" }); send({ type: "step", delta: 1 }); };
$("scrub").addEventListener("input", () => {
  scrubbing = true;
  send({ type: "seek", step: Number($("scrub").value) });
});
$("scrub").addEventListener("change", () => { scrubbing = false; });

// --- display modes ------------------------------------------------------------------
$("mode").onchange = () => {
  S.mode = $("mode").value;
  view.classList.toggle("quilt", S.mode === "quilt");
  $("lkg").hidden = S.mode !== "lkg";
  if (S.mode === "lkg" && document.fullscreenEnabled) $("lkg").requestFullscreen().catch(() => {});
  if (S.mode !== "lkg" && document.fullscreenElement) document.exitFullscreen().catch(() => {});
  draw();
};
$("lkg").addEventListener("dblclick", () => { $("mode").value = "view"; $("mode").onchange(); });
$("calfile").onchange = async () => {
  try {
    setCalibration(parseCalibration(JSON.parse(await $("calfile").files[0].text())));
    $("error").textContent = "";
    draw();
  } catch (err) { $("error").textContent = `calibration: ${err.message}`; }
};

// The interleave's options, starting from the display's defaults (lenticular.js).
function setCalibration(cal) {
  S.calibration = cal;
  S.lkgOptions = {};
  $("lkgfilter").value = "";
  $("lkgfocus").value = 0;
  $("lkgdimming").checked = defaultOptions(cal).dimming;
  $("lkgopts").hidden = false;
  if (S.lenticular) S.lenticular.setCalibration(cal, {});
}
function setLenticularOption(change) {
  S.lkgOptions = { ...S.lkgOptions, ...change };
  if (S.lenticular) S.lenticular.setCalibration(S.calibration, S.lkgOptions);
  draw();
}
$("lkgfilter").onchange = () => {
  const f = $("lkgfilter").value;
  if (f) setLenticularOption({ filter: f });
  else { const { filter, ...rest } = S.lkgOptions; S.lkgOptions = rest; setLenticularOption({}); }
};
$("lkgfocus").oninput = () => setLenticularOption({ focus: Number($("lkgfocus").value) });
$("lkgdimming").onchange = () => setLenticularOption({ dimming: $("lkgdimming").checked });
$("cast").onclick = () => {
  $("cast").disabled = true;
  $("caststatus").textContent = "rendering the quilt for the Looking Glass...";
  send({ type: "cast" });
};

// --- transfer function ----------------------------------------------------------------
const tfEditor = new TFEditor($("tf"), (points, interacting) => sendTF({ points, interacting }));
function sendTF(extra) {
  const range = [Number($("lo").value), Number($("hi").value)];
  client.setTF(extra.points ? { range, points: extra.points, edited: true } : { range }, !!extra.interacting);
  send({ type: "tf", range, interacting: false, ...extra });
}
$("preset").onchange = () => {
  client.setTF({ preset: $("preset").value, edited: false });
  send({ type: "tf", preset: $("preset").value });
};
$("lo").onchange = $("hi").onchange = () => sendTF({});
$("fullrange").onclick = () => {
  const [lo, hi] = S.info.data_range;
  $("lo").value = lo; $("hi").value = hi > lo ? hi : lo + 1;
  sendTF({});
};
