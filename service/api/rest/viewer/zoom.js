// Zoom and pan shared by the map panels (they show the same pixel grid, so they move
// together). The view is {zoom, cx, cy}: zoom 1 fits the image's width to its panel; (cx, cy)
// is the canvas point at the panel's centre, in image pixels, where pixel (i, j) covers
// [i, i + 1) x [j, j + 1) of the canvas (so its centre is at i + 0.5, j + 0.5).

const MAX_SCREEN_PX = 32; // the most device pixels one image pixel may cover

/** The fitted view of a width x height image. */
export function fitView(width, height) {
  return { zoom: 1, cx: width / 2, cy: height / 2 };
}

/** Zoom at which one image pixel is one device pixel in a panel `boxWidth` CSS px wide. */
export function oneToOneZoom(width, boxWidth, dpr = window.devicePixelRatio || 1) {
  return width / (boxWidth * dpr);
}

/** [lowest, highest] zoom: down to fit (or 1:1 when the image is smaller), up to 32 px. */
export function zoomLimits(width, boxWidth, dpr = window.devicePixelRatio || 1) {
  const one = oneToOneZoom(width, boxWidth, dpr);
  return [Math.min(1, one), Math.max(1, one * MAX_SCREEN_PX)];
}

/** The view with the centre kept inside the image: the visible window stays on the image when
 * zoomed in, and a window larger than the image is centred on it. */
export function clampView(view, width, height) {
  const clamp = (c, size) => {
    const half = size / (2 * view.zoom);
    return half >= size / 2 ? size / 2 : Math.max(half, Math.min(size - half, c));
  };
  return { zoom: view.zoom, cx: clamp(view.cx, width), cy: clamp(view.cy, height) };
}

/** The view zoomed by `factor` (within `limits`) about canvas point (u, v), which stays put. */
export function zoomAbout(view, factor, u, v, limits) {
  const zoom = Math.max(limits[0], Math.min(limits[1], view.zoom * factor));
  const k = view.zoom / zoom;
  return { zoom, cx: u + (view.cx - u) * k, cy: v + (view.cy - v) * k };
}

/**
 * Screen mapping of a view in a panel of w x h CSS px showing a `width`-pixel-wide image:
 * {scale: CSS px per image px, u0, v0: the canvas point at the panel's top left}. u0, v0 are
 * snapped to whole device pixels so that 1:1 shows every image pixel exactly once.
 */
export function mapping(view, width, w, h, dpr = window.devicePixelRatio || 1) {
  const scale = (w / width) * view.zoom;
  const snap = (c) => Math.round(c * scale * dpr) / (scale * dpr);
  return { scale, u0: snap(view.cx - w / (2 * scale)), v0: snap(view.cy - h / (2 * scale)) };
}
