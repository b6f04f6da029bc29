// FrameViewer: one frame with its cell grid drawn over it.  The one viewer of the app: the
// annotation page uses it now; the reviewer view, adjudication and prediction review reuse it.
//
// Drawing lives in frame-viewer-draw.js, the controls and key bindings in frame-viewer-controls.js.
//
// API (docs/annotation.md, "The frame viewer")
//
//   import { FrameViewer } from "/static/js/frame-viewer.js";
//   const viewer = new FrameViewer(container, {
//     image: "/api/frames/7/image",   // the frame's URL
//     rows: 6, cols: 12, cellSize: 80, // the grid: full cells only, from the top-left corner
//     width: 960, height: 540,         // frame size in px, if known (else read from the image)
//     colors: {wall: "#4f7bd9", ...},  // fill colour of each cell value ("#rgb" or "#rrggbb")
//     letters: {wall: "W", ...},       // optional: a letter drawn in the corner of filled cells
//     mode: "read",                    // "read" (default; left drag pans) or "paint"
//     opacity: 0.4,                    // overlay fill opacity, 0..1
//     hatchValues: ["unknown"],        // values drawn hatched (e.g. a prediction's "unknown")
//     fillWindow: false,               // true: the viewer's height runs to the window's bottom
//     onHover(cell),                   // {row, col, index, value, outline} or null on leaving
//     onPaintStart({erase, pointerType}), onPaintMove([row, col] | null), onPaintEnd(),
//     onImageError(url),
//     onViewChange({scale, fitted, opacity, hidden}),
//   });
//   viewer.setValues(array) / setValue(index, value) / value(index)   per-cell values (null = none)
//   viewer.setOutline(array | null)       second layer, drawn as cell outlines in the value's colour
//   viewer.setHatched(indices | null)     cells drawn hatched whatever their value
//   viewer.opacity = 0.6; viewer.hidden = true      fade / hide the overlay (cells stay clickable)
//   viewer.zoomIn(), zoomOut(), zoomBy(factor, clientX?, clientY?), fit(), panBy(dx, dy), scale
//   viewer.cellAt(clientX, clientY) -> [row, col] | null
//   viewer.setMode("read" | "paint"), viewer.renderControls(element), viewer.keyBindings()
//   viewer.destroy()
//
// Painting: in paint mode a left-button (or touch/pen) press starts a stroke, the right button
// an erasing one (`erase: true`); `onPaintMove` gets the cell under every pointer sample, and
// the caller decides what a stroke does (static/js/paint.js).  Panning: drag with the middle
// button, or with the left button while Space is held (in read mode a plain left drag pans);
// the wheel zooms about the pointer.  Fit-to-window is the default and follows resizes until the
// user zooms.  Keys (`keyBindings()`, for static/js/keys.js): + / - zoom, F fit, H (hold) hides
// the overlay, Space (hold) pans, [ / ] change the opacity.
//
// DOM and test hooks (data-testid): `viewer` (the root, built inside `container`: data-scale = screen px per frame px,
// data-fitted, data-mode, data-overlay-hidden, data-opacity), `viewer-content`, `frame-image`,
// `overlay` (the canvas; its pixels are the fills, at alpha = opacity), `grid` (the cell hit
// layer: data-rows, data-cols) and `cell-R-C` (data-row, data-col, data-label = value or "").
// Controls from `renderControls`: `zoom-out`, `zoom-level`, `zoom-in`, `zoom-fit`, `opacity`
// (a range 0..100), `overlay-toggle` (aria-pressed).

import { renderControls, syncControls, viewerKeyBindings } from "./frame-viewer-controls.js";
import { drawOverlay, hexToRgb } from "./frame-viewer-draw.js";

const ZOOM_STEP = 1.25;

function el(tag, cls, attrs = {}) {
  const e = document.createElement(tag);
  if (cls) e.className = cls;
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  return e;
}

export class FrameViewer {
  constructor(container, opts) {
    this.opts = opts;
    this.rows = opts.rows;
    this.cols = opts.cols;
    this.cellSize = opts.cellSize || 80;
    this.width = opts.width || this.cols * this.cellSize;
    this.height = opts.height || this.rows * this.cellSize;
    this.mode = opts.mode || "read";
    this._opacity = opts.opacity ?? 0.4;
    this._hidden = false;
    this.values = new Array(this.rows * this.cols).fill(null);
    this.outline = null;
    this.hatched = new Set();
    this.hatchValues = new Set(opts.hatchValues || []);
    this.rgb = {};
    for (const [value, color] of Object.entries(opts.colors || {})) this.rgb[value] = hexToRgb(color) || [128, 128, 128];
    this.letters = opts.letters === true ? Object.fromEntries(Object.keys(this.rgb).map((v) => [v, v.slice(0, 1).toUpperCase()])) : opts.letters || {};
    this.scale = 1;
    this.tx = 0;
    this.ty = 0;
    this.fitted = true;
    this.spaceHeld = false;
    this.drag = null; // {kind: "pan" | "paint", pointerId, x, y}
    this.hoverIndex = -1;
    this.controls = null;
    this.drawQueued = false;
    this.build(container);
    this.bind();
    this.layout();
    this.fit();
  }

  // ------------------------------------------------------------------ DOM

  build(container) {
    const root = el("div", "fv", { "data-testid": "viewer" });
    const content = el("div", "fv-content", { "data-testid": "viewer-content" });
    const img = el("img", "fv-image", { "data-testid": "frame-image", alt: this.opts.alt || "frame", draggable: "false" });
    img.width = this.width;
    img.height = this.height;
    const canvas = el("canvas", "fv-overlay", { "data-testid": "overlay" });
    const grid = el("div", "fv-grid", {
      "data-testid": "grid",
      "data-rows": String(this.rows),
      "data-cols": String(this.cols),
      "aria-label": `${this.rows} by ${this.cols} cell grid`,
    });
    grid.style.gridTemplateColumns = `repeat(${this.cols}, 1fr)`;
    grid.style.gridTemplateRows = `repeat(${this.rows}, 1fr)`;
    this.cellEls = [];
    const frag = document.createDocumentFragment();
    for (let r = 0; r < this.rows; r += 1) {
      for (let c = 0; c < this.cols; c += 1) {
        const cell = el("div", "cell", { "data-testid": `cell-${r}-${c}`, "data-row": String(r), "data-col": String(c), "data-label": "" });
        frag.appendChild(cell);
        this.cellEls.push(cell);
      }
    }
    grid.appendChild(frag);
    content.append(img, canvas, grid);
    root.append(content);
    container.replaceChildren(root);
    Object.assign(this, { root, content, img, canvas, grid, ctx: canvas.getContext("2d") });
    img.addEventListener("load", () => {
      if (img.naturalWidth && img.naturalHeight && (img.naturalWidth !== this.width || img.naturalHeight !== this.height)) {
        this.width = img.naturalWidth;
        this.height = img.naturalHeight;
        this.layout();
        if (this.fitted) this.fit();
        else this.apply();
      }
    });
    img.addEventListener("error", () => this.opts.onImageError?.(img.getAttribute("src")));
    img.src = this.opts.image;
    this.syncAttrs();
  }

  /** Size the overlay to the part of the frame the grid covers (full cells only). */
  layout() {
    const gw = Math.min(100, (100 * this.cols * this.cellSize) / this.width);
    const gh = Math.min(100, (100 * this.rows * this.cellSize) / this.height);
    for (const layer of [this.canvas, this.grid]) {
      layer.style.width = `${gw}%`;
      layer.style.height = `${gh}%`;
    }
  }

  bind() {
    const root = this.root;
    this.listeners = [];
    const on = (target, type, fn, options) => {
      target.addEventListener(type, fn, options);
      this.listeners.push([target, type, fn, options]);
    };
    on(root, "contextmenu", (e) => e.preventDefault());
    on(root, "pointerdown", (e) => this.pointerDown(e));
    on(root, "pointermove", (e) => this.pointerMove(e));
    for (const type of ["pointerup", "pointercancel", "lostpointercapture"]) on(root, type, (e) => this.pointerUp(e));
    on(root, "pointerleave", () => this.hover(-1));
    on(root, "auxclick", (e) => e.button === 1 && e.preventDefault());
    on(root, "wheel", (e) => this.wheel(e), { passive: false });
    on(window, "resize", () => this.resized());
    if (typeof ResizeObserver !== "undefined") {
      this.observer = new ResizeObserver(() => this.resized());
      this.observer.observe(root);
      this.observer.observe(document.body);
    }
  }

  destroy() {
    for (const [target, type, fn, options] of this.listeners) target.removeEventListener(type, fn, options);
    this.observer?.disconnect();
  }

  syncAttrs() {
    const d = this.root.dataset;
    d.scale = this.scale.toFixed(4);
    d.fitted = String(this.fitted);
    d.mode = this.mode;
    d.overlayHidden = String(this._hidden);
    d.opacity = this._opacity.toFixed(2);
    d.panning = String(Boolean(this.drag && this.drag.kind === "pan"));
    d.spaceHeld = String(this.spaceHeld);
    if (this.controls) syncControls(this.controls, this);
  }

  // ------------------------------------------------------------------ values

  setValues(values) {
    values.forEach((v, i) => this.setValue(i, v));
  }

  setValue(i, value) {
    const v = value ?? null;
    if (this.values[i] === v) return;
    this.values[i] = v;
    this.cellEls[i].dataset.label = v === null ? "" : String(v);
    this.redraw();
  }

  value(i) {
    return this.values[i];
  }

  /** A second layer drawn as outlines (e.g. the labels under predictions), or null for none. */
  setOutline(values) {
    this.outline = values ? [...values] : null;
    this.redraw();
  }

  setHatched(indices) {
    this.hatched = new Set(indices || []);
    this.redraw();
  }

  setMode(mode) {
    this.mode = mode;
    this.syncAttrs();
  }

  get opacity() {
    return this._opacity;
  }

  set opacity(v) {
    this._opacity = Math.round(100 * Math.max(0, Math.min(1, Number(v) || 0))) / 100;
    this.redraw();
    this.changed();
  }

  get hidden() {
    return this._hidden;
  }

  set hidden(v) {
    this._hidden = Boolean(v);
    this.canvas.style.visibility = this._hidden ? "hidden" : "";
    this.changed();
  }

  changed() {
    this.syncAttrs();
    this.opts.onViewChange?.({ scale: this.scale, fitted: this.fitted, opacity: this._opacity, hidden: this._hidden });
  }

  // ------------------------------------------------------------------ drawing

  redraw() {
    if (this.drawQueued) return;
    this.drawQueued = true;
    requestAnimationFrame(() => {
      this.drawQueued = false;
      this.draw();
    });
  }

  /** Draw the overlay at the current zoom (frame-viewer-draw.js). */
  draw() {
    drawOverlay(this.ctx, this.canvas, this);
  }

  // ------------------------------------------------------------------ zoom and pan

  /** The area the frame may use: the root's size (its height runs to the window's bottom with fillWindow). */
  viewport() {
    if (this.opts.fillWindow) {
      const top = this.root.getBoundingClientRect().top + window.scrollY;
      const h = Math.max(this.opts.minHeight || 280, Math.floor(window.innerHeight - top - (this.opts.bottomGap ?? 12)));
      if (this.root.style.height !== `${h}px`) this.root.style.height = `${h}px`;
    }
    return { w: this.root.clientWidth, h: this.root.clientHeight };
  }

  fitScale() {
    const { w, h } = this.viewport();
    if (!w || !h) return 1;
    return Math.min(w / this.width, h / this.height);
  }

  fit() {
    this.fitted = true;
    this.scale = this.fitScale();
    this.tx = 0;
    this.ty = 0;
    this.apply();
  }

  resized() {
    if (this.fitted) {
      const s = this.fitScale();
      if (Math.abs(s - this.scale) > 1e-4) this.fit();
      else this.apply();
    } else {
      this.viewport();
      this.apply();
    }
  }

  zoomIn() {
    this.zoomBy(ZOOM_STEP);
  }

  zoomOut() {
    this.zoomBy(1 / ZOOM_STEP);
  }

  /** Zoom by `factor` keeping the frame point under (clientX, clientY) in place (default: the centre). */
  zoomBy(factor, clientX, clientY) {
    const rect = this.root.getBoundingClientRect();
    const mx = clientX === undefined ? rect.width / 2 : clientX - rect.left;
    const my = clientY === undefined ? rect.height / 2 : clientY - rect.top;
    const fit = this.fitScale();
    const next = Math.max(fit * 0.5, Math.min(Math.max(fit, 1) * 10, this.scale * factor));
    if (next === this.scale) return;
    const fx = (mx - this.tx) / this.scale;
    const fy = (my - this.ty) / this.scale;
    this.scale = next;
    this.tx = mx - fx * next;
    this.ty = my - fy * next;
    this.fitted = false;
    this.apply();
  }

  panBy(dx, dy) {
    this.tx += dx;
    this.ty += dy;
    this.apply();
  }

  /** Clamp the offset (a frame smaller than the view is centred on that axis) and lay it out. */
  apply() {
    const { w, h } = this.viewport();
    const cw = this.width * this.scale;
    const ch = this.height * this.scale;
    this.tx = cw <= w ? (w - cw) / 2 : Math.min(0, Math.max(w - cw, this.tx));
    this.ty = ch <= h ? (h - ch) / 2 : Math.min(0, Math.max(h - ch, this.ty));
    const st = this.content.style;
    st.width = `${cw}px`;
    st.height = `${ch}px`;
    st.transform = `translate(${this.tx}px, ${this.ty}px)`;
    this.draw();
    this.changed();
  }

  wheel(e) {
    e.preventDefault();
    const unit = e.deltaMode === 1 ? 16 : e.deltaMode === 2 ? 400 : 1;
    this.zoomBy(Math.exp((-e.deltaY * unit) / 600), e.clientX, e.clientY);
  }

  // ------------------------------------------------------------------ pointer

  /** The cell under a point in client coordinates, or null outside the grid. */
  cellAt(clientX, clientY) {
    const rect = this.grid.getBoundingClientRect();
    if (!rect.width || !rect.height) return null;
    const c = Math.floor(((clientX - rect.left) / rect.width) * this.cols);
    const r = Math.floor(((clientY - rect.top) / rect.height) * this.rows);
    if (r < 0 || r >= this.rows || c < 0 || c >= this.cols) return null;
    return [r, c];
  }

  pointerDown(e) {
    const mouse = e.pointerType === "mouse";
    if (this.drag) this.finish();
    const pan = (mouse && e.button === 1) || (e.button === 0 && (this.spaceHeld || this.mode !== "paint"));
    if (pan) {
      this.drag = { kind: "pan", pointerId: e.pointerId, x: e.clientX, y: e.clientY };
    } else if (this.mode === "paint" && (!mouse || e.button === 0 || e.button === 2)) {
      if (this.opts.canPaint && !this.opts.canPaint()) return;
      this.drag = { kind: "paint", pointerId: e.pointerId };
      this.opts.onPaintStart?.({ erase: mouse && e.button === 2, pointerType: e.pointerType });
      this.opts.onPaintMove?.(this.cellAt(e.clientX, e.clientY));
    } else {
      return;
    }
    e.preventDefault();
    try {
      this.root.setPointerCapture(e.pointerId);
    } catch {
      /* synthetic events have no capturable pointer */
    }
    this.syncAttrs();
  }

  pointerMove(e) {
    const d = this.drag;
    if (d && e.pointerId === d.pointerId) {
      if (d.kind === "pan") {
        this.panBy(e.clientX - d.x, e.clientY - d.y);
        d.x = e.clientX;
        d.y = e.clientY;
      } else {
        const events = typeof e.getCoalescedEvents === "function" ? e.getCoalescedEvents() : [];
        for (const ev of events.length ? events : [e]) this.opts.onPaintMove?.(this.cellAt(ev.clientX, ev.clientY));
      }
      return;
    }
    if (!d) {
      const hit = this.cellAt(e.clientX, e.clientY);
      this.hover(hit ? hit[0] * this.cols + hit[1] : -1);
    }
  }

  pointerUp(e) {
    if (!this.drag || e.pointerId !== this.drag.pointerId) return;
    this.finish();
    if (e.type === "pointerup") {
      const hit = this.cellAt(e.clientX, e.clientY);
      this.hover(hit ? hit[0] * this.cols + hit[1] : -1);
    }
  }

  finish() {
    const d = this.drag;
    this.drag = null;
    if (d && d.kind === "paint") this.opts.onPaintEnd?.();
    this.syncAttrs();
  }

  hover(i) {
    if (i === this.hoverIndex) return;
    this.hoverIndex = i;
    if (!this.opts.onHover) return;
    if (i < 0) {
      this.opts.onHover(null);
      return;
    }
    this.opts.onHover({
      row: Math.floor(i / this.cols),
      col: i % this.cols,
      index: i,
      value: this.values[i],
      outline: this.outline ? this.outline[i] ?? null : null,
    });
  }

  setSpaceHeld(on) {
    this.spaceHeld = on;
    this.syncAttrs();
  }

  // ------------------------------------------------------------------ controls and keys

  /** Zoom buttons, the zoom level, the opacity slider and the overlay toggle, into `container`. */
  renderControls(container) {
    this.controls = renderControls(this, container);
    this.syncAttrs();
  }

  /** The viewer's shortcuts, as bindings for keys.js's Keymap (they list themselves in help). */
  keyBindings() {
    return viewerKeyBindings(this);
  }
}
