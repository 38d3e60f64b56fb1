// Looking Glass output: the quilt interleaved per sub-pixel by the display's calibration.
// For output pixel (u, v) in [0, 1]^2 (v up) and sub-pixel c:
//   phase = fract((u + c*subp + v*tilt) * pitch_u - center),  view = floor((1 - phase) * N)
// (floor(phase * N) when invView is 0); channel c comes from that view's tile.

const VERTEX = `#version 300 es
in vec2 corner;
void main() { gl_Position = vec4(corner, 0.0, 1.0); }`;

const FRAGMENT = `#version 300 es
precision highp float;
uniform sampler2D quilt;
uniform vec2 resolution;
uniform float pitch, tilt, center, subp, invView, flipX, flipY;
uniform vec3 tiles;      // columns, rows, number of views
uniform vec2 margin;     // half a texel of one tile: keeps filtering inside the tile
out vec4 color;

vec2 tileUV(vec2 uv, float view) {
  vec2 tile = vec2(mod(view, tiles.x), floor(view / tiles.x));  // row 0 at the bottom
  vec2 p = (tile + clamp(uv, margin, 1.0 - margin)) / tiles.xy;
  return vec2(p.x, 1.0 - p.y);  // the texture holds the quilt's top row first
}

void main() {
  vec2 uv = gl_FragCoord.xy / resolution;
  vec2 src = vec2(flipX > 0.5 ? 1.0 - uv.x : uv.x, flipY > 0.5 ? 1.0 - uv.y : uv.y);
  vec3 rgb;
  for (int c = 0; c < 3; c++) {
    float phase = fract((uv.x + float(c) * subp + uv.y * tilt) * pitch - center);
    float t = invView > 0.5 ? 1.0 - phase : phase;
    float view = min(floor(t * tiles.z), tiles.z - 1.0);
    rgb[c] = texture(quilt, tileUV(src, view))[c];
  }
  color = vec4(rgb, 1.0);
}`;

// visual.json wraps each value as {"value": x}; returns flat numbers.
export function parseCalibration(doc) {
  const num = (name, fallback) => {
    let v = doc[name];
    if (v && typeof v === "object") v = v.value;
    if (v === undefined) v = fallback;
    if (typeof v !== "number" || !isFinite(v)) throw new Error(`calibration: bad or missing ${name}`);
    return v;
  };
  const cal = {};
  for (const f of ["pitch", "slope", "center", "DPI", "screenW", "screenH"]) cal[f] = num(f);
  for (const f of ["flipImageX", "flipImageY", "invView"]) cal[f] = num(f, 0);
  cal.viewCone = num("viewCone", 40);
  return cal;
}

// The shader's uniforms from a calibration (the formula's constants).
export function lenticularUniforms(cal) {
  const flip = cal.flipImageX > 0.5 ? -1 : 1;
  return {
    pitch: cal.pitch * cal.screenW / cal.DPI * Math.cos(Math.atan(1 / cal.slope)),
    tilt: flip * cal.screenH / (cal.screenW * cal.slope),
    subp: flip / (3 * cal.screenW),
    center: cal.center, invView: cal.invView, flipX: cal.flipImageX, flipY: cal.flipImageY,
  };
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
    this.uniforms = null;
    this.tiles = null;
  }

  setCalibration(cal) { this.uniforms = lenticularUniforms(cal); }

  // `image`: an ImageBitmap, image or canvas holding the quilt (tile 0 bottom-left).
  setQuilt(image, cols, rows, views) {
    const gl = this.gl;
    gl.bindTexture(gl.TEXTURE_2D, this.texture);
    gl.pixelStorei(gl.UNPACK_FLIP_Y_WEBGL, false);  // (ImageBitmaps ignore it anyway)
    gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGBA8, gl.RGBA, gl.UNSIGNED_BYTE, image);
    this.tiles = [cols, rows, views || cols * rows];
    this.margin = [0.5 * cols / image.width, 0.5 * rows / image.height];
  }

  draw() {
    if (!this.uniforms || !this.tiles) return false;
    const gl = this.gl, p = this.program, u = this.uniforms;
    gl.viewport(0, 0, this.canvas.width, this.canvas.height);
    gl.useProgram(p);
    const set = (name, ...v) => gl[`uniform${v.length}f`](gl.getUniformLocation(p, name), ...v);
    set("resolution", this.canvas.width, this.canvas.height);
    for (const k of ["pitch", "tilt", "center", "subp", "invView", "flipX", "flipY"]) set(k, u[k]);
    set("tiles", ...this.tiles);
    set("margin", ...this.margin);
    gl.drawArrays(gl.TRIANGLES, 0, 3);
    return true;
  }
}
