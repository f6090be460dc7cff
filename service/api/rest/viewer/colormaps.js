// Colour-blind-safe colour maps as 256-entry lookup tables, and helpers that paint float maps.
// viridis (height): van der Walt, Smith & Firing, CC0 (github.com/BIDS/colormap).
// cividis (uncertainty, error): Nuñez, Anderton & Renslow, PLoS ONE 13(7) e0199239 (2018).
// The tables are matplotlib's (_cm_listed.py) rounded to 8 bits; regenerate with
//   python -c "import matplotlib._cm_listed as m; print(''.join('%02x%02x%02x' %
//     tuple(round(c * 255) for c in v) for v in m._viridis_data))"   (and _cividis_data).

const HEX = {
  viridis:
  "44015444025645045745055946075a46085c460a5d460b5e470d60470e61471063471164471365481467481668" +
  "48176948186a481a6c481b6d481c6e481d6f481f70482071482173482374482475482576482677482878482979" +
  "472a7a472c7a472d7b472e7c472f7d46307e46327e46337f463480453581453781453882443983443a83443b84" +
  "433d84433e85423f854240864241864142874144874045884046883f47883f48893e49893e4a893e4c8a3d4d8a" +
  "3d4e8a3c4f8a3c508b3b518b3b528b3a538b3a548c39558c39568c38588c38598c375a8c375b8d365c8d365d8d" +
  "355e8d355f8d34608d34618d33628d33638d32648e32658e31668e31678e31688e30698e306a8e2f6b8e2f6c8e" +
  "2e6d8e2e6e8e2e6f8e2d708e2d718e2c718e2c728e2c738e2b748e2b758e2a768e2a778e2a788e29798e297a8e" +
  "297b8e287c8e287d8e277e8e277f8e27808e26818e26828e26828e25838e25848e25858e24868e24878e23888e" +
  "23898e238a8d228b8d228c8d228d8d218e8d218f8d21908d21918c20928c20928c20938c1f948c1f958b1f968b" +
  "1f978b1f988b1f998a1f9a8a1e9b8a1e9c891e9d891f9e891f9f881fa0881fa1881fa1871fa28720a38620a486" +
  "21a58521a68522a78522a88423a98324aa8325ab8225ac8226ad8127ad8128ae8029af7f2ab07f2cb17e2db27d" +
  "2eb37c2fb47c31b57b32b67a34b67935b77937b87838b9773aba763bbb753dbc743fbc7340bd7242be7144bf70" +
  "46c06f48c16e4ac16d4cc26c4ec36b50c46a52c56954c56856c66758c7655ac8645cc8635ec96260ca6063cb5f" +
  "65cb5e67cc5c69cd5b6ccd5a6ece5870cf5773d05675d05477d1537ad1517cd2507fd34e81d34d84d44b86d549" +
  "89d5488bd6468ed64590d74393d74195d84098d83e9bd93c9dd93ba0da39a2da37a5db36a8db34aadc32addc30" +
  "b0dd2fb2dd2db5de2bb8de29bade28bddf26c0df25c2df23c5e021c8e020cae11fcde11dd0e11cd2e21bd5e21a" +
  "d8e219dae319dde318dfe318e2e418e5e419e7e419eae51aece51befe51cf1e51df4e61ef6e620f8e621fbe723" +
  "fde725",
  cividis:
  "00224e00234f00245100255300255400265600275800285900285b00295d002a5f002a61002b62002c64002c66" +
  "002d68002e6a002e6c002f6d00306f0030700031700031710132710533710833700c34700f3570123570143670" +
  "16377018376f1a386f1c396f1e3a6f203a6f213b6e233c6e243c6e263d6e273e6e293f6e2a3f6d2b406d2d416d" +
  "2e416d2f426d31436d32436d33446d34456c35456c36466c38476c39486c3a486c3b496c3c4a6c3d4a6c3e4b6c" +
  "3f4c6c404c6c414d6c424e6c434e6c444f6c45506c46516c47516c48526c49536c4a536c4b546c4c556c4d556c" +
  "4e566c4f576c50576c51586d52596d535a6d545a6d555b6d555c6d565c6d575d6d585e6d595e6e5a5f6e5b606e" +
  "5c616e5d616e5e626e5e636f5f636f60646f61656f62656f636670646770656870656870666970676a71686a71" +
  "696b716a6c716b6d726c6d726c6e726d6f726e6f736f7073707173717274727274727374737475747475757575" +
  "7676767777767777777878777979777a7a787b7a787c7b787d7c787e7c787e7d787f7e78807f78817f78828079" +
  "8381798482798582798683798784788885788985788a86788b87788c88788d88788e89788f8a78908b78918b78" +
  "928c78928d78938e78948e77958f779690779791779892779992779a93769b94769c95769d95769e96769f9775" +
  "a09875a19975a29975a39a74a49b74a59c74a69c74a79d73a89e73a99f73aaa073aba072aca172ada272aea371" +
  "afa471b0a571b1a570b3a670b4a76fb5a86fb6a96fb7a96eb8aa6eb9ab6dbaac6dbbad6dbcae6cbdae6cbeaf6b" +
  "bfb06bc0b16ac1b26ac2b369c3b369c4b468c5b568c6b667c7b767c8b866c9b965cbb965ccba64cdbb63cebc63" +
  "cfbd62d0be62d1bf61d2c060d3c05fd4c15fd5c25ed6c35dd7c45cd9c55cdac65bdbc75adcc859ddc858dec958" +
  "dfca57e0cb56e1cc55e2cd54e4ce53e5cf52e6d051e7d150e8d24fe9d34eead34cebd44bedd54aeed649efd748" +
  "f0d846f1d945f2da44f3db42f5dc41f6dd3ff7de3ef8df3cf9e03afbe138fce236fde334fee434fee535fee636" +
  "fee838",
};

function unpack(hex) {
  const lut = new Uint8Array(256 * 3);
  for (let i = 0; i < 256 * 3; i++) lut[i] = parseInt(hex.substr(i * 2, 2), 16);
  return lut;
}

/** name -> Uint8Array(768): RGB triplets of entries 0..255. */
export const LUTS = { viridis: unpack(HEX.viridis), cividis: unpack(HEX.cividis) };

/** Index 0..255 of value v on [lo, hi] (clamped; NaN -> -1). */
export function lutIndex(v, lo, hi) {
  if (!Number.isFinite(v)) return -1;
  const t = hi > lo ? (v - lo) / (hi - lo) : 0.5;
  return Math.max(0, Math.min(255, Math.round(t * 255)));
}

/** CSS colour of value v on [lo, hi] in colour map `name`. */
export function cssColor(name, v, lo, hi) {
  const i = lutIndex(v, lo, hi);
  if (i < 0) return "rgb(200,200,200)";
  const l = LUTS[name];
  return `rgb(${l[i * 3]},${l[i * 3 + 1]},${l[i * 3 + 2]})`;
}

/** [lo, hi] of the finite values of a Float32Array (0, 1 if none). */
export function finiteRange(data) {
  let lo = Infinity;
  let hi = -Infinity;
  for (let i = 0; i < data.length; i++) {
    const v = data[i];
    if (v < lo) lo = v;
    if (v > hi) hi = v;
  }
  return Number.isFinite(lo) && Number.isFinite(hi) ? [lo, hi] : [0, 1];
}

/** ImageData (width x height) of a row-major float map through colour map `name` on [lo, hi]. */
export function paint(data, width, height, name, lo, hi) {
  const img = new ImageData(width, height);
  const lut = LUTS[name];
  const px = img.data;
  for (let i = 0; i < width * height; i++) {
    const k = lutIndex(data[i], lo, hi);
    const o = i * 4;
    if (k < 0) {
      px[o] = px[o + 1] = px[o + 2] = 200;
    } else {
      px[o] = lut[k * 3];
      px[o + 1] = lut[k * 3 + 1];
      px[o + 2] = lut[k * 3 + 2];
    }
    px[o + 3] = 255;
  }
  return img;
}
