// What the page shows of an answer: the height map and its colour bar, the uncertainty (when
// the answer has one), the error against a true map, the hover read-out, the profile, 3-D.

import { floatsOfBase64 } from "./api.js";
import { finiteRange } from "./colormaps.js";
import { profile } from "./maps.js";
import { drawColorbar, drawProfile } from "./plots.js";
import { $, redrawOverlays, scene, setSize, state, views } from "./state.js";
import { drawSurface } from "./surface.js";
import { refreshViews } from "./toolbar.js";
import { readoutText, selfCheckText, status } from "./ui.js";

/** Show the values at pixel (x, y) in the read-out (text and data-* attributes). */
export function hover(x, y) {
  scene.cursor = [x, y];
  redrawOverlays();
  const at = (m) => (m ? m[y * scene.width + x] : undefined);
  const values = { x, y, height: at(state.depth), uncertainty: at(state.uncertainty),
    truth: state.truth && state.error ? at(state.truth.data) : undefined };
  const out = $("readout");
  out.textContent = readoutText(values);
  for (const [k, v] of Object.entries(values)) {
    if (v === undefined) delete out.dataset[k];
    else out.dataset[k] = String(v);
  }
}

/** Show a /v1/complete JSON answer (fetched in `ms` milliseconds). */
export function showResult(body, ms) {
  const { width, height } = body;
  state.result = body;
  state.depth = floatsOfBase64(body.depth_b64);
  state.uncertainty = body.uncertainty_b64 ? floatsOfBase64(body.uncertainty_b64) : null;
  setSize(width, height);
  scene.pixelSizeUm = body.pixel_size_um;
  state.range = finiteRange(state.depth);
  views.height.showFloat(state.depth, width, height, "viridis", ...state.range);
  scene.contactRange = state.range;
  drawColorbar($("contacts-bar"), "viridis", ...state.range);
  $("panel-uncertainty").hidden = !state.uncertainty;
  if (state.uncertainty) {
    const r = finiteRange(state.uncertainty);
    views.uncertainty.showFloat(state.uncertainty, width, height, "cividis", ...r);
  }
  const engine = Object.values(body.timings_ms || {}).reduce((a, b) => a + b, 0);
  $("height-note").textContent = `${width}×${height} px at ${body.pixel_size_um} µm/px · ` +
    `${body.method}, tta ${body.tta} · ${body.contacts_used} contacts used` +
    (body.contacts_merged ? ` (${body.contacts_merged} merged)` : "");
  const check = $("self-check-note");
  check.textContent = selfCheckText(body);
  check.dataset.status = (body.self_check || {}).status || "off";
  if (body.heldout_mae_um !== null && body.heldout_mae_um !== undefined) {
    check.dataset.heldout = String(body.heldout_mae_um);
  } else delete check.dataset.heldout;
  const warnings = (body.warnings || []).map((w) => w.message).join("; ");
  status(`Done in ${ms.toFixed(0)} ms (engine ${engine.toFixed(0)} ms) · request ` +
    `${body.request_id}${warnings ? ` · warning: ${warnings}` : ""}`);
  showError();
  if (!scene.line) scene.line = { x0: 0, y0: height >> 1, x1: width - 1, y1: height >> 1 };
  setLine(scene.line);
  refreshViews();
  updateButtons();
  if ($("toggle-3d").getAttribute("aria-pressed") === "true") surface();
  document.body.dataset.result = body.request_id;
}

export function showError() {
  const t = state.truth;
  if (!t || !state.depth) return;
  const panel = $("panel-error");
  panel.hidden = false;
  if (t.width !== scene.width || t.height !== scene.height) {
    state.error = null;
    views.error.clear();
    $("error-note").textContent = `true map is ${t.width}×${t.height}, the height map ` +
      `${scene.width}×${scene.height}: no comparison`;
    return;
  }
  const err = new Float32Array(t.data.length);
  let sum = 0;
  let sq = 0;
  for (let i = 0; i < err.length; i++) {
    const e = state.depth[i] - t.data[i];
    err[i] = Math.abs(e);
    sum += err[i];
    sq += e * e;
  }
  state.error = err;
  const r = finiteRange(err);
  views.error.showFloat(err, t.width, t.height, "cividis", ...r);
  $("error-note").textContent = `${t.name}: MAE ${(sum / err.length).toFixed(3)} µm · RMSE ` +
    `${Math.sqrt(sq / err.length).toFixed(3)} µm · max ${r[1].toFixed(3)} µm`;
}

export function setLine(line) {
  scene.line = line;
  for (const k of ["x0", "y0", "x1", "y1"]) $(`p-${k}`).value = line[k];
  redrawOverlays();
  if (!state.depth) return;
  const maps = [state.depth];
  if (state.error) maps.push(state.truth.data);
  const p = profile(line, maps, scene.width, scene.height, scene.pixelSizeUm || 1);
  state.profile = { line, ...p };
  const series = [{ label: "predicted", values: p.values[0] }];
  if (p.values[1]) series.push({ label: "true", values: p.values[1], dashed: true });
  drawProfile($("profile-canvas"), p.distances, series);
}

export function lineFromInputs() {
  const v = ["x0", "y0", "x1", "y1"].map((k) => Number($(`p-${k}`).value));
  const w = scene.width - 1;
  const h = scene.height - 1;
  if (!scene.width || v.some((n) => !Number.isFinite(n))) return;
  const [x0, y0, x1, y1] = v.map((n, i) => Math.max(0, Math.min(i % 2 ? h : w, Math.round(n))));
  setLine({ x0, y0, x1, y1 });
}

export function surface() {
  if (!state.depth) return;
  drawSurface($("surface-canvas"), { data: state.depth, width: scene.width,
    height: scene.height, pixelSizeUm: scene.pixelSizeUm || 1, lo: state.range[0],
    hi: state.range[1] }, { azimuth: Number($("azimuth").value),
    elevation: Number($("elevation").value), exaggeration: Number($("exaggeration").value) });
}

export function updateButtons() {
  $("dl-tiff").disabled = !state.depth;
  $("dl-npy").disabled = !state.depth;
  $("dl-targets").disabled = !scene.targets;
}
