// FrameViewer: one frame with its cell grid drawn over it.  The one viewer of the app: the
// annotation page uses it now; the reviewer view, adjudication and prediction review reuse it.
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

const MAX_BACKING_PX = 4096; // the canvas's longest side: crisp at 4x on a 960 px frame, bounded
const ZOOM_STEP = 1.25;

function hexToRgb(color) {
  const m = /^#?([0-9a-f]{3}|[0-9a-f]{6})$/i.exec(String(color || "").trim());
  if (!m) return null;
  let h = m[1];
  if (h.length === 3) h = [...h].map((ch) => ch + ch).join("");
  const n = parseInt(h, 16);
  return [(n >> 16) & 255, (n >> 8) & 255, n & 255];
}

function isLight([r, g, b]) {
  return 0.299 * r + 0.587 * g + 0.114 * b > 186;
}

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
    if (this.controls) {
      const c = this.controls;
      c.level.textContent = `${Math.round(this.scale * 100)}%`;
      c.opacity.value = String(Math.round(this._opacity * 100));
      c.toggle.setAttribute("aria-pressed", String(this._hidden));
      c.toggle.textContent = this._hidden ? "Show overlay" : "Hide overlay";
    }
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

  /** Draw fills, hatching, outlines, letters and grid lines at the current zoom. */
  draw() {
    const gw = this.cols * this.cellSize;
    const gh = this.rows * this.cellSize;
    const dpr = window.devicePixelRatio || 1;
    const k = Math.min(this.scale * dpr, MAX_BACKING_PX / Math.max(gw, gh)); // backing px per frame px
    const bw = Math.max(1, Math.round(gw * k));
    const bh = Math.max(1, Math.round(gh * k));
    if (this.canvas.width !== bw || this.canvas.height !== bh) {
      this.canvas.width = bw;
      this.canvas.height = bh;
    }
    const ctx = this.ctx;
    const px = k / (this.scale || 1); // backing px per screen px
    const s = this.cellSize * k;
    ctx.setTransform(1, 0, 0, 1, 0, 0);
    ctx.clearRect(0, 0, bw, bh);
    const a = this._opacity;
    for (let r = 0; r < this.rows; r += 1) {
      for (let c = 0; c < this.cols; c += 1) {
        const i = r * this.cols + c;
        const v = this.values[i];
        const x = c * s;
        const y = r * s;
        const rgb = v === null ? null : this.rgb[v] || [128, 128, 128];
        if (rgb) {
          ctx.fillStyle = `rgba(${rgb[0]},${rgb[1]},${rgb[2]},${a})`;
          ctx.fillRect(x, y, s, s);
          if (isLight(rgb)) {
            ctx.strokeStyle = `rgba(0,0,0,${Math.min(1, a + 0.3)})`;
            ctx.lineWidth = px;
            ctx.strokeRect(x + px / 2, y + px / 2, s - px, s - px);
          }
        }
        if (this.hatched.has(i) || (v !== null && this.hatchValues.has(v))) this.hatch(x, y, s, px, rgb);
        const o = this.outline ? this.outline[i] : null;
        if (o !== null && o !== undefined) {
          const orgb = this.rgb[o] || [128, 128, 128];
          const w = 3 * px;
          ctx.strokeStyle = `rgb(${orgb[0]},${orgb[1]},${orgb[2]})`;
          ctx.lineWidth = w;
          ctx.strokeRect(x + 1.5 * w, y + 1.5 * w, s - 3 * w, s - 3 * w);
        }
        const letter = v === null ? null : this.letters[v];
        if (letter) this.letter(letter, x, y, px);
      }
    }
    // grid lines, one screen pixel wide, light over dark
    ctx.lineWidth = px;
    ctx.strokeStyle = "rgba(255,255,255,.45)";
    ctx.beginPath();
    for (let c = 1; c < this.cols; c += 1) {
      ctx.moveTo(c * s, 0);
      ctx.lineTo(c * s, bh);
    }
    for (let r = 1; r < this.rows; r += 1) {
      ctx.moveTo(0, r * s);
      ctx.lineTo(bw, r * s);
    }
    ctx.stroke();
  }

  hatch(x, y, s, px, rgb) {
    const ctx = this.ctx;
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

  letter(text, x, y, px) {
    const ctx = this.ctx;
    const size = 11 * px;
    ctx.font = `700 ${size}px system-ui, sans-serif`;
    const w = ctx.measureText(text).width + 6 * px;
    ctx.fillStyle = "rgba(255,255,255,.85)";
    ctx.fillRect(x + 3 * px, y + 3 * px, w, size + 4 * px);
    ctx.fillStyle = "#1d232a";
    ctx.textBaseline = "top";
    ctx.fillText(text, x + 6 * px, y + 5 * px);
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
    const button = (testid, text, title, fn) => {
      const b = el("button", "fv-btn", { type: "button", "data-testid": testid, title });
      b.textContent = text;
      b.addEventListener("click", fn);
      return b;
    };
    const level = el("span", "fv-level", { "data-testid": "zoom-level", title: "screen pixels per frame pixel" });
    const opacity = el("input", "fv-opacity", { type: "range", min: "0", max: "100", step: "5", "data-testid": "opacity", "aria-label": "Overlay opacity", title: "Overlay opacity ([ and ])" });
    opacity.addEventListener("input", () => {
      this.opacity = Number(opacity.value) / 100;
    });
    const opLabel = el("label", "fv-opacity-label");
    opLabel.append("Opacity ", opacity);
    const toggle = button("overlay-toggle", "Hide overlay", "Hide or show the overlay (hold H to peek)", () => {
      this.hidden = !this.hidden;
    });
    container.classList.add("fv-controls");
    container.replaceChildren(
      button("zoom-out", "−", "Zoom out (-)", () => this.zoomOut()),
      level,
      button("zoom-in", "+", "Zoom in (+)", () => this.zoomIn()),
      button("zoom-fit", "Fit", "Fit the frame to the window (F)", () => this.fit()),
      opLabel,
      toggle,
    );
    this.controls = { level, opacity, toggle };
    this.syncAttrs();
  }

  /** The viewer's shortcuts, as bindings for keys.js's Keymap (they list themselves in help). */
  keyBindings() {
    const group = "View";
    let hiddenBefore = false;
    return [
      { keys: ["+", "="], show: "+", label: "Zoom in", group, down: () => this.zoomIn() },
      { keys: ["-", "_"], show: "−", label: "Zoom out", group, down: () => this.zoomOut() },
      { keys: ["f"], show: "F", label: "Fit the frame to the window", group, repeat: false, down: () => this.fit() },
      { keys: ["["], show: "[", label: "Overlay more transparent", group, down: () => { this.opacity -= 0.1; } },
      { keys: ["]"], show: "]", label: "Overlay more opaque", group, down: () => { this.opacity += 0.1; } },
      {
        keys: ["h"],
        show: "H (hold)",
        label: "Hide the overlay while held",
        group,
        repeat: false,
        down: () => {
          hiddenBefore = this.hidden;
          this.hidden = true;
        },
        up: () => {
          this.hidden = hiddenBefore;
        },
      },
      {
        keys: [" "],
        show: "Space (hold) + drag",
        label: "Pan (or drag with the middle button)",
        group,
        repeat: false,
        down: () => this.setSpaceHeld(true),
        up: () => this.setSpaceHeld(false),
      },
    ];
  }
}
