// Display range of a map panel: the values its colour mapping spans (min shown darkest, max
// brightest, values outside clamped). An image's values are its 8-bit levels (0-255); a float
// map's are µm. "Auto" saturates AUTO_TAIL of the values at each end, like ImageJ's "Auto";
// "Reset" goes back to the image as decoded (0-255) or to the map's full range.

export const AUTO_TAIL = 0.005;

/** The value at rank floor(q * (n - 1)) of the sorted finite values of a Float32Array. */
export function quantiles(data, qs) {
  const finite = Float32Array.from(data.filter((v) => Number.isFinite(v))).sort();
  if (!finite.length) return qs.map(() => NaN);
  return qs.map((q) => finite[Math.floor(q * (finite.length - 1))]);
}

/** The same of the R, G and B samples of an ImageData (0-255 levels), by histogram. */
export function levelQuantiles(image, qs) {
  const counts = new Float64Array(256);
  const px = image.data;
  for (let i = 0; i < px.length; i += 4) {
    counts[px[i]] += 1;
    counts[px[i + 1]] += 1;
    counts[px[i + 2]] += 1;
  }
  const n = (px.length / 4) * 3;
  return qs.map((q) => {
    const rank = Math.floor(q * (n - 1));
    let seen = 0;
    for (let level = 0; level < 256; level++) {
      seen += counts[level];
      if (seen > rank) return level;
    }
    return 255;
  });
}

/** ImageData of `image` with levels [lo, hi] stretched linearly to [0, 255] (clamped). */
export function stretchLevels(image, lo, hi) {
  const out = new ImageData(image.width, image.height);
  const lut = new Uint8ClampedArray(256);
  for (let v = 0; v < 256; v++) lut[v] = Math.round(((v - lo) / (hi - lo)) * 255);
  const src = image.data;
  const dst = out.data;
  for (let i = 0; i < src.length; i += 4) {
    dst[i] = lut[src[i]];
    dst[i + 1] = lut[src[i + 1]];
    dst[i + 2] = lut[src[i + 2]];
    dst[i + 3] = src[i + 3];
  }
  return out;
}

function field(label, id, name) {
  const wrap = document.createElement("label");
  const input = document.createElement("input");
  input.type = "number";
  input.step = "any";
  input.id = id;
  input.setAttribute("aria-label", name);
  wrap.append(label, input);
  return [wrap, input];
}

function button(text, id, title) {
  const b = document.createElement("button");
  b.type = "button";
  b.id = id;
  b.textContent = text;
  b.title = title;
  return b;
}

/**
 * The display-range controls of a panel (ids KIND-lo, KIND-hi, KIND-auto, KIND-reset) in
 * `container`; they call on.set(lo, hi), on.auto() and on.reset(). `unit` names the values
 * (`shown`: beside the fields, "" for none); show(lo, hi), returned, writes a range into the
 * fields with `digits` decimals (NaN: empty).
 */
export function rangeControls(container, kind, { unit, shown, digits }, on) {
  const [loLabel, lo] = field("min", `${kind}-lo`, `${kind} display minimum (${unit})`);
  const [hiLabel, hi] = field("max", `${kind}-hi`, `${kind} display maximum (${unit})`);
  const auto = button("Auto", `${kind}-auto`, `saturate ${AUTO_TAIL * 100} % at each end`);
  const reset = button("Reset", `${kind}-reset`, "the full range");
  const units = document.createElement("span");
  units.textContent = shown;
  container.setAttribute("role", "group");
  container.setAttribute("aria-label", `${kind} display range (${unit})`);
  container.title = "Display range: the values the colours span";
  container.replaceChildren(loLabel, hiLabel, units, auto, reset);
  const apply = () => {
    const [a, b] = [Number(lo.value), Number(hi.value)];
    const ok = lo.value !== "" && hi.value !== "" && Number.isFinite(a) && Number.isFinite(b) &&
      b > a;
    for (const input of [lo, hi]) input.setAttribute("aria-invalid", String(!ok));
    if (ok) on.set(a, b);
  };
  lo.addEventListener("change", apply);
  hi.addEventListener("change", apply);
  auto.addEventListener("click", () => on.auto());
  reset.addEventListener("click", () => on.reset());
  return (a, b) => {
    lo.value = Number.isFinite(a) ? a.toFixed(digits) : "";
    hi.value = Number.isFinite(b) ? b.toFixed(digits) : "";
    for (const input of [lo, hi]) input.setAttribute("aria-invalid", "false");
  };
}
