// The page's shared state: the scene the overlays draw, the maps and answers, the map views.
// window.celldepthViewer exposes it (maps as Float32Array, targets, …) for scripts and tests.

import { LUTS } from "./colormaps.js";
import { fitView } from "./zoom.js";

export const $ = (id) => document.getElementById(id);
/** view: the zoom and pan all map panels share (zoom.js); tool: what a drag does. */
export const scene = { width: 0, height: 0, contacts: null, contactRange: [0, 1], targets: null,
  line: null, cursor: null, pixelSizeUm: 0, view: fitView(0, 0), tool: "pan" };
export const state = { scene, image: null, contacts: null, truth: null, result: null, depth: null,
  uncertainty: null, error: null, model: null, examples: [], lastForm: null, profile: null,
  luts: LUTS };
window.celldepthViewer = state;

/** name -> MapView of the panels (image, height, uncertainty, error). */
export const views = {};

/** Redraw every panel's overlay from the scene. */
export function redrawOverlays() {
  for (const v of Object.values(views)) v.redraw();
}

/** Redraw every panel: its zoomed raster and its overlay. */
export function redrawViews() {
  for (const v of Object.values(views)) v.draw();
}

/** Set the image size the panels show; a new size shows the whole image again. */
export function setSize(width, height) {
  if (width !== scene.width || height !== scene.height) scene.view = fitView(width, height);
  scene.width = width;
  scene.height = height;
}
