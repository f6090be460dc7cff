// One map panel: a base canvas at image resolution (the picture or a float map through a
// colour map) under an overlay canvas at screen resolution (contacts, targets, the profile
// line, the cursor, a scale bar). Pixel (i, j) covers [i - 0.5, i + 0.5) around its centre
// at integer coordinates (x = column, y = row, origin top left), like the API's contacts.

import { cssColor, paint } from "./colormaps.js";
import { drawScaleBar, fitCanvas } from "./plots.js";

const TARGET = "#cc79a7"; // Okabe-Ito reddish purple
const LINE = "#e69f00"; // Okabe-Ito orange

export class MapView {
  /** section: the panel element; scene: the shared overlay state; on: {hover, line, leave}. */
  constructor(section, scene, on) {
    this.section = section;
    this.base = section.querySelector("canvas.base");
    this.overlay = section.querySelector("canvas.overlay");
    this.kind = this.overlay.dataset.map;
    this.scene = scene;
    this.on = on;
    this.drag = null;
    this.overlay.addEventListener("pointerdown", (e) => this.down(e));
    this.overlay.addEventListener("pointermove", (e) => this.move(e));
    this.overlay.addEventListener("pointerup", (e) => this.up(e));
    this.overlay.addEventListener("pointerleave", () => on.leave());
  }

  /** Show an ImageBitmap or ImageData of width x height. */
  showImage(source, width, height) {
    this.base.width = width;
    this.base.height = height;
    const ctx = this.base.getContext("2d");
    if (source instanceof ImageData) ctx.putImageData(source, 0, 0);
    else ctx.drawImage(source, 0, 0);
    this.redraw();
  }

  /** Show a row-major float map (µm) through colour map `lut` on [lo, hi]. */
  showFloat(data, width, height, lut, lo, hi) {
    this.showImage(paint(data, width, height, lut, lo, hi), width, height);
  }

  clear() {
    this.base.getContext("2d").clearRect(0, 0, this.base.width, this.base.height);
    this.redraw();
  }

  /** Image pixel (integer column, row) under a pointer event, clamped to the image. */
  pixelAt(e) {
    const box = this.overlay.getBoundingClientRect();
    const { width, height } = this.scene;
    const u = ((e.clientX - box.left) / box.width) * width;
    const v = ((e.clientY - box.top) / box.height) * height;
    return [Math.max(0, Math.min(width - 1, Math.floor(u))),
      Math.max(0, Math.min(height - 1, Math.floor(v)))];
  }

  down(e) {
    if (!this.scene.width) return;
    this.overlay.setPointerCapture(e.pointerId);
    this.drag = this.pixelAt(e);
  }

  move(e) {
    if (!this.scene.width) return;
    const [x, y] = this.pixelAt(e);
    if (this.drag) {
      this.scene.line = { x0: this.drag[0], y0: this.drag[1], x1: x, y1: y };
      this.on.redrawAll();
    }
    this.on.hover(x, y);
  }

  up(e) {
    if (!this.drag) return;
    const [x, y] = this.pixelAt(e);
    const [x0, y0] = this.drag;
    this.drag = null;
    if (Math.hypot(x - x0, y - y0) >= 2) this.on.line({ x0, y0, x1: x, y1: y });
  }

  /** Redraw the overlay from the scene. */
  redraw() {
    const { ctx, w, h } = fitCanvas(this.overlay);
    const s = this.scene;
    if (!s.width) return;
    const k = w / s.width;
    const at = (x, y) => [(x + 0.5) * k, (y + 0.5) * (h / s.height)];
    if (this.kind === "image" && s.contacts) this.drawContacts(ctx, at, s);
    if (s.targets && (this.kind === "image" || this.kind === "height")) {
      this.drawTargets(ctx, at, s.targets);
    }
    if (s.line) {
      const [a, b] = [at(s.line.x0, s.line.y0), at(s.line.x1, s.line.y1)];
      ctx.strokeStyle = "#000";
      ctx.lineWidth = 4;
      this.segment(ctx, a, b);
      ctx.strokeStyle = LINE;
      ctx.lineWidth = 2;
      this.segment(ctx, a, b);
    }
    if (s.cursor) {
      const [cx, cy] = at(s.cursor[0], s.cursor[1]);
      ctx.strokeStyle = "#fff";
      ctx.lineWidth = 1;
      ctx.strokeRect(cx - 5, cy - 5, 10, 10);
      ctx.strokeStyle = "#000";
      ctx.strokeRect(cx - 6, cy - 6, 12, 12);
    }
    drawScaleBar(ctx, k, s.pixelSizeUm, h);
  }

  segment(ctx, a, b) {
    ctx.beginPath();
    ctx.moveTo(a[0], a[1]);
    ctx.lineTo(b[0], b[1]);
    ctx.stroke();
  }

  drawContacts(ctx, at, s) {
    const [lo, hi] = s.contactRange;
    ctx.lineWidth = 1;
    for (const c of s.contacts) {
      const [x, y] = at(c.x, c.y);
      ctx.beginPath();
      ctx.arc(x, y, 3.2, 0, 2 * Math.PI);
      ctx.fillStyle = cssColor("viridis", c.height_um, lo, hi);
      ctx.fill();
      ctx.strokeStyle = c.kind === "substrate" ? "#fff" : "#000";
      ctx.stroke();
    }
  }

  drawTargets(ctx, at, targets) {
    for (const t of targets) {
      const [x, y] = at(t.x, t.y);
      for (const [color, width] of [["#fff", 4], [TARGET, 2]]) {
        ctx.strokeStyle = color;
        ctx.lineWidth = width;
        ctx.beginPath();
        ctx.moveTo(x - 5, y);
        ctx.lineTo(x + 5, y);
        ctx.moveTo(x, y - 5);
        ctx.lineTo(x, y + 5);
        ctx.stroke();
      }
    }
  }
}

/** Bilinear value of a row-major (height, width) map at continuous pixel coordinates (x, y). */
export function sample(data, width, height, x, y) {
  const x0 = Math.max(0, Math.min(width - 1, Math.floor(x)));
  const y0 = Math.max(0, Math.min(height - 1, Math.floor(y)));
  const x1 = Math.min(width - 1, x0 + 1);
  const y1 = Math.min(height - 1, y0 + 1);
  const fx = Math.max(0, Math.min(1, x - x0));
  const fy = Math.max(0, Math.min(1, y - y0));
  const top = data[y0 * width + x0] * (1 - fx) + data[y0 * width + x1] * fx;
  const bottom = data[y1 * width + x0] * (1 - fx) + data[y1 * width + x1] * fx;
  return top * (1 - fy) + bottom * fy;
}

/** Samples along a line (pixels): {distances (µm), values per map} at about one per pixel. */
export function profile(line, maps, width, height, pixelSizeUm) {
  const len = Math.hypot(line.x1 - line.x0, line.y1 - line.y0);
  const n = Math.max(2, Math.ceil(len) + 1);
  const distances = new Float32Array(n);
  const values = maps.map(() => new Float32Array(n));
  for (let k = 0; k < n; k++) {
    const t = k / (n - 1);
    const x = line.x0 + t * (line.x1 - line.x0);
    const y = line.y0 + t * (line.y1 - line.y0);
    distances[k] = t * len * pixelSizeUm;
    maps.forEach((m, i) => (values[i][k] = sample(m, width, height, x, y)));
  }
  return { distances, values };
}
