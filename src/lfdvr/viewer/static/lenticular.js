// Looking Glass output: the quilt interleaved per sub-pixel by the display's calibration,
// by the same rules as lfdvr/lenticular.py (its tests compare the two). For output pixel
// (x, y) (y from the bottom), centre (u, v) in [0, 1]^2, and sub-pixel c in {0, 1, 2}:
//   without cells: x_c = u + c*subp (c -> 2 - c when flipSubp), y_c = v
//   with cells:    x_c = u + offsetX_c / screenW, y_c = v + offsetY_c / screenH (the pixel's
//                  cell by CellPatternMode; offsetX negated when flipImageX, like subp)
//   t = 1 - fract((x_c + y_c*tilt) * pitch_u - center)   (not 1 - ... when invView is 0)
// and the view(s) at t by the filter: nearest floor(t*N); linear the two views whose centres
// (k + 1/2)/N bracket t; gaussian the views within 4 sigma of t, weighted exp(-d^2/2sigma^2).
// Then view dimming (near the cone's ends) and the edge fade.

const MAX_CELLS = 16;
const MAX_RADIUS = 8;
const FILTERS = { nearest: 0, linear: 1, gaussian: 2 };
// Serial prefixes of the Gen3 panels (Go and the Spatial Displays, as lfdvr/io/devices.py
// lists them): view dimming is on by default there.
const GEN3_SERIALS = ["LKG-E", "LKG-H", "LKG-J", "LKG-K", "LKG-L"];
const CELL_KEYS = ["ROffsetX", "ROffsetY", "GOffsetX", "GOffsetY", "BOffsetX", "BOffsetY"];

const VERTEX = `#version 300 es
in vec2 corner;
void main() { gl_Position = vec4(corner, 0.0, 1.0); }`;

const FRAGMENT = `#version 300 es
precision highp float;
precision highp int;
uniform sampler2D quilt;
uniform vec2 resolution;
uniform float pitch, tilt, center, subp, invView, flipX, flipY, flipSubp;
uniform int cellCount, cellPattern;
uniform float cells[${6 * MAX_CELLS}];  // per cell: R x, y, G x, y, B x, y in screen units
uniform ivec3 tiles;      // columns, rows, number of views
uniform vec4 tileSize;    // a tile's width and height, the quilt's width and height (texels)
uniform int filterMode, radius;
uniform float sigma, dimming, dimEnd, dimSize, edgeFade, focus;
out vec4 color;

int cellOf(ivec2 p) {
  int cell = 0;
  if (cellPattern == 1) cell = (p.x % 2 == p.y % 2) ? 0 : 1;
  else if (cellPattern == 2) cell = p.y % 4;
  else if (cellPattern == 3) cell = (p.y + 2 * (p.x % 2)) % 4;
  else if (cellPattern == 4) cell = p.x % 2;
  return cell % max(cellCount, 1);
}

float viewPosition(vec2 uv, ivec2 p, int c) {
  vec2 q;
  if (cellCount > 0) {
    int i = cellOf(p) * 6 + c * 2;
    q = uv + vec2(cells[i], cells[i + 1]);
  } else {
    float k = flipSubp > 0.5 ? float(2 - c) : float(c);
    q = vec2(uv.x + k * subp, uv.y);
  }
  float phase = fract((q.x + q.y * tilt) * pitch - center);
  return invView > 0.5 ? 1.0 - phase : phase;
}

// Channel c of view k at tile coordinates st (v up), bilinear between texel centres and
// clamped to the tile's edge texels; shifted in u by the focus.
float fetch(int k, vec2 st, int c) {
  float n = float(tiles.z);
  float col = float(k % tiles.x), row = float(k / tiles.x);
  float s = st.x + focus * (2.0 * (float(k) + 0.5) / n - 1.0);
  float tx = clamp(s * tileSize.x - 0.5, 0.0, tileSize.x - 1.0);
  float ty = clamp((1.0 - st.y) * tileSize.y - 0.5, 0.0, tileSize.y - 1.0);
  // the texture holds the quilt's top row first; tiles sit at its bottom-left
  vec2 texel = vec2(col * tileSize.x + tx, tileSize.w - (row + 1.0) * tileSize.y + ty);
  return texture(quilt, (texel + 0.5) / tileSize.zw)[c];
}

float filtered(float t, vec2 st, int c) {
  int n = tiles.z;
  float fn = float(n);
  if (filterMode == 0) return fetch(min(int(floor(t * fn)), n - 1), st, c);
  if (filterMode == 1) {
    float f = t * fn - 0.5;
    float k0 = floor(f);
    int a = clamp(int(k0), 0, n - 1), b = clamp(int(k0) + 1, 0, n - 1);
    return mix(fetch(a, st, c), fetch(b, st, c), f - k0);
  }
  int kn = min(int(floor(t * fn)), n - 1);
  float dn = t - (float(kn) + 0.5) / fn;
  float sum = 0.0, wsum = 0.0;
  for (int j = -${MAX_RADIUS}; j <= ${MAX_RADIUS}; j++) {
    int k = kn + j;
    if (j < -radius || j > radius || k < 0 || k >= n) continue;
    float d = t - (float(k) + 0.5) / fn;
    float w = exp(-(d * d - dn * dn) / (2.0 * sigma * sigma));  // 1 for the nearest view
    sum += w * fetch(k, st, c);
    wsum += w;
  }
  return sum / wsum;
}

void main() {
  vec2 uv = gl_FragCoord.xy / resolution;
  ivec2 p = ivec2(gl_FragCoord.xy);
  vec2 st = vec2(flipX > 0.5 ? 1.0 - uv.x : uv.x, flipY > 0.5 ? 1.0 - uv.y : uv.y);
  vec3 rgb;
  for (int c = 0; c < 3; c++) {
    float t = viewPosition(uv, p, c);
    float v = filtered(t, st, c);
    if (dimming > 0.5) {
      v *= min(smoothstep(dimEnd, dimEnd + dimSize, t),
               1.0 - smoothstep(1.0 - dimEnd - dimSize, 1.0 - dimEnd, t));
    }
    rgb[c] = v;
  }
  if (edgeFade > 0.0) {
    vec2 e = min(smoothstep(0.0, edgeFade, uv), smoothstep(0.0, edgeFade, 1.0 - uv));
    rgb *= e.x * e.y;
  }
  color = vec4(rgb, 1.0);
}`;

// visual.json wraps each value as {"value": x} (plain values work too); returns flat values.
export function parseCalibration(doc) {
  if (!doc || typeof doc !== "object") throw new Error("calibration: not a JSON object");
  const unwrap = (v) => (v && typeof v === "object" && !Array.isArray(v) ? v.value : v);
  const num = (name, fallback, where = doc, label = name) => {
    let v = unwrap(where[name]);
    if (v === undefined || v === null) v = fallback;
    if (typeof v !== "number" || !isFinite(v)) throw new Error(`calibration: bad or missing ${label}`);
    return v;
  };
  const cal = {};
  for (const f of ["pitch", "slope", "center", "DPI", "screenW", "screenH"]) cal[f] = num(f);
  for (const f of ["flipImageX", "flipImageY", "flipSubp", "invView"]) cal[f] = num(f, 0);
  cal.viewCone = num("viewCone", 40);
  cal.verticalAngle = num("verticalAngle", 0);
  cal.CellPatternMode = num("CellPatternMode", 0);
  if (![0, 1, 2, 3, 4].includes(cal.CellPatternMode)) throw new Error("calibration: CellPatternMode must be 0-4");
  const serial = unwrap(doc.serial);
  cal.serial = typeof serial === "string" ? serial : "";
  const cells = unwrap(doc.subpixelCells) ?? [];
  if (!Array.isArray(cells)) throw new Error("calibration: subpixelCells must be a list");
  if (cells.length > MAX_CELLS) throw new Error(`calibration: at most ${MAX_CELLS} subpixelCells`);
  cal.subpixelCells = cells.map((cell, i) => {
    const out = {};
    for (const k of CELL_KEYS) out[k] = num(k, undefined, cell || {}, `subpixelCells[${i}].${k}`);
    return out;
  });
  return cal;
}

// The filter, dimming, focus and edge fade a display gets unless told otherwise.
export function defaultOptions(cal) {
  const gen3 = (cal.subpixelCells || []).length > 0 ||
    GEN3_SERIALS.some((p) => String(cal.serial || "").toUpperCase().startsWith(p));
  return { filter: "linear", dimming: gen3, focus: 0, edgeFade: 0.01, sigma: 0.01 };
}

// The shader's uniforms from a calibration and options (the formula's constants).
export function lenticularUniforms(cal, options = {}) {
  const o = { ...defaultOptions(cal), ...options };
  if (!(o.filter in FILTERS)) throw new Error(`unknown view filter ${o.filter}`);
  const flip = cal.flipImageX > 0.5 ? -1 : 1;
  const cellList = cal.subpixelCells || [];
  const cells = new Float32Array(6 * MAX_CELLS);
  cellList.forEach((cell, i) => {
    CELL_KEYS.forEach((k, j) => {
      const scale = j % 2 === 0 ? flip / cal.screenW : 1 / cal.screenH;
      cells[6 * i + j] = (cell[k] || 0) * scale;
    });
  });
  return {
    pitch: cal.pitch * cal.screenW / cal.DPI * Math.cos(Math.atan(1 / cal.slope)),
    tilt: flip * cal.screenH / (cal.screenW * cal.slope),
    subp: flip / (3 * cal.screenW),
    center: cal.center, invView: cal.invView, flipX: cal.flipImageX, flipY: cal.flipImageY,
    flipSubp: cal.flipSubp || 0,
    cellCount: cellList.length, cellPattern: Math.round(cal.CellPatternMode || 0), cells,
    filterMode: FILTERS[o.filter], sigma: o.sigma,
    dimming: o.dimming ? 1 : 0, dimEnd: 0.05, dimSize: 0.15,
    edgeFade: o.edgeFade, focus: o.focus,
  };
}

// Views either side of the nearest that the Gaussian filter weighs (4 sigma, at least 1).
function gaussianRadius(views, sigma) {
  return Math.min(MAX_RADIUS, Math.max(1, Math.ceil(4 * sigma * views - 1e-9)));
}

export class Lenticular {
  constructor(canvas) {
    this.canvas = canvas;
    const gl = this.gl = canvas.getContext("webgl2", { antialias: false, preserveDrawingBuffer: true });
    if (!gl) throw new Error("WebGL2 is not available");
    const shader = (type, src) => {
      const s = gl.createShader(type);
      gl.shaderSource(s, src);
      gl.compileShader(s);
      if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) throw new Error(gl.getShaderInfoLog(s));
      return s;
    };
    const p = this.program = gl.createProgram();
    gl.attachShader(p, shader(gl.VERTEX_SHADER, VERTEX));
    gl.attachShader(p, shader(gl.FRAGMENT_SHADER, FRAGMENT));
    gl.linkProgram(p);
    if (!gl.getProgramParameter(p, gl.LINK_STATUS)) throw new Error(gl.getProgramInfoLog(p));
    gl.bindBuffer(gl.ARRAY_BUFFER, gl.createBuffer());
    gl.bufferData(gl.ARRAY_BUFFER, new Float32Array([-1, -1, 3, -1, -1, 3]), gl.STATIC_DRAW);
    const loc = gl.getAttribLocation(p, "corner");
    gl.enableVertexAttribArray(loc);
    gl.vertexAttribPointer(loc, 2, gl.FLOAT, false, 0, 0);
    this.texture = gl.createTexture();
    gl.bindTexture(gl.TEXTURE_2D, this.texture);
    for (const [k, v] of [[gl.TEXTURE_MIN_FILTER, gl.LINEAR], [gl.TEXTURE_MAG_FILTER, gl.LINEAR],
      [gl.TEXTURE_WRAP_S, gl.CLAMP_TO_EDGE], [gl.TEXTURE_WRAP_T, gl.CLAMP_TO_EDGE]]) {
      gl.texParameteri(gl.TEXTURE_2D, k, v);
    }
    this.calibration = null;
    this.options = {};
    this.uniforms = null;
    this.tiles = null;
  }

  // `options`: { filter: "nearest"|"linear"|"gaussian", dimming, focus, edgeFade, sigma };
  // what is left out takes the display's default (defaultOptions).
  setCalibration(cal, options) {
    this.calibration = cal;
    if (options !== undefined) this.options = { ...options };
    this.uniforms = lenticularUniforms(cal, this.options);
  }

  setOptions(options) {
    this.options = { ...this.options, ...options };
    if (this.calibration) this.uniforms = lenticularUniforms(this.calibration, this.options);
  }

  // `image`: an ImageBitmap, image or canvas holding the quilt (tile 0 bottom-left).
  setQuilt(image, cols, rows, views) {
    const gl = this.gl;
    gl.bindTexture(gl.TEXTURE_2D, this.texture);
    gl.pixelStorei(gl.UNPACK_FLIP_Y_WEBGL, false);  // (ImageBitmaps ignore it anyway)
    gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGBA8, gl.RGBA, gl.UNSIGNED_BYTE, image);
    this.tiles = [cols, rows, views || cols * rows];
    // tiles of the quilt's size // layout, as Looking Glass's tools make them
    this.tileSize = [Math.floor(image.width / cols), Math.floor(image.height / rows), image.width, image.height];
  }

  draw() {
    if (!this.uniforms || !this.tiles) return false;
    const gl = this.gl, p = this.program, u = this.uniforms;
    gl.viewport(0, 0, this.canvas.width, this.canvas.height);
    gl.useProgram(p);
    const at = (name) => gl.getUniformLocation(p, name);
    const set = (name, ...v) => gl[`uniform${v.length}f`](at(name), ...v);
    set("resolution", this.canvas.width, this.canvas.height);
    for (const k of ["pitch", "tilt", "center", "subp", "invView", "flipX", "flipY", "flipSubp",
      "sigma", "dimming", "dimEnd", "dimSize", "edgeFade", "focus"]) set(k, u[k]);
    gl.uniform1i(at("cellCount"), u.cellCount);
    gl.uniform1i(at("cellPattern"), u.cellPattern);
    gl.uniform1fv(at("cells"), u.cells);
    gl.uniform1i(at("filterMode"), u.filterMode);
    gl.uniform1i(at("radius"), gaussianRadius(this.tiles[2], u.sigma));
    gl.uniform3i(at("tiles"), ...this.tiles);
    set("tileSize", ...this.tileSize);
    gl.drawArrays(gl.TRIANGLES, 0, 3);
    return true;
  }
}
