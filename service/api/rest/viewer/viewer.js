// The celldepth viewer page: wiring of the controls, the API calls and the panels.
// Everything it knows about the service comes from GET /openapi.json, GET /v1/model,
// POST /v1/complete and POST /v1/plan (and GET /viewer/examples for the bundled inputs).

import { ApiError, formEnum, getJson, postForm } from "./api.js";
import { classify, loadImage, loadTruth, parseContacts } from "./inputs.js";
import { MapView } from "./maps.js";
import { drawColorbar } from "./plots.js";
import {
  hover, lineFromInputs, setLine, showError, showResult, surface, updateButtons,
} from "./results.js";
import { $, redrawOverlays, scene, setSize, state, views } from "./state.js";
import { encodeNpy } from "./tiff.js";
import { panFrom, refreshViews, wireToolbar, zoomBy } from "./toolbar.js";
import { problemBox, saveBlob, setBusy, status, targetsCsv } from "./ui.js";

const PLAN_COUNT = "300"; // the count field's default (index.html), as in the README

const handlers = {
  hover: (x, y) => hover(x, y),
  leave: () => { scene.cursor = null; redrawOverlays(); },
  line: (line) => setLine(line),
  redrawAll: () => redrawOverlays(),
  pan: (start, du, dv) => panFrom(start, du, dv),
  zoom: (factor, u, v) => zoomBy(factor, u, v),
};

async function setImage(blob, name) {
  const shown = await loadImage(blob, name);
  state.image = { blob, name };
  Object.assign(state, { result: null, depth: null, uncertainty: null, error: null });
  Object.assign(scene, { targets: null, line: null, cursor: null });
  setSize(shown.width, shown.height); // an image of another size is shown whole
  if (shown.source) views.image.showImage(shown.source, shown.width, shown.height);
  else views.image.clear();
  for (const k of ["height", "uncertainty", "error"]) views[k].clear();
  $("panel-uncertainty").hidden = true;
  $("panel-error").hidden = true;
  $("image-note").textContent = `${name}: ${shown.note}`;
  refreshViews();
  updateButtons();
}

async function setContacts(blob, name) {
  state.contacts = { blob, name };
  scene.contacts = parseContacts(await blob.text());
  const hs = scene.contacts.map((c) => c.height_um);
  scene.contactRange = hs.length ? [Math.min(...hs), Math.max(...hs)] : [0, 1];
  drawColorbar($("contacts-bar"), "viridis", ...scene.contactRange);
  $("files-note").textContent = `${name}: ${scene.contacts.length} contacts read for display`;
  redrawOverlays();
}

async function setTruth(blob, name) {
  try {
    state.truth = { ...(await loadTruth(blob, name)), name };
  } catch (err) {
    state.truth = null;
    $("files-note").textContent = `${name}: not a usable true height map (${err.message})`;
    return;
  }
  showError();
}

async function takeFile(file, role) {
  const kind = role || (await classify(file));
  if (kind === "image") await setImage(file, file.name);
  else if (kind === "contacts") await setContacts(file, file.name);
  else await setTruth(file, file.name);
}

function formFor() {
  const form = new FormData();
  form.append("image", state.image.blob, state.image.name);
  form.append("contacts", state.contacts.blob, state.contacts.name);
  const size = $("pixel-size").value.trim();
  if (size) form.append("pixel_size_um", size);
  if ($("method").value) form.append("method", $("method").value);
  if ($("tta").value) form.append("tta", $("tta").value);
  return form;
}

async function complete() {
  if (!state.image || !state.contacts) {
    status("Pick an image and a contacts file first (or run the example).");
    return;
  }
  await guarded("Computing the height map…", async () => {
    const form = formFor();
    const t0 = performance.now();
    const body = await (await postForm("/v1/complete", form)).json();
    state.lastForm = form;
    showResult(body, performance.now() - t0);
  });
}

async function plan() {
  if (!state.image) {
    status("Pick an image first (or run the example).");
    return;
  }
  await guarded("Planning targets…", async () => {
    const form = new FormData();
    form.append("image", state.image.blob, state.image.name);
    form.append("strategy", $("strategy").value);
    form.append("count", $("count").value || PLAN_COUNT);
    const size = $("pixel-size").value.trim();
    if (size) form.append("pixel_size_um", size);
    if (state.contacts) form.append("contacts", state.contacts.blob, state.contacts.name);
    const body = await (await postForm("/v1/plan", form)).json();
    scene.targets = body.targets;
    state.plan = body;
    redrawOverlays();
    updateButtons();
    status(`${body.count} targets (${body.strategy}) · request ${body.request_id}`);
  });
}

async function guarded(message, work) {
  problemBox(null);
  setBusy(true);
  status(message);
  try {
    await work();
    document.body.dataset.state = "done";
  } catch (err) {
    problemBox(err instanceof ApiError ? err : new ApiError(0, "Failed", err.message));
    status("The request failed; see the message above.");
    document.body.dataset.state = "error";
  } finally {
    setBusy(false);
  }
}

async function downloadTiff() {
  await guarded("Fetching the TIFF…", async () => {
    const res = await postForm("/v1/complete", state.lastForm, "image/tiff");
    saveBlob(await res.blob(), `${baseName()}-height.tif`);
    status("Saved the height map as float32 TIFF (µm).");
  });
}

const baseName = () => (state.image ? state.image.name.replace(/\.[^.]+$/, "") : "celldepth");

async function runExample() {
  const ex = state.examples.find((e) => e.name === $("example").value);
  if (!ex) return;
  await guarded(`Loading the ${ex.name} example…`, async () => {
    const get = async (file) => {
      const res = await fetch(`/viewer/examples/${encodeURIComponent(file)}`);
      if (!res.ok) throw new ApiError(res.status, "Example missing", `${file}: HTTP ${res.status}`);
      return res.blob();
    };
    await setImage(await get(ex.image), ex.image);
    await setContacts(await get(ex.contacts), ex.contacts);
    state.truth = null;
    if (ex.truth) await setTruth(await get(ex.truth), ex.truth);
    if (ex.pixel_size_um || state.examplePixelSize) {
      $("pixel-size").value = ex.pixel_size_um || state.examplePixelSize;
    }
  });
  if (document.body.dataset.state !== "error") await complete();
}

async function loadMeta() {
  const openapi = await (await fetch("/openapi.json")).json().catch(() => ({}));
  fillSelect($("method"), formEnum(openapi, "/v1/complete", "method"), true);
  fillSelect($("tta"), formEnum(openapi, "/v1/complete", "tta"), true);
  fillSelect($("strategy"), formEnum(openapi, "/v1/plan", "strategy") || ["regions"], false);
  const listing = await (await fetch("/viewer/examples")).json().catch(() => ({ examples: [] }));
  state.examples = listing.examples || [];
  state.examplePixelSize = listing.pixel_size_um;
  fillSelect($("example"), state.examples.map((e) => e.name), false);
  $("run-example").disabled = !state.examples.length;
  $("example-note").textContent = state.examples.length
    ? "Runs the image, its contacts and its true height map."
    : "This server has no bundled examples (they ship with a source checkout).";
  try {
    const model = await getJson("/v1/model");
    state.model = model;
    $("model-info").textContent = `model ${model.name} ${model.version} · default method ` +
      `${model.default_method}${model.network_available ? "" : " (no network model)"} · tta ` +
      `${model.default_tta} · ${model.pixel_size_um} µm/px`;
    $("pixel-size").placeholder = `server default ${model.pixel_size_um}`;
    $("method").options[0].textContent = `server default (${model.default_method})`;
    $("tta").options[0].textContent = `server default (${model.default_tta})`;
    for (const o of $("method").options) o.disabled = !!o.value && !model.methods.includes(o.value);
  } catch (err) {
    $("model-info").textContent = "model information unavailable";
    problemBox(err instanceof ApiError ? err : new ApiError(0, "Failed", err.message));
  }
}

function fillSelect(select, values, keepFirst) {
  if (!values) return;
  while (select.options.length > (keepFirst ? 1 : 0)) select.remove(select.options.length - 1);
  for (const v of values) select.add(new Option(v, v));
}

function wire() {
  for (const k of ["image", "height", "uncertainty", "error"]) {
    views[k] = new MapView($(`panel-${k}`), scene, handlers);
  }
  wireToolbar();
  $("controls").addEventListener("submit", (e) => { e.preventDefault(); complete(); });
  $("run-example").addEventListener("click", runExample);
  $("plan").addEventListener("click", plan);
  $("draw-profile").addEventListener("click", lineFromInputs);
  $("dl-tiff").addEventListener("click", downloadTiff);
  $("dl-npy").addEventListener("click", () => saveBlob(encodeNpy(state.depth, scene.width,
    scene.height), `${baseName()}-height.npy`));
  $("dl-targets").addEventListener("click", () => saveBlob(targetsCsv(scene.targets),
    `${baseName()}-targets.csv`));
  for (const [id, role] of [["image-file", "image"], ["contacts-file", "contacts"],
    ["truth-file", "truth"]]) {
    $(id).addEventListener("change", (e) => e.target.files[0] && takeFile(e.target.files[0], role));
  }
  $("toggle-3d").addEventListener("click", (e) => {
    const on = e.target.getAttribute("aria-pressed") !== "true";
    e.target.setAttribute("aria-pressed", String(on));
    e.target.textContent = on ? "Hide" : "Show";
    $("surface-box").hidden = !on;
    if (on) surface();
  });
  for (const id of ["azimuth", "elevation", "exaggeration"]) $(id).addEventListener("input", surface);
  const drop = $("drop");
  document.addEventListener("dragover", (e) => { e.preventDefault(); drop.classList.add("over"); });
  document.addEventListener("dragleave", () => drop.classList.remove("over"));
  document.addEventListener("drop", async (e) => {
    e.preventDefault();
    drop.classList.remove("over");
    for (const f of e.dataTransfer.files) await takeFile(f, null);
  });
  new ResizeObserver(() => {
    refreshViews();
    if (state.profile) setLine(state.profile.line);
    if (!$("surface-box").hidden) surface();
  }).observe(document.querySelector(".panels"));
}

wire();
loadMeta().finally(() => { document.body.dataset.state = "ready"; });
