// Small readers for the raster files the page opens: baseline TIFF (first image, strips,
// uncompressed / Deflate / LZW, predictor 1 or 2; 8/16/32-bit unsigned integer or 32/64-bit
// float samples, grey or RGB, chunky) and NumPy .npy (2-D, float32/float64/uint8/uint16,
// C order); and a .npy writer for float32 maps. No tiles, no JPEG-in-TIFF.

const TAG = {
  width: 256, height: 257, bits: 258, compression: 259, photometric: 262, offsets: 273,
  samples: 277, rowsPerStrip: 278, counts: 279, planar: 284, predictor: 317, tileWidth: 322,
  format: 339,
};
const TYPE_SIZE = { 1: 1, 2: 1, 3: 2, 4: 4, 5: 8, 6: 1, 7: 1, 8: 2, 9: 4, 10: 8, 11: 4, 12: 8 };

function readTags(view, little) {
  const ifd = view.getUint32(4, little);
  const n = view.getUint16(ifd, little);
  const tags = {};
  for (let i = 0; i < n; i++) {
    const e = ifd + 2 + i * 12;
    const tag = view.getUint16(e, little);
    const type = view.getUint16(e + 2, little);
    const count = view.getUint32(e + 4, little);
    const size = (TYPE_SIZE[type] || 1) * count;
    const at = size <= 4 ? e + 8 : view.getUint32(e + 8, little);
    const values = [];
    for (let k = 0; k < Math.min(count, 1 << 20); k++) {
      if (type === 3) values.push(view.getUint16(at + k * 2, little));
      else if (type === 4) values.push(view.getUint32(at + k * 4, little));
      else if (type === 1 || type === 7) values.push(view.getUint8(at + k));
      else break;
    }
    tags[tag] = values;
  }
  return tags;
}

async function inflate(bytes) {
  const stream = new Blob([bytes]).stream().pipeThrough(new DecompressionStream("deflate"));
  return new Uint8Array(await new Response(stream).arrayBuffer());
}

function unLzw(src) {
  const out = [];
  let dict = [];
  let bitPos = 0;
  let width = 9;
  let prev = null;
  const reset = () => {
    dict = [];
    for (let i = 0; i < 256; i++) dict.push([i]);
    dict.push(null, null);
    width = 9;
    prev = null;
  };
  reset();
  while ((bitPos + width) <= src.length * 8) {
    let code = 0;
    for (let b = 0; b < width; b++, bitPos++) {
      code = (code << 1) | ((src[bitPos >> 3] >> (7 - (bitPos & 7))) & 1);
    }
    if (code === 256) { reset(); continue; }
    if (code === 257) break;
    let entry = code < dict.length ? dict[code] : null;
    if (entry === null) entry = prev.concat([prev[0]]);
    for (const v of entry) out.push(v);
    if (prev !== null) dict.push(prev.concat([entry[0]]));
    prev = entry;
    if (dict.length + 1 >= (1 << width) && width < 12) width++;
  }
  return new Uint8Array(out);
}

/** Decode the first image of a TIFF: {width, height, samples, kind: "float"|"uint", bits, data}. */
export async function decodeTiff(buffer) {
  const view = new DataView(buffer);
  const order = view.getUint16(0, false);
  if (order !== 0x4949 && order !== 0x4d4d) throw new Error("not a TIFF file");
  const little = order === 0x4949;
  if (view.getUint16(2, little) !== 42) throw new Error("BigTIFF or not a TIFF file");
  const t = readTags(view, little);
  const one = (tag, dflt) => (t[tag] ? t[tag][0] : dflt);
  const width = one(TAG.width, 0);
  const height = one(TAG.height, 0);
  const samples = one(TAG.samples, 1);
  const bits = one(TAG.bits, 1);
  const kind = one(TAG.format, 1) === 3 ? "float" : "uint";
  const compression = one(TAG.compression, 1);
  const predictor = one(TAG.predictor, 1);
  if (t[TAG.tileWidth]) throw new Error("tiled TIFF is not supported here");
  if (one(TAG.planar, 1) !== 1 && samples > 1) throw new Error("planar TIFF is not supported");
  if (![1, 5, 8, 32946].includes(compression)) {
    throw new Error(`TIFF compression ${compression} is not supported here`);
  }
  if (predictor === 3) throw new Error("TIFF floating-point predictor is not supported here");
  const rowBytes = width * samples * (bits / 8);
  const raw = new Uint8Array(rowBytes * height);
  const offsets = t[TAG.offsets] || [];
  const counts = t[TAG.counts] || [];
  let filled = 0;
  for (let s = 0; s < offsets.length; s++) {
    let strip = new Uint8Array(buffer, offsets[s], counts[s]);
    if (compression === 8 || compression === 32946) strip = await inflate(strip);
    else if (compression === 5) strip = unLzw(strip);
    const n = Math.min(strip.length, raw.length - filled);
    raw.set(strip.subarray(0, n), filled);
    filled += n;
  }
  const data = typedSamples(raw.buffer, bits, kind, little, width * height * samples);
  if (predictor === 2) undoHorizontal(data, width, height, samples);
  return { width, height, samples, kind, bits, data };
}

function typedSamples(buffer, bits, kind, little, n) {
  const view = new DataView(buffer);
  const size = bits / 8;
  const Out = { "float32": Float32Array, "float64": Float64Array, "uint8": Uint8Array,
    "uint16": Uint16Array, "uint32": Uint32Array }[kind + bits];
  if (!Out) throw new Error(`${bits}-bit ${kind} TIFF samples are not supported here`);
  const out = new Out(n);
  const get = { 1: (o) => view.getUint8(o), 2: (o) => view.getUint16(o, little),
    4: kind === "float" ? (o) => view.getFloat32(o, little) : (o) => view.getUint32(o, little),
    8: (o) => view.getFloat64(o, little) }[size];
  for (let i = 0; i < n; i++) out[i] = get(i * size);
  return out;
}

function undoHorizontal(data, width, height, samples) {
  for (let y = 0; y < height; y++) {
    const row = y * width * samples;
    for (let i = samples; i < width * samples; i++) data[row + i] += data[row + i - samples];
  }
}

/** Parse a 2-D .npy: {width, height, data: Float32Array} (any supported dtype -> float32). */
export function decodeNpy(buffer) {
  const bytes = new Uint8Array(buffer);
  const magic = String.fromCharCode(...bytes.subarray(1, 6));
  if (bytes[0] !== 0x93 || magic !== "NUMPY") throw new Error("not a .npy file");
  const view = new DataView(buffer);
  const major = bytes[6];
  const headerLen = major === 1 ? view.getUint16(8, true) : view.getUint32(8, true);
  const start = major === 1 ? 10 : 12;
  const header = new TextDecoder().decode(bytes.subarray(start, start + headerLen));
  const descr = /'descr':\s*'([^']+)'/.exec(header);
  const shape = /'shape':\s*\(([^)]*)\)/.exec(header);
  if (!descr || !shape || /'fortran_order':\s*True/.test(header)) {
    throw new Error(".npy must be a C-order array");
  }
  const dims = shape[1].split(",").map((s) => s.trim()).filter(Boolean).map(Number);
  if (dims.length !== 2) throw new Error(`.npy must be 2-D (height, width), got (${shape[1]})`);
  const [height, width] = dims;
  const code = descr[1].replace("=", "<").replace("|", "<");
  const size = { "<f4": 4, "<f8": 8, "<u1": 1, "<u2": 2, ">f4": 4, ">f8": 8 }[code];
  if (!size) throw new Error(`.npy dtype ${descr[1]} is not supported here`);
  const little = !code.startsWith(">");
  const kind = code[1] === "f" ? "float" : "uint";
  const raw = buffer.slice(start + headerLen, start + headerLen + width * height * size);
  return { width, height, data: Float32Array.from(typedSamples(raw, size * 8, kind, little,
    width * height)) };
}

/** A .npy (version 1.0) file of a row-major float32 (height, width) map, as a Blob. */
export function encodeNpy(data, width, height) {
  let header = `{'descr': '<f4', 'fortran_order': False, 'shape': (${height}, ${width}), }`;
  const total = 10 + header.length + 1;
  header += " ".repeat((64 - (total % 64)) % 64) + "\n";
  const head = new Uint8Array(10 + header.length);
  head.set([0x93, 78, 85, 77, 80, 89, 1, 0]);
  new DataView(head.buffer).setUint16(8, header.length, true);
  head.set(new TextEncoder().encode(header), 10);
  const body = new Float32Array(data); // little-endian on every platform a browser runs on
  return new Blob([head, body.buffer], { type: "application/x-npy" });
}
