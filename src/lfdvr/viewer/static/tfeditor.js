// Opacity control points over a histogram of the current step.
// x of a point is its place in the TF's value range (0..1), y its opacity (0..1).
export class TFEditor {
  constructor(canvas, onChange) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    this.onChange = onChange;
    this.points = [[0, 0], [1, 0.3]];
    this.range = [0, 1];
    this.histogram = null;
    this.dragging = null;  // index of the point being moved
    canvas.addEventListener("pointerdown", (e) => this.down(e));
    canvas.addEventListener("pointermove", (e) => this.move(e));
    canvas.addEventListener("pointerup", () => this.up());
    canvas.addEventListener("dblclick", (e) => this.remove(e));
  }

  setPoints(points, range) { this.points = points.map((p) => [...p]); this.range = range; this.draw(); }
  setHistogram(h) { this.histogram = h; this.draw(); }

  at(e) {
    const r = this.canvas.getBoundingClientRect();
    const clamp = (v) => Math.max(0, Math.min(1, v));
    return [clamp((e.clientX - r.left) / r.width), clamp(1 - (e.clientY - r.top) / r.height)];
  }

  nearest(p) {
    let best = -1, dist = 0.05;
    this.points.forEach((q, k) => {
      const d = Math.hypot(q[0] - p[0], (q[1] - p[1]) * 0.5);
      if (d < dist) { best = k; dist = d; }
    });
    return best;
  }

  down(e) {
    const p = this.at(e);
    let k = this.nearest(p);
    if (k < 0 && this.points.length >= 64) return;
    if (k < 0) {  // a new point, kept in x order
      this.points.push(p);
      this.points.sort((a, b) => a[0] - b[0]);
      k = this.points.indexOf(p);
    }
    this.dragging = k;
    this.canvas.setPointerCapture(e.pointerId);
    this.changed(true);
  }

  move(e) {
    if (this.dragging === null) return;
    const p = this.at(e), pts = this.points, k = this.dragging;
    const lo = k > 0 ? pts[k - 1][0] : 0, hi = k < pts.length - 1 ? pts[k + 1][0] : 1;
    pts[k] = [Math.max(lo, Math.min(hi, p[0])), p[1]];
    this.changed(true);
  }

  up() {
    if (this.dragging === null) return;
    this.dragging = null;
    this.changed(false);
  }

  remove(e) {
    const k = this.nearest(this.at(e));
    if (k >= 0 && this.points.length > 2) { this.points.splice(k, 1); this.changed(false); }
  }

  changed(interacting) {
    this.draw();
    const now = performance.now();
    if (interacting && now - (this.lastSent || 0) < 50) return;  // at most 20 edits/s while dragging
    this.lastSent = now;
    this.onChange(this.points.map((p) => [Number(p[0].toFixed(4)), Number(p[1].toFixed(4))]), interacting);
  }

  draw() {
    const { ctx, canvas } = this, W = canvas.width, H = canvas.height;
    ctx.clearRect(0, 0, W, H);
    const h = this.histogram, [lo, hi] = this.range;
    if (h) {  // log counts, bins placed by value within the TF range
      const max = Math.log1p(Math.max(...h.counts));
      const [a, b] = h.range, n = h.counts.length;
      ctx.fillStyle = "#555";
      h.counts.forEach((c, k) => {
        const x0 = ((a + (k / n) * (b - a) - lo) / (hi - lo)) * W;
        const x1 = ((a + ((k + 1) / n) * (b - a) - lo) / (hi - lo)) * W;
        const y = (Math.log1p(c) / max) * H;
        if (x1 > 0 && x0 < W) ctx.fillRect(x0, H - y, Math.max(1, x1 - x0), y);
      });
    }
    ctx.strokeStyle = "#fc6";
    ctx.fillStyle = "#fc6";
    ctx.beginPath();
    this.points.forEach(([x, y], k) => (k ? ctx.lineTo(x * W, (1 - y) * H) : ctx.moveTo(x * W, (1 - y) * H)));
    ctx.stroke();
    for (const [x, y] of this.points) ctx.fillRect(x * W - 3, (1 - y) * H - 3, 6, 6);
  }
}
