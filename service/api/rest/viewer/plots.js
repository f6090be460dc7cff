// Canvas-2D figures with units: colour bars (µm), the height profile along a line and an
// image scale bar.

import { LUTS } from "./colormaps.js";

const FONT = "12px system-ui, sans-serif";
export const INK = "#1b1b1b";
const PRED = "#0072b2"; // Okabe-Ito blue
const TRUE = "#d55e00"; // Okabe-Ito vermillion

/** Fit a canvas's backing store to its CSS box (device pixels); return a 2-D context in CSS px. */
export function fitCanvas(canvas) {
  const box = canvas.getBoundingClientRect();
  const dpr = window.devicePixelRatio || 1;
  canvas.width = Math.max(1, Math.round(box.width * dpr));
  canvas.height = Math.max(1, Math.round(box.height * dpr));
  const ctx = canvas.getContext("2d");
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  ctx.clearRect(0, 0, box.width, box.height);
  return { ctx, w: box.width, h: box.height };
}

/** Round tick values covering [lo, hi] (about n of them). */
export function ticks(lo, hi, n = 5) {
  if (!(hi > lo)) return [lo];
  const raw = (hi - lo) / n;
  const mag = 10 ** Math.floor(Math.log10(raw));
  const step = [1, 2, 5, 10].map((k) => k * mag).find((s) => s >= raw) || raw;
  const out = [];
  for (let v = Math.ceil(lo / step) * step; v <= hi + step * 1e-9; v += step) {
    out.push(Math.abs(v) < step * 1e-9 ? 0 : v);
  }
  return out;
}

/** Tick labels with as many decimals as the tick step needs. */
function labels(values) {
  const step = values.length > 1 ? values[1] - values[0] : Math.abs(values[0]) || 1;
  const digits = Math.max(0, Math.min(3, Math.ceil(-Math.log10(step) - 1e-9)));
  return values.map((v) => v.toFixed(digits));
}

/** A short label of a value (µm). */
export function fmt(v) {
  const a = Math.abs(v);
  return a >= 100 ? v.toFixed(0) : a >= 10 ? v.toFixed(1) : v.toFixed(a >= 1 || a === 0 ? 1 : 2);
}

/** Vertical colour bar of map `name` on [lo, hi] with ticks and the unit label. */
export function drawColorbar(canvas, name, lo, hi, unit = "µm") {
  const { ctx, w, h } = fitCanvas(canvas);
  const top = 8;
  const bottom = h - 22;
  const barW = 14;
  const lut = LUTS[name];
  for (let y = top; y < bottom; y++) {
    const k = Math.round(((bottom - 1 - y) / (bottom - top - 1)) * 255);
    ctx.fillStyle = `rgb(${lut[k * 3]},${lut[k * 3 + 1]},${lut[k * 3 + 2]})`;
    ctx.fillRect(2, y, barW, 1);
  }
  ctx.strokeStyle = INK;
  ctx.strokeRect(2.5, top + 0.5, barW, bottom - top - 1);
  ctx.fillStyle = INK;
  ctx.font = FONT;
  ctx.textBaseline = "middle";
  const values = ticks(lo, hi, 5);
  labels(values).forEach((text, i) => {
    const y = bottom - 1 - ((values[i] - lo) / (hi - lo || 1)) * (bottom - top - 1);
    ctx.fillRect(barW + 2, y, 4, 1);
    ctx.fillText(text, barW + 8, y);
  });
  ctx.textBaseline = "alphabetic";
  ctx.fillText(unit, 2, h - 6);
  canvas.dataset.lo = String(lo);
  canvas.dataset.hi = String(hi);
  canvas.setAttribute("aria-label", `${name} colour bar from ${fmt(lo)} to ${fmt(hi)} ${unit}`);
}

/** A "N µm" scale bar in the lower left of an overlay (scale: CSS px per image px). */
export function drawScaleBar(ctx, scale, pixelSizeUm, h) {
  if (!(pixelSizeUm > 0) || !(scale > 0)) return;
  const target = (80 / scale) * pixelSizeUm; // µm covered by about 80 CSS px
  const mag = 10 ** Math.floor(Math.log10(target));
  const um = [5, 2, 1].map((k) => k * mag).find((v) => v <= target);
  const len = (um / pixelSizeUm) * scale;
  ctx.fillStyle = "rgba(255,255,255,0.85)";
  ctx.fillRect(6, h - 28, len + 12, 22);
  ctx.fillStyle = INK;
  ctx.fillRect(12, h - 12, len, 3);
  ctx.font = FONT;
  ctx.fillText(`${Number(um.toPrecision(3))} µm`, 12, h - 16);
}

function axes(ctx, box, xr, yr, xLabel, yLabel) {
  ctx.strokeStyle = INK;
  ctx.fillStyle = INK;
  ctx.font = FONT;
  ctx.strokeRect(box.x + 0.5, box.y + 0.5, box.w, box.h);
  const sx = (v) => box.x + ((v - xr[0]) / (xr[1] - xr[0] || 1)) * box.w;
  const sy = (v) => box.y + box.h - ((v - yr[0]) / (yr[1] - yr[0] || 1)) * box.h;
  ctx.textAlign = "center";
  const xt = ticks(xr[0], xr[1], 6);
  labels(xt).forEach((text, i) => {
    ctx.fillRect(sx(xt[i]), box.y + box.h, 1, 4);
    ctx.fillText(text, sx(xt[i]), box.y + box.h + 16);
  });
  ctx.fillText(xLabel, box.x + box.w / 2, box.y + box.h + 32);
  ctx.textAlign = "right";
  ctx.textBaseline = "middle";
  const yt = ticks(yr[0], yr[1], 4);
  labels(yt).forEach((text, i) => {
    ctx.fillRect(box.x - 4, sy(yt[i]), 4, 1);
    ctx.fillText(text, box.x - 6, sy(yt[i]));
  });
  ctx.save();
  ctx.translate(12, box.y + box.h / 2);
  ctx.rotate(-Math.PI / 2);
  ctx.textAlign = "center";
  ctx.fillText(yLabel, 0, 0);
  ctx.restore();
  ctx.textAlign = "left";
  ctx.textBaseline = "alphabetic";
  return { sx, sy };
}

/** Height profile: series [{label, values: Float32Array, dashed}] over distances (µm). */
export function drawProfile(canvas, distances, series) {
  const { ctx, w, h } = fitCanvas(canvas);
  if (!distances.length) return;
  let lo = Infinity;
  let hi = -Infinity;
  for (const s of series) for (const v of s.values) if (Number.isFinite(v)) {
    lo = Math.min(lo, v);
    hi = Math.max(hi, v);
  }
  if (!Number.isFinite(lo)) return;
  const pad = (hi - lo) * 0.08 || 0.5;
  const box = { x: 54, y: 10, w: w - 64, h: h - 52 };
  const xr = [0, distances[distances.length - 1] || 1];
  const { sx, sy } = axes(ctx, box, xr, [lo - pad, hi + pad], "distance along the line (µm)",
    "height (µm)");
  series.forEach((s, i) => {
    ctx.strokeStyle = i === 0 ? PRED : TRUE;
    ctx.lineWidth = 2;
    ctx.setLineDash(s.dashed ? [6, 4] : []);
    ctx.beginPath();
    distances.forEach((d, k) => (k ? ctx.lineTo(sx(d), sy(s.values[k])) : ctx.moveTo(sx(d),
      sy(s.values[k]))));
    ctx.stroke();
    ctx.setLineDash([]);
    ctx.fillStyle = ctx.strokeStyle;
    ctx.fillRect(box.x + 10 + i * 120, box.y + 8, 18, 3);
    ctx.fillStyle = INK;
    ctx.fillText(s.label, box.x + 32 + i * 120, box.y + 13);
  });
  ctx.lineWidth = 1;
}
