// One map panel: a raster canvas at image resolution (the picture, or a float map through a
// colour map, over its display range), a view canvas at screen resolution that shows the
// raster zoomed and panned (zoom.js; nearest-neighbour, so pixels stay square), and an overlay
// canvas on top (contacts, targets, the profile line, the cursor, a scale bar). Pixel (i, j)
// covers [i - 0.5, i + 0.5) around its centre at integer coordinates (x = column, y = row,
// origin top left), like the API's contacts.

import { cssColor, paint } from "./colormaps.js";
import { AUTO_TAIL, levelQuantiles, quantiles, rangeControls, stretchLevels } from "./contrast.js";
import { drawColorbar, drawScaleBar, fitCanvas } from "./plots.js";
import { mapping } from "./zoom.js";

const TARGET = "#cc79a7"; // Okabe-Ito reddish purple
const LINE = "#e69f00"; // Okabe-Ito orange
const FULL_LEVELS = [0, 255];

export class MapView {
  /** section: the panel element; scene: the shared overlay and view state; on: {hover, line,
   * leave, redrawAll, pan(startView, du, dv), zoom(factor, u, v)}. */
  constructor(section, scene, on) {
    this.section = section;
    this.base = section.querySelector("canvas.base");
    this.screen = section.querySelector("canvas.view");
    this.overlay = section.querySelector("canvas.overlay");
    this.kind = this.overlay.dataset.map;
    this.bar = this.kind === "image" ? null : section.querySelector("canvas.colorbar");
    this.scene = scene;
    this.on = on;
    this.drag = null;
    this.levels = null; // ImageData of the picture as decoded (image panel)
    this.float = null; // {data, lut} of a float map (the other panels)
    this.full = FULL_LEVELS;
    this.range = FULL_LEVELS;
    const image = this.kind === "image";
    const units = image ? { unit: "levels 0–255", shown: "", digits: 0 }
      : { unit: "µm", shown: "µm", digits: 3 };
    this.showRange = rangeControls(section.querySelector(".range"), this.kind, units, {
      set: (lo, hi) => this.setRange(lo, hi), auto: () => this.autoRange(),
      reset: () => this.setRange(...this.full) });
    this.overlay.addEventListener("pointerdown", (e) => this.down(e));
    this.overlay.addEventListener("pointermove", (e) => this.move(e));
    this.overlay.addEventListener("pointerup", (e) => this.up(e));
    this.overlay.addEventListener("pointerleave", () => on.leave());
    this.overlay.addEventListener("wheel", (e) => this.wheel(e), { passive: false });
  }

  /** Show an ImageBitmap or ImageData of width x height (levels 0-255 shown as decoded). */
  showImage(source, width, height) {
    this.resize(width, height);
    if (source instanceof ImageData) {
      this.levels = source;
    } else {
      const ctx = this.base.getContext("2d", { willReadFrequently: true });
      ctx.drawImage(source, 0, 0);
      this.levels = ctx.getImageData(0, 0, width, height);
    }
    this.float = null;
    this.full = FULL_LEVELS;
    this.setRange(...FULL_LEVELS);
  }

  /** Show a row-major float map (µm) through colour map `lut` on [lo, hi] (its full range). */
  showFloat(data, width, height, lut, lo, hi) {
    this.resize(width, height);
    this.levels = null;
    this.float = { data, lut };
    this.full = [lo, hi];
    this.setRange(lo, hi);
  }

  resize(width, height) {
    if (this.base.width !== width) this.base.width = width;
    if (this.base.height !== height) this.base.height = height;
  }

  /** Paint the raster with display range [lo, hi] and redraw the panel. */
  setRange(lo, hi) {
    const { width, height } = this.base;
    const ctx = this.base.getContext("2d", { willReadFrequently: true });
    if (this.float) {
      ctx.putImageData(paint(this.float.data, width, height, this.float.lut, lo, hi), 0, 0);
      drawColorbar(this.bar, this.float.lut, lo, hi);
    } else if (this.levels) {
      const same = lo === FULL_LEVELS[0] && hi === FULL_LEVELS[1];
      ctx.putImageData(same ? this.levels : stretchLevels(this.levels, lo, hi), 0, 0);
    } else {
      return;
    }
    this.range = [lo, hi];
    this.section.dataset.lo = String(lo);
    this.section.dataset.hi = String(hi);
    this.showRange(lo, hi);
    this.draw();
  }

  /** The display range that saturates AUTO_TAIL of the values at each end. */
  autoRange() {
    const qs = [AUTO_TAIL, 1 - AUTO_TAIL];
    const source = this.float ? quantiles(this.float.data, qs) : null;
    const [lo, hi] = source || (this.levels ? levelQuantiles(this.levels, qs) : [NaN, NaN]);
    if (hi > lo) this.setRange(lo, hi);
  }

  clear() {
    this.base.getContext("2d").clearRect(0, 0, this.base.width, this.base.height);
    this.levels = null;
    this.float = null;
    this.showRange(NaN, NaN);
    this.draw();
  }

  /** {scale (CSS px per image px), u0, v0 (the canvas point at the top left)} now. */
  mapping() {
    const box = this.overlay.getBoundingClientRect();
    return { ...mapping(this.scene.view, this.scene.width, box.width, box.height), box };
  }

  /** Canvas point (continuous image pixels) under a pointer event. */
  pointAt(e) {
    const { scale, u0, v0, box } = this.mapping();
    return [(e.clientX - box.left) / scale + u0, (e.clientY - box.top) / scale + v0];
  }

  /** Image pixel (integer column, row) under a pointer event, clamped to the image. */
  pixelAt(e) {
    const [u, v] = this.pointAt(e);
    const { width, height } = this.scene;
    return [Math.max(0, Math.min(width - 1, Math.floor(u))),
      Math.max(0, Math.min(height - 1, Math.floor(v)))];
  }

  down(e) {
    if (!this.scene.width || e.button > 1) return;
    this.overlay.setPointerCapture(e.pointerId);
    const tool = e.shiftKey ? { pan: "line", line: "pan" }[this.scene.tool] : this.scene.tool;
    if (tool === "pan" || e.button === 1) {
      e.preventDefault();
      this.drag = { pan: true, x: e.clientX, y: e.clientY, view: { ...this.scene.view } };
    } else {
      this.drag = { pan: false, from: this.pixelAt(e) };
    }
  }

  move(e) {
    if (!this.scene.width) return;
    if (this.drag && this.drag.pan) {
      const { scale } = this.mapping();
      this.on.pan(this.drag.view, (e.clientX - this.drag.x) / scale,
        (e.clientY - this.drag.y) / scale);
    }
    const [x, y] = this.pixelAt(e);
    if (this.drag && !this.drag.pan) {
      this.scene.line = { x0: this.drag.from[0], y0: this.drag.from[1], x1: x, y1: y };
      this.on.redrawAll();
    }
    this.on.hover(x, y);
  }

  up(e) {
    const drag = this.drag;
    this.drag = null;
    if (!drag || drag.pan) return;
    const [x, y] = this.pixelAt(e);
    const [x0, y0] = drag.from;
    if (Math.hypot(x - x0, y - y0) >= 2) this.on.line({ x0, y0, x1: x, y1: y });
  }

  wheel(e) {
    if (!this.scene.width) return;
    e.preventDefault();
    const lines = e.deltaMode === 1 ? 33 : e.deltaMode === 2 ? 400 : 1;
    this.on.zoom(2 ** (-(e.deltaY * lines) / 300), ...this.pointAt(e));
  }

  /** Redraw the zoomed raster and the overlay. */
  draw() {
    const { ctx, w, h } = fitCanvas(this.screen);
    if (this.scene.width && (this.levels || this.float)) {
      const dpr = window.devicePixelRatio || 1;
      const { scale, u0, v0 } = mapping(this.scene.view, this.scene.width, w, h, dpr);
      const k = scale * dpr;
      ctx.imageSmoothingEnabled = false;
      ctx.setTransform(k, 0, 0, k, -u0 * k, -v0 * k);
      ctx.drawImage(this.base, 0, 0);
    }
    this.redraw();
  }

  /** Redraw the overlay from the scene. */
  redraw() {
    const { ctx, w, h } = fitCanvas(this.overlay);
    const s = this.scene;
    if (!s.width) return;
    const { scale, u0, v0 } = mapping(s.view, s.width, w, h);
    const at = (x, y) => [(x + 0.5 - u0) * scale, (y + 0.5 - v0) * scale];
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
      const r = Math.max(5, scale / 2);
      ctx.strokeStyle = "#fff";
      ctx.lineWidth = 1;
      ctx.strokeRect(cx - r, cy - r, 2 * r, 2 * r);
      ctx.strokeStyle = "#000";
      ctx.strokeRect(cx - r - 1, cy - r - 1, 2 * r + 2, 2 * r + 2);
    }
    drawScaleBar(ctx, scale, s.pixelSizeUm, h);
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
