// Drawing for the frame viewer (frame-viewer.js): the overlay canvas of one frame's cells.
//
// `drawOverlay(ctx, canvas, view)` draws, at the viewer's zoom, every cell's fill at
// alpha = opacity, hatching, the outline layer, initials and 1 px grid lines.  `view` is the
// FrameViewer (rows, cols, cellSize, scale, values, outline, hatched, hatchValues, rgb, letters,
// opacity); nothing here changes it.

export const MAX_BACKING_PX = 4096; // the canvas's longest side: crisp at 4x on a 960 px frame, bounded

/** `[r, g, b]` of "#rgb" / "#rrggbb", or null. */
export function hexToRgb(color) {
  const m = /^#?([0-9a-f]{3}|[0-9a-f]{6})$/i.exec(String(color || "").trim());
  if (!m) return null;
  let h = m[1];
  if (h.length === 3) h = [...h].map((ch) => ch + ch).join("");
  const n = parseInt(h, 16);
  return [(n >> 16) & 255, (n >> 8) & 255, n & 255];
}

export function isLight([r, g, b]) {
  return 0.299 * r + 0.587 * g + 0.114 * b > 186;
}

/** Draw the overlay of `view` into `canvas` (resized to the zoomed grid, device pixels). */
export function drawOverlay(ctx, canvas, view) {
  const gw = view.cols * view.cellSize;
  const gh = view.rows * view.cellSize;
  const dpr = window.devicePixelRatio || 1;
  const k = Math.min(view.scale * dpr, MAX_BACKING_PX / Math.max(gw, gh)); // backing px per frame px
  const bw = Math.max(1, Math.round(gw * k));
  const bh = Math.max(1, Math.round(gh * k));
  if (canvas.width !== bw || canvas.height !== bh) {
    canvas.width = bw;
    canvas.height = bh;
  }
  const px = k / (view.scale || 1); // backing px per screen px
  const s = view.cellSize * k;
  ctx.setTransform(1, 0, 0, 1, 0, 0);
  ctx.clearRect(0, 0, bw, bh);
  const a = view.opacity;
  for (let r = 0; r < view.rows; r += 1) {
    for (let c = 0; c < view.cols; c += 1) {
      const i = r * view.cols + c;
      const v = view.values[i];
      const x = c * s;
      const y = r * s;
      const rgb = v === null ? null : view.rgb[v] || [128, 128, 128];
      if (rgb) {
        ctx.fillStyle = `rgba(${rgb[0]},${rgb[1]},${rgb[2]},${a})`;
        ctx.fillRect(x, y, s, s);
        if (isLight(rgb)) {
          ctx.strokeStyle = `rgba(0,0,0,${Math.min(1, a + 0.3)})`;
          ctx.lineWidth = px;
          ctx.strokeRect(x + px / 2, y + px / 2, s - px, s - px);
        }
      }
      if (view.hatched.has(i) || (v !== null && view.hatchValues.has(v))) hatch(ctx, x, y, s, px, rgb);
      const o = view.outline ? view.outline[i] : null;
      if (o !== null && o !== undefined) {
        const orgb = view.rgb[o] || [128, 128, 128];
        const w = 3 * px;
        ctx.strokeStyle = `rgb(${orgb[0]},${orgb[1]},${orgb[2]})`;
        ctx.lineWidth = w;
        ctx.strokeRect(x + 1.5 * w, y + 1.5 * w, s - 3 * w, s - 3 * w);
      }
      const text = v === null ? null : view.letters[v];
      if (text) letter(ctx, text, x, y, px);
    }
  }
  // grid lines, one screen pixel wide
  ctx.lineWidth = px;
  ctx.strokeStyle = "rgba(255,255,255,.45)";
  ctx.beginPath();
  for (let c = 1; c < view.cols; c += 1) {
    ctx.moveTo(c * s, 0);
    ctx.lineTo(c * s, bh);
  }
  for (let r = 1; r < view.rows; r += 1) {
    ctx.moveTo(0, r * s);
    ctx.lineTo(bw, r * s);
  }
  ctx.stroke();
}

function hatch(ctx, x, y, s, px, rgb) {
  ctx.save();
  ctx.beginPath();
  ctx.rect(x, y, s, s);
  ctx.clip();
  ctx.strokeStyle = rgb && !isLight(rgb) ? "rgba(255,255,255,.85)" : "rgba(0,0,0,.7)";
  ctx.lineWidth = 1.5 * px;
  const step = 8 * px;
  ctx.beginPath();
  for (let d = -s; d < s; d += step) {
    ctx.moveTo(x + d, y + s);
    ctx.lineTo(x + d + s, y);
  }
  ctx.stroke();
  ctx.restore();
}

function letter(ctx, text, x, y, px) {
  const size = 11 * px;
  ctx.font = `700 ${size}px system-ui, sans-serif`;
  const w = ctx.measureText(text).width + 6 * px;
  ctx.fillStyle = "rgba(255,255,255,.85)";
  ctx.fillRect(x + 3 * px, y + 3 * px, w, size + 4 * px);
  ctx.fillStyle = "#1d232a";
  ctx.textBaseline = "top";
  ctx.fillText(text, x + 6 * px, y + 5 * px);
}
