// A 3-D view of the height map on a 2-D canvas: the map, subsampled to about 72 × 72 cells,
// rotated (azimuth about the vertical, then elevation), projected orthographically, fitted to
// the canvas and painted back to front (painter's algorithm) in viridis by height.

import { cssColor } from "./colormaps.js";
import { INK, fitCanvas, fmt } from "./plots.js";

const CELLS = 72;
const MARGIN = 34;

/** Orthographic projection of world (x, y, z) µm: [right, down, depth] (unscaled). */
function projector(map, view) {
  const az = (view.azimuth * Math.PI) / 180;
  const el = (view.elevation * Math.PI) / 180;
  const cx = (map.width * map.pixelSizeUm) / 2;
  const cy = (map.height * map.pixelSizeUm) / 2;
  return (x, y, z) => {
    const rx = (x - cx) * Math.cos(az) - (y - cy) * Math.sin(az);
    const ry = (x - cx) * Math.sin(az) + (y - cy) * Math.cos(az);
    const zz = (z - map.lo) * view.exaggeration;
    return [rx, ry * Math.sin(el) - zz * Math.cos(el), ry * Math.cos(el) + zz * Math.sin(el)];
  };
}

function grid(map, project) {
  const { data, width, height, pixelSizeUm, lo } = map;
  const step = Math.max(1, Math.ceil(Math.max(width, height) / CELLS));
  const nx = Math.ceil(width / step);
  const ny = Math.ceil(height / step);
  const pts = [];
  for (let j = 0; j < ny; j++) for (let i = 0; i < nx; i++) {
    const x = Math.min(i * step, width - 1);
    const y = Math.min(j * step, height - 1);
    const z = Number.isFinite(data[y * width + x]) ? data[y * width + x] : lo;
    pts.push([...project(x * pixelSizeUm, y * pixelSizeUm, z), z]);
  }
  const quads = [];
  for (let j = 0; j < ny - 1; j++) for (let i = 0; i < nx - 1; i++) {
    const q = [pts[j * nx + i], pts[j * nx + i + 1], pts[(j + 1) * nx + i + 1],
      pts[(j + 1) * nx + i]];
    quads.push({ q, depth: q[0][2] + q[1][2] + q[2][2] + q[3][2],
      z: (q[0][3] + q[1][3] + q[2][3] + q[3][3]) / 4 });
  }
  return { pts, quads: quads.sort((a, b) => a.depth - b.depth) };
}

/** Draw map {data, width, height, pixelSizeUm, lo, hi} seen from view {azimuth, elevation,
 * exaggeration} (degrees, degrees, height scale factor). */
export function drawSurface(canvas, map, view) {
  const { ctx, w, h } = fitCanvas(canvas);
  const project = projector(map, view);
  const { pts, quads } = grid(map, project);
  const W = map.width * map.pixelSizeUm;
  const H = map.height * map.pixelSizeUm;
  const corners = [[0, 0], [W, 0], [W, H], [0, H]].map(([x, y]) => project(x, y, map.lo));
  const all = pts.concat(corners, [project(0, H, map.hi)]);
  const xs = all.map((p) => p[0]);
  const ys = all.map((p) => p[1]);
  const [x0, x1, y0, y1] = [Math.min(...xs), Math.max(...xs), Math.min(...ys), Math.max(...ys)];
  const s = Math.min((w - 2 * MARGIN) / (x1 - x0 || 1), (h - 2 * MARGIN) / (y1 - y0 || 1));
  const ox = (w - (x1 - x0) * s) / 2 - x0 * s;
  const oy = (h - (y1 - y0) * s) / 2 - y0 * s;
  const at = (p) => [ox + p[0] * s, oy + p[1] * s];
  ctx.lineWidth = 0.5;
  ctx.strokeStyle = "rgba(0,0,0,0.2)";
  for (const { q, z } of quads) {
    ctx.beginPath();
    q.forEach((p, k) => (k ? ctx.lineTo(...at(p)) : ctx.moveTo(...at(p))));
    ctx.closePath();
    ctx.fillStyle = cssColor("viridis", z, map.lo, map.hi);
    ctx.fill();
    ctx.stroke();
  }
  labelAxes(ctx, { at, project, W, H, map, view, w, h });
}

function labelAxes(ctx, { at, project, W, H, map, view, w, h }) {
  const origin = at(project(0, H, map.lo));
  const ends = [
    [at(project(W, H, map.lo)), `x ${fmt(W)} µm`],
    [at(project(0, 0, map.lo)), `y ${fmt(H)} µm`],
    [at(project(0, H, map.hi)), ""],
  ];
  ctx.strokeStyle = INK;
  ctx.fillStyle = INK;
  ctx.lineWidth = 1.5;
  ctx.font = "12px system-ui, sans-serif";
  for (const [end, text] of ends) {
    ctx.beginPath();
    ctx.moveTo(...origin);
    ctx.lineTo(...end);
    ctx.stroke();
    const dx = end[0] - origin[0];
    const dy = end[1] - origin[1];
    const len = Math.hypot(dx, dy) || 1;
    const tw = ctx.measureText(text).width;
    const lx = Math.max(2, Math.min(w - tw - 2, end[0] + (dx / len) * 8 - (dx < 0 ? tw : 0)));
    const ly = Math.max(12, Math.min(h - 4, end[1] + (dy / len) * 12 + 4));
    ctx.fillText(text, lx, ly);
  }
  ctx.fillText(`height ${fmt(map.lo)}–${fmt(map.hi)} µm, drawn × ${view.exaggeration}`, 4, 14);
}
