// The bar above the maps: zoom (out, in, fit, 1:1 and the zoom in % of 1:1), what a drag on
// a map does (pan, or draw the profile line; Shift swaps them) and the downloads.

import { $, redrawViews, scene, views } from "./state.js";
import { clampView, fitView, oneToOneZoom, zoomAbout, zoomLimits } from "./zoom.js";

const STEP = 2;

// All map panels are one grid column wide; the image panel is always shown.
const boxWidth = () => views.image.overlay.getBoundingClientRect().width;

function showZoom() {
  const pct = scene.width ? (100 * scene.view.zoom) / oneToOneZoom(scene.width, boxWidth()) : 0;
  $("zoom-level").textContent = scene.width ? `${pct.toPrecision(3)} %` : "";
  $("zoom-level").dataset.zoom = String(scene.view.zoom);
}

/** Show `view` (kept on the image) in every panel. */
export function setView(view) {
  scene.view = clampView(view, scene.width, scene.height);
  redrawViews();
  showZoom();
}

/** Zoom by `factor` about canvas point (u, v) (default: the centre of the panels). */
export function zoomBy(factor, u = scene.view.cx, v = scene.view.cy) {
  if (!scene.width) return;
  setView(zoomAbout(scene.view, factor, u, v, zoomLimits(scene.width, boxWidth())));
}

/** Pan by (du, dv) image pixels from `start`. */
export function panFrom(start, du, dv) {
  setView({ zoom: start.zoom, cx: start.cx - du, cy: start.cy - dv });
}

function setTool(tool) {
  scene.tool = tool;
  document.body.dataset.tool = tool;
  for (const t of ["pan", "line"]) $(`tool-${t}`).setAttribute("aria-pressed", String(t === tool));
}

export function wireToolbar() {
  $("zoom-in").addEventListener("click", () => zoomBy(STEP));
  $("zoom-out").addEventListener("click", () => zoomBy(1 / STEP));
  $("zoom-fit").addEventListener("click", () => setView(fitView(scene.width, scene.height)));
  $("zoom-1").addEventListener("click", () => scene.width &&
    setView({ ...scene.view, zoom: oneToOneZoom(scene.width, boxWidth()) }));
  $("tool-pan").addEventListener("click", () => setTool("pan"));
  $("tool-line").addEventListener("click", () => setTool("line"));
  setTool(scene.tool);
  showZoom();
}

/** After a new image or a resize: redraw and show the zoom. */
export function refreshViews() {
  redrawViews();
  showZoom();
}
