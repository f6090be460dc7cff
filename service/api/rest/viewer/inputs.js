// Reading what the user drops or picks: the image for display, the contacts for the overlay
// (the server parses and checks them itself), and a float32 true height map (TIFF or .npy).

import { decodeNpy, decodeTiff } from "./tiff.js";

const TIFF = /\.tiff?$/i;

/** What a dropped file is: "contacts" (.csv/.json), "truth" (.npy, float TIFF) or "image". */
export async function classify(file) {
  const name = file.name.toLowerCase();
  if (name.endsWith(".csv") || name.endsWith(".json")) return "contacts";
  if (name.endsWith(".npy")) return "truth";
  if (TIFF.test(name)) {
    try {
      const t = await decodeTiff(await file.arrayBuffer());
      return t.kind === "float" ? "truth" : "image";
    } catch (_) {
      return "image"; // let the server judge it
    }
  }
  return "image";
}

function stretch(data, samples, n) {
  let lo = Infinity;
  let hi = -Infinity;
  for (let i = 0; i < n * samples; i++) {
    lo = Math.min(lo, data[i]);
    hi = Math.max(hi, data[i]);
  }
  return [lo, hi > lo ? 255 / (hi - lo) : 1];
}

/** ImageData of a decoded TIFF (grey or RGB, any depth), min-max stretched to 8 bits. */
function tiffToImageData(t) {
  const n = t.width * t.height;
  const img = new ImageData(t.width, t.height);
  const [lo, k] = t.bits === 8 && t.kind === "uint" ? [0, 1] : stretch(t.data, t.samples, n);
  for (let i = 0; i < n; i++) {
    for (let c = 0; c < 3; c++) {
      const v = t.data[i * t.samples + (t.samples >= 3 ? c : 0)];
      img.data[i * 4 + c] = Math.round((v - lo) * k);
    }
    img.data[i * 4 + 3] = 255;
  }
  return img;
}

/** {source (ImageBitmap|ImageData), width, height, note} to display an image file. */
export async function loadImage(blob, name) {
  if (TIFF.test(name) || blob.type === "image/tiff") {
    try {
      const t = await decodeTiff(await blob.arrayBuffer());
      return { source: tiffToImageData(t), width: t.width, height: t.height,
        note: `TIFF ${t.width}×${t.height}, ${t.samples} × ${t.bits}-bit ${t.kind}` +
          (t.bits === 8 && t.kind === "uint" ? "" : " (display stretched to 8 bits)") };
    } catch (err) {
      return { source: null, width: 0, height: 0,
        note: `cannot preview this TIFF here (${err.message}); the server still reads it` };
    }
  }
  try {
    const bitmap = await createImageBitmap(blob);
    return { source: bitmap, width: bitmap.width, height: bitmap.height,
      note: `${bitmap.width}×${bitmap.height} pixels` };
  } catch (_) {
    return { source: null, width: 0, height: 0,
      note: "the browser cannot preview this image; the server still reads it" };
  }
}

function csvContacts(text) {
  const lines = text.split(/\r?\n/).filter((l) => l.trim());
  const head = (lines.shift() || "").split(",").map((s) => s.trim().toLowerCase());
  const [ix, iy, ih, ik] = ["x", "y", "height_um", "kind"].map((k) => head.indexOf(k));
  return lines.map((l) => {
    const f = l.split(",");
    return { x: Number(f[ix]), y: Number(f[iy]), height_um: Number(f[ih]),
      kind: ik >= 0 ? (f[ik] || "").trim() : "unknown" };
  });
}

/** The contacts of a CSV/JSON text for display: [{x, y, height_um, kind}], finite rows only. */
export function parseContacts(text) {
  let rows = [];
  try {
    const data = JSON.parse(text);
    rows = Array.isArray(data) ? data : [];
  } catch (_) {
    rows = csvContacts(text);
  }
  return rows.filter((c) => c && [c.x, c.y, c.height_um].every((v) => Number.isFinite(
    typeof v === "string" ? Number(v) : v))).map((c) => ({ x: Number(c.x), y: Number(c.y),
    height_um: Number(c.height_um), kind: c.kind || "unknown" }));
}

/** {data: Float32Array, width, height} of a true height map (float TIFF or .npy), µm. */
export async function loadTruth(blob, name) {
  const buffer = await blob.arrayBuffer();
  if (name.toLowerCase().endsWith(".npy")) return decodeNpy(buffer);
  const t = await decodeTiff(buffer);
  if (t.samples !== 1) throw new Error("the true height map must have one channel");
  return { data: Float32Array.from(t.data), width: t.width, height: t.height };
}
