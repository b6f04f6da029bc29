// The annotation page: paint 80x80 cells of one frame with wall/floor/ceiling/object.
//
// State lives in the browser (one label or null per cell) and is pushed to the labels API
// one stroke at a time: a stroke (a click, or a drag across cells) is one undo step and one
// PUT carrying every cell it changed.  PUTs go through an ordered queue that sends one
// request at a time and retries failures with exponential backoff, so a slow or dropped
// request never reorders or loses a stroke.  docs/annotation.md describes the behaviour,
// the keys and the data-testid hooks the browser tests use.

const RETRY_BASE_MS = 500;
const RETRY_MAX_MS = 15000;
const REQUEST_TIMEOUT_MS = 20000;
const SELECTED_KEY = "monoobs.annotate.label";

// The review overlays' convention (monoobs.overlay, the paper's Figure 1): white = wall,
// red = object, floor and ceiling in their "distinct" tints.  These win over the label set's
// `color` so the page reads like the overlays; a label the page does not know uses `color`.
const PALETTE = {
  wall: "#ffffff",
  floor: "#5aa0ff",
  ceiling: "#ffdc3c",
  object: "#ff0000",
};

// ---------------------------------------------------------------------------- helpers

function $(sel, root = document) {
  return root.querySelector(sel);
}

function hexToRgb(color) {
  const m = /^#?([0-9a-f]{3}|[0-9a-f]{6})$/i.exec(String(color || "").trim());
  if (!m) return null;
  let h = m[1];
  if (h.length === 3) h = [...h].map((ch) => ch + ch).join("");
  const n = parseInt(h, 16);
  return [(n >> 16) & 255, (n >> 8) & 255, n & 255];
}

/** A readable message from an API error body ({type, detail}, or FastAPI's 422 list). */
export function errorDetail(status, body, fallback) {
  let detail = body && body.detail;
  if (Array.isArray(detail)) {
    detail = detail
      .map((d) => (d && d.msg ? `${(d.loc || []).slice(1).join(".") || "request"}: ${d.msg}` : String(d)))
      .join("; ");
  } else if (detail && typeof detail === "object") {
    detail = JSON.stringify(detail);
  }
  return `${status ? `HTTP ${status}: ` : ""}${detail || fallback || "request failed"}`;
}

class HttpError extends Error {
  constructor(status, message) {
    super(message);
    this.status = status;
  }
}

async function readJson(resp) {
  const text = await resp.text();
  if (!text) return null;
  try {
    return JSON.parse(text);
  } catch {
    return { detail: text.slice(0, 300) };
  }
}

async function fetchJson(url, { method = "GET", body, csrf, timeout = REQUEST_TIMEOUT_MS } = {}) {
  const ctrl = new AbortController();
  const timer = setTimeout(() => ctrl.abort(), timeout);
  const headers = { Accept: "application/json" };
  if (body !== undefined) headers["Content-Type"] = "application/json";
  if (csrf && method !== "GET") headers["X-CSRF-Token"] = csrf;
  try {
    const resp = await fetch(url, {
      method,
      headers,
      body: body === undefined ? undefined : JSON.stringify(body),
      credentials: "same-origin",
      signal: ctrl.signal,
      cache: "no-store",
    });
    const data = await readJson(resp);
    if (!resp.ok) throw new HttpError(resp.status, errorDetail(resp.status, data, resp.statusText));
    return data;
  } catch (err) {
    if (err instanceof HttpError) throw err;
    // Network failure or timeout: status 0 means "try again".
    const why = err && err.name === "AbortError" ? "request timed out" : "network error";
    throw new HttpError(0, why);
  } finally {
    clearTimeout(timer);
  }
}

/** Status codes worth retrying as they are: the server or the network may recover. */
function isTransient(status) {
  return status === 0 || status === 408 || status === 425 || status === 429 || status >= 500;
}

// ---------------------------------------------------------------------------- save queue

/**
 * Ordered, one-at-a-time delivery of label writes.
 *
 * Each item is the body of one PUT.  Transient failures (network, timeout, 408/429/5xx) are
 * retried with exponential backoff until they succeed; the item stays at the head of the
 * queue, so later strokes wait behind it.  Other 4xx answers stop the queue and are reported
 * through `onState("error", ...)`: 401/403 may be fixed by logging in again and pressing
 * retry; a request the server refuses as invalid (400/404/409/422) is dropped and the page
 * reloads the server's labels, saying so.
 */
export class SaveQueue {
  constructor({ url, csrf, onState, onSaved, onRejected }) {
    this.url = url;
    this.csrf = csrf;
    this.onState = onState;
    this.onSaved = onSaved;
    this.onRejected = onRejected;
    this.items = [];
    this.busy = false;
    this.paused = false;
    this.attempt = 0;
    this.timer = null;
    this.seq = 0;
    this.problem = null;
    this.beforeRetry = null;
    this.drainWaiters = [];
  }

  get pending() {
    return this.items.length;
  }

  push(cells) {
    this.seq += 1;
    this.items.push({ cells, client_seq: this.seq });
    this.kick();
  }

  kick() {
    if (this.busy || this.paused || this.timer || !this.items.length) {
      this.report(); // a retry that is scheduled waits; retryNow() cuts the wait
      return;
    }
    this.send();
  }

  /** Try the head of the queue now (the Retry buttons, the browser coming back online). */
  async retryNow() {
    if (this.timer) {
      clearTimeout(this.timer);
      this.timer = null;
    }
    if (this.paused && this.beforeRetry) {
      // After logging in again (in another tab) the session has a new CSRF token.
      try {
        await this.beforeRetry();
      } catch {
        /* the retry itself will report what is wrong */
      }
    }
    this.paused = false;
    this.kick();
  }

  async send() {
    const item = this.items[0];
    this.busy = true;
    this.report();
    try {
      const data = await fetchJson(this.url, {
        method: "PUT",
        body: { cells: item.cells, client_seq: item.client_seq },
        csrf: this.csrf,
      });
      this.items.shift();
      this.attempt = 0;
      this.busy = false;
      this.onSaved(data, this.items.length === 0);
    } catch (err) {
      this.busy = false;
      const status = err.status || 0;
      if (isTransient(status)) {
        this.attempt += 1;
        const base = Math.min(RETRY_BASE_MS * 2 ** (this.attempt - 1), RETRY_MAX_MS);
        const delay = Math.round(base * (0.8 + 0.4 * Math.random()));
        this.timer = setTimeout(() => {
          this.timer = null;
          this.kick();
        }, delay);
        this.problem = { attempt: this.attempt, delay, message: err.message };
        this.onState("retrying", { ...this.problem, pending: this.items.length });
        return;
      }
      if (status === 401 || status === 403) {
        this.paused = true;
        this.problem = { message: err.message, status, retry: true };
        this.onState("error", { ...this.problem, pending: this.items.length });
        return;
      }
      // The server refused this write as invalid: retrying cannot help.
      this.items.shift();
      this.attempt = 0;
      this.onRejected(err, item);
    }
    this.kick();
  }

  report() {
    // "retrying" and "error" stay on screen until the next attempt starts, with a fresh count
    if (this.timer) {
      this.onState("retrying", { ...this.problem, pending: this.items.length });
    } else if (this.paused) {
      this.onState("error", { ...this.problem, pending: this.items.length, quiet: true });
    } else if (this.busy) {
      this.onState("saving", { pending: this.items.length });
    } else if (!this.items.length) {
      this.onState("saved", { pending: 0 });
      const waiters = this.drainWaiters.splice(0);
      waiters.forEach((fn) => fn());
    }
  }

  /** Resolve once every queued write is stored. */
  drained() {
    if (!this.items.length && !this.busy) return Promise.resolve();
    return new Promise((resolve) => this.drainWaiters.push(resolve));
  }
}

// ---------------------------------------------------------------------------- the page

class AnnotatePage {
  constructor(root, cfg) {
    this.root = root;
    this.cfg = cfg;
    this.rows = cfg.grid.rows;
    this.cols = cfg.grid.cols;
    this.cellSize = cfg.grid.cell_size || 80;
    this.labelNames = cfg.labels.map((l) => l.name);
    this.cells = new Array(this.rows * this.cols).fill(null); // label name or null
    this.cellEls = [];
    this.undoStack = [];
    this.redoStack = [];
    this.stroke = null; // {pointerId, changes: Map(index -> change), last: [r, c]}
    this.ready = false; // labels loaded
    this.writable = cfg.can_write !== false;
    this.pendingNav = null;
    this.state = "loading";
    this.current = this.restoreSelected();
    this.progress = cfg.progress ? { ...cfg.progress } : null;
    this.completeAtLoad = false;

    this.els = {
      grid: $('[data-testid="grid"]', root),
      img: $('[data-testid="frame-image"]', root),
      state: $('[data-testid="save-state"]', root),
      saveRetry: $('[data-testid="save-retry"]', root),
      error: $('[data-testid="error"]', root),
      errorMsg: $('[data-testid="error-message"]', root),
      errorRetry: $('[data-testid="error-retry"]', root),
      errorDismiss: $('[data-testid="error-dismiss"]', root),
      notice: $('[data-testid="notice"]', root),
      undo: $('[data-testid="undo"]', root),
      redo: $('[data-testid="redo"]', root),
      copyPrev: $('[data-testid="copy-prev"]', root),
      prev: $('[data-testid="prev"]', root),
      next: $('[data-testid="next"]', root),
      progress: $('[data-testid="progress"]', root),
      cellCount: $('[data-testid="cells-labelled"]', root),
    };
    const csrf = cfg.csrf_token || $('meta[name="csrf-token"]')?.content || "";
    this.csrf = csrf;
    this.queue = new SaveQueue({
      url: cfg.api_labels_url,
      csrf,
      onState: (state, info) => this.showState(state, info),
      onSaved: (data, drained) => this.saved(data, drained),
      onRejected: (err) => this.rejected(err),
    });
    this.queue.beforeRetry = () => this.refreshCsrf();
  }

  // ------------------------------------------------------------------ setup

  start() {
    this.injectColors();
    this.buildGrid();
    this.fitGrid();
    this.bindLegend();
    this.bindPointer();
    this.bindKeys();
    this.bindButtons();
    window.addEventListener("beforeunload", (e) => {
      if (this.hasUnsaved()) {
        e.preventDefault();
        e.returnValue = ""; // older browsers want a value
      }
    });
    window.addEventListener("online", () => this.queue.retryNow());
    this.selectLabel(this.current);
    this.updateUndoButtons();
    this.load();
  }

  injectColors() {
    const rules = this.cfg.labels.map((l) => {
      const rgb = hexToRgb(PALETTE[l.name]) || hexToRgb(l.color) || [128, 128, 128];
      const [r, g, b] = rgb;
      // Light labels (wall is white) need a darker outline to read on bright frames.
      const light = 0.299 * r + 0.587 * g + 0.114 * b > 186;
      const edge = light ? "rgba(0,0,0,.7)" : `rgba(${r},${g},${b},.95)`;
      return (
        `.ann-grid .cell[data-label="${CSS.escape(l.name)}"]{` +
        `background-color:rgba(${r},${g},${b},${light ? 0.55 : 0.42});` +
        `box-shadow:inset 0 0 0 1px ${edge};}` +
        `.ann-grid .cell[data-label="${CSS.escape(l.name)}"]::after{content:"${l.name.slice(0, 1).toUpperCase()}";}` +
        `.label-btn[data-label="${CSS.escape(l.name)}"] .swatch{background:rgb(${r},${g},${b});}`
      );
    });
    const style = document.createElement("style");
    style.dataset.annotateColors = "";
    style.textContent = rules.join("\n");
    document.head.appendChild(style);
  }

  buildGrid() {
    const grid = this.els.grid;
    grid.style.gridTemplateColumns = `repeat(${this.cols}, 1fr)`;
    grid.style.gridTemplateRows = `repeat(${this.rows}, 1fr)`;
    const frag = document.createDocumentFragment();
    for (let r = 0; r < this.rows; r += 1) {
      for (let c = 0; c < this.cols; c += 1) {
        const el = document.createElement("div");
        el.className = "cell";
        el.setAttribute("data-testid", `cell-${r}-${c}`);
        el.dataset.row = String(r);
        el.dataset.col = String(c);
        el.dataset.label = "";
        frag.appendChild(el);
        this.cellEls.push(el);
      }
    }
    grid.appendChild(frag);
  }

  /** Size the overlay to the part of the image the grid covers (full cells only). */
  fitGrid() {
    const img = this.els.img;
    const apply = () => {
      const w = img.naturalWidth || this.cfg.grid.width || this.cols * this.cellSize;
      const h = img.naturalHeight || this.cfg.grid.height || this.rows * this.cellSize;
      const gw = Math.min(100, (100 * this.cols * this.cellSize) / w);
      const gh = Math.min(100, (100 * this.rows * this.cellSize) / h);
      this.els.grid.style.width = `${gw}%`;
      this.els.grid.style.height = `${gh}%`;
      this.root.style.setProperty("--frame-aspect", `${w} / ${h}`);
    };
    apply();
    if (!img.complete) img.addEventListener("load", apply, { once: true });
    img.addEventListener("error", () => {
      this.showError(`The frame image could not be loaded (${img.getAttribute("src")}).`);
    });
  }

  bindLegend() {
    this.root.querySelectorAll(".label-btn").forEach((btn) => {
      btn.addEventListener("click", () => this.selectLabel(btn.dataset.label || null));
    });
  }

  bindButtons() {
    this.els.undo.addEventListener("click", () => this.undo());
    this.els.redo.addEventListener("click", () => this.redo());
    this.els.copyPrev.addEventListener("click", () => this.copyPrevious());
    for (const which of ["prev", "next"]) {
      const el = this.els[which];
      if (el && el.tagName === "A") {
        el.addEventListener("click", (e) => {
          if (e.button !== 0 || e.ctrlKey || e.metaKey || e.shiftKey) return; // new tab: let it be
          e.preventDefault();
          this.navigate(el.getAttribute("href"));
        });
      }
    }
    this.els.errorRetry.addEventListener("click", () => {
      if (!this.ready) this.load();
      else this.queue.retryNow();
    });
    this.els.saveRetry.addEventListener("click", () => this.queue.retryNow());
    this.els.errorDismiss.addEventListener("click", () => this.hideError());
  }

  // ------------------------------------------------------------------ loading

  async load() {
    clearTimeout(this.loadTimer);
    this.showState("loading", {});
    try {
      const data = await fetchJson(this.cfg.api_labels_url);
      this.applyServerCells((data && data.cells) || []);
      this.completeAtLoad = this.cells.every((v) => v !== null);
      this.updateProgressLocally();
      this.ready = true;
      this.root.dataset.ready = "true";
      this.hideError();
      if (data && data.rows !== undefined && (data.rows !== this.rows || data.cols !== this.cols)) {
        this.showError(
          `The server's grid is ${data.rows}x${data.cols} cells but this page drew ` +
            `${this.rows}x${this.cols}; labels outside the page grid are not shown.`,
        );
      }
      if (!this.writable) {
        this.showNotice("Read-only: you may look at this frame but not label it.", { sticky: true });
      }
      this.showState("saved", { pending: 0 });
    } catch (err) {
      // Painting waits for the labels: a stroke on an unknown state could undo someone's work.
      let message = `Could not load this frame's labels: ${err.message}.`;
      if (isTransient(err.status)) {
        this.loadAttempt = (this.loadAttempt || 0) + 1;
        const delay = Math.min(RETRY_BASE_MS * 2 ** (this.loadAttempt - 1), RETRY_MAX_MS);
        this.loadTimer = setTimeout(() => this.load(), delay);
        message += ` Trying again in ${Math.max(1, Math.round(delay / 1000))} s.`;
      }
      this.showError(message, { retry: true, login: err.status === 401 });
      this.showState("error", { message: "labels not loaded" });
    }
  }

  applyServerCells(list) {
    const next = new Array(this.rows * this.cols).fill(null);
    for (const cell of list) {
      if (cell.row < 0 || cell.row >= this.rows || cell.col < 0 || cell.col >= this.cols) continue;
      next[cell.row * this.cols + cell.col] = cell.label ?? null;
    }
    next.forEach((label, i) => {
      if (this.cells[i] !== label) this.setCell(i, label);
    });
    this.updateProgressLocally();
  }

  // ------------------------------------------------------------------ painting

  setCell(i, label) {
    this.cells[i] = label;
    this.cellEls[i].dataset.label = label || "";
  }

  selectLabel(name) {
    if (name && !this.labelNames.includes(name)) name = this.labelNames[0] || null;
    this.current = name;
    this.root.dataset.current = name || "";
    this.root.querySelectorAll(".label-btn").forEach((btn) => {
      const on = (btn.dataset.label || null) === name;
      btn.classList.toggle("active", on);
      btn.setAttribute("aria-checked", on ? "true" : "false");
    });
    try {
      localStorage.setItem(SELECTED_KEY, name || "");
    } catch {
      /* private mode: remembering the choice is a nicety */
    }
  }

  restoreSelected() {
    let saved = null;
    try {
      saved = localStorage.getItem(SELECTED_KEY);
    } catch {
      saved = null;
    }
    if (saved === "") return null;
    if (saved && this.labelNames.includes(saved)) return saved;
    return this.labelNames[0] || null;
  }

  cellAt(clientX, clientY) {
    const rect = this.els.grid.getBoundingClientRect();
    if (!rect.width || !rect.height) return null;
    const c = Math.floor(((clientX - rect.left) / rect.width) * this.cols);
    const r = Math.floor(((clientY - rect.top) / rect.height) * this.rows);
    if (r < 0 || r >= this.rows || c < 0 || c >= this.cols) return null;
    return [r, c];
  }

  bindPointer() {
    const grid = this.els.grid;
    grid.addEventListener("contextmenu", (e) => e.preventDefault());
    grid.addEventListener("pointerdown", (e) => {
      if (!this.ready || !this.writable) return;
      if (e.pointerType === "mouse" && e.button !== 0 && e.button !== 2) return;
      if (this.stroke) this.endStroke();
      e.preventDefault();
      try {
        grid.setPointerCapture(e.pointerId);
      } catch {
        /* synthetic events have no capturable pointer */
      }
      // The right button erases, whatever label is selected.
      const label = e.pointerType === "mouse" && e.button === 2 ? null : this.current;
      this.stroke = { pointerId: e.pointerId, label, changes: new Map(), last: null };
      this.strokeTo(e.clientX, e.clientY);
    });
    const move = (e) => {
      if (!this.stroke || e.pointerId !== this.stroke.pointerId) return;
      const events = typeof e.getCoalescedEvents === "function" ? e.getCoalescedEvents() : [];
      for (const ev of events.length ? events : [e]) this.strokeTo(ev.clientX, ev.clientY);
    };
    grid.addEventListener("pointermove", move);
    const end = (e) => {
      if (this.stroke && e.pointerId === this.stroke.pointerId) this.endStroke();
    };
    grid.addEventListener("pointerup", end);
    grid.addEventListener("pointercancel", end);
    grid.addEventListener("lostpointercapture", end);
  }

  strokeTo(x, y) {
    const hit = this.cellAt(x, y);
    if (!hit) {
      this.stroke.last = null;
      return;
    }
    const from = this.stroke.last || hit;
    // Walk every cell between the last one and this one, so a fast drag leaves no gaps.
    for (const [r, c] of cellLine(from, hit)) this.paint(r, c);
    this.stroke.last = hit;
  }

  paint(r, c) {
    const i = r * this.cols + c;
    const changes = this.stroke.changes;
    const label = this.stroke.label;
    if (changes.has(i)) return;
    const before = this.cells[i];
    if (before === label) return;
    changes.set(i, { row: r, col: c, before, after: label });
    this.setCell(i, label);
  }

  endStroke() {
    const stroke = this.stroke;
    this.stroke = null;
    if (!stroke || !stroke.changes.size) {
      if (this.queue.pending === 0) this.maybeNavigate();
      return;
    }
    this.commit([...stroke.changes.values()]);
  }

  /** Record a finished change as one undo step and queue its PUT. */
  commit(changes) {
    this.undoStack.push(changes);
    this.redoStack = [];
    this.send(changes, "after");
    this.updateUndoButtons();
  }

  send(changes, side) {
    this.queue.push(changes.map((ch) => ({ row: ch.row, col: ch.col, label: ch[side] })));
    this.updateProgressLocally();
  }

  undo() {
    if (!this.writable) return;
    if (this.stroke) this.endStroke();
    const changes = this.undoStack.pop();
    if (!changes) return;
    for (const ch of changes) this.setCell(ch.row * this.cols + ch.col, ch.before);
    this.redoStack.push(changes);
    this.send(changes, "before");
    this.updateUndoButtons();
  }

  redo() {
    if (!this.writable) return;
    if (this.stroke) this.endStroke();
    const changes = this.redoStack.pop();
    if (!changes) return;
    for (const ch of changes) this.setCell(ch.row * this.cols + ch.col, ch.after);
    this.undoStack.push(changes);
    this.send(changes, "after");
    this.updateUndoButtons();
  }

  updateUndoButtons() {
    this.els.undo.disabled = !this.undoStack.length;
    this.els.redo.disabled = !this.redoStack.length;
  }

  /** Paint the previous sampled frame's labels onto this one, as one undoable stroke.
   *
   * Cells the previous frame labels take its label; cells it leaves empty keep theirs.
   */
  async copyPrevious() {
    if (!this.ready || !this.writable) return;
    const url = this.prevLabelsUrl();
    if (!url) {
      this.showNotice("This is the first sampled frame: there is no previous frame to copy.");
      return;
    }
    if (this.stroke) this.endStroke();
    this.els.copyPrev.disabled = true;
    try {
      const data = await fetchJson(url);
      const changes = [];
      for (const cell of (data && data.cells) || []) {
        if (cell.label == null) continue;
        if (cell.row < 0 || cell.row >= this.rows || cell.col < 0 || cell.col >= this.cols) continue;
        const i = cell.row * this.cols + cell.col;
        if (this.cells[i] === cell.label) continue;
        changes.push({ row: cell.row, col: cell.col, before: this.cells[i], after: cell.label });
      }
      if (!data || !data.cells || !data.cells.length) {
        this.showNotice("The previous frame has no labels of yours to copy.");
        return;
      }
      if (!changes.length) {
        this.showNotice("This frame already matches the previous one.");
        return;
      }
      for (const ch of changes) this.setCell(ch.row * this.cols + ch.col, ch.after);
      this.commit(changes);
      this.showNotice(`Copied ${changes.length} cell${changes.length === 1 ? "" : "s"} from the previous frame (Z undoes).`);
    } catch (err) {
      this.showError(`Could not read the previous frame's labels: ${err.message}`);
    } finally {
      this.els.copyPrev.disabled = false;
    }
  }

  prevLabelsUrl() {
    if (this.cfg.prev_labels_url) return this.cfg.prev_labels_url;
    const prev = this.cfg.prev_url;
    if (!prev) return null;
    // /annotate/{frame_id} -> /api/frames/{frame_id}/labels, keeping any query string.
    const m = /\/annotate\/([^/?#]+)/.exec(prev);
    if (!m) return null;
    return this.cfg.api_labels_url.replace(
      new RegExp(`/frames/${String(this.cfg.frame.id).replace(/[.*+?^${}()|[\]\\]/g, "\\$&")}/`),
      `/frames/${m[1]}/`,
    );
  }

  // ------------------------------------------------------------------ saving

  /** Read the session's current CSRF token from a fresh copy of this page. */
  async refreshCsrf() {
    const resp = await fetch(window.location.href, { credentials: "same-origin", cache: "no-store" });
    if (!resp.ok) return;
    const html = await resp.text();
    const doc = new DOMParser().parseFromString(html, "text/html");
    const token = doc.querySelector('meta[name="csrf-token"]')?.content;
    if (token) {
      this.csrf = token;
      this.queue.csrf = token;
    }
  }

  hasUnsaved() {
    return this.queue.pending > 0 || Boolean(this.stroke && this.stroke.changes.size);
  }

  saved(data, drained) {
    if (data && data.progress && typeof data.progress.done === "number") {
      this.setProgress(data.progress);
    }
    // With nothing else in flight the server's answer is the truth: adopt it, so a second tab
    // or a rejected cell can never leave the page showing what is not stored.
    if (drained && !this.stroke && data && Array.isArray(data.cells)) {
      this.applyServerCells(data.cells);
    }
  }

  rejected(err) {
    this.showError(
      `A change was refused and not saved (${err.message}). The page now shows the labels the server holds.`,
    );
    // Forget the local history: it may refer to a state that never existed on the server.
    this.undoStack = [];
    this.redoStack = [];
    this.updateUndoButtons();
    this.resync();
  }

  async resync() {
    await this.queue.drained();
    try {
      const data = await fetchJson(this.cfg.api_labels_url);
      if (!this.stroke && this.queue.pending === 0) this.applyServerCells((data && data.cells) || []);
    } catch (err) {
      this.showError(`Could not reload the labels: ${err.message}`);
    }
  }

  showState(state, info = {}) {
    this.state = state;
    const el = this.els.state;
    const n = info.pending || 0;
    const changes = `${n} change${n === 1 ? "" : "s"}`;
    el.dataset.state = state;
    el.dataset.pending = String(n);
    let text;
    switch (state) {
      case "loading":
        text = "Loading labels…";
        break;
      case "saving":
        text = n > 1 ? `Saving… (${changes} queued)` : "Saving…";
        break;
      case "saved":
        text = "All changes saved";
        break;
      case "retrying":
        text = `Unsaved: ${changes} · ${info.message || "save failed"} · retry ${info.attempt + 1} in ${Math.max(1, Math.round(info.delay / 1000))} s`;
        break;
      default:
        text = n ? `Not saved: ${changes} · ${info.message || ""}` : `Error: ${info.message || ""}`;
    }
    el.textContent = text;
    el.title = text;
    this.els.saveRetry.hidden = state !== "retrying"; // the error banner has its own button
    if (state === "error" && info.retry && !info.quiet) {
      this.showError(
        `Your changes are not saved: ${info.message}.` +
          (info.status === 401 ? " Your session may have expired: log in again in another tab, then press Retry." : " Press Retry to try again."),
        { retry: true },
      );
    }
    if (state === "saved") {
      if (this.errorKind === "save") this.hideError();
      this.maybeNavigate();
    }
  }

  showError(message, { retry = false, login = false } = {}) {
    this.els.errorMsg.textContent = message;
    if (login) {
      const a = document.createElement("a");
      a.href = `/login?next=${encodeURIComponent(location.pathname)}`;
      a.textContent = " Log in again.";
      this.els.errorMsg.appendChild(a);
    }
    this.errorKind = retry ? "save" : "info";
    this.els.errorRetry.hidden = !retry;
    // "Your changes are not saved" stays until they are: it cannot be waved away.
    this.els.errorDismiss.hidden = retry;
    this.els.error.hidden = false;
  }

  hideError() {
    this.els.error.hidden = true;
    this.errorKind = null;
  }

  showNotice(message, { sticky = false } = {}) {
    const el = this.els.notice;
    if (!el) return;
    el.textContent = message;
    el.hidden = false;
    clearTimeout(this.noticeTimer);
    if (!sticky) {
      this.noticeTimer = setTimeout(() => {
        el.hidden = true;
      }, 6000);
    }
  }

  setProgress(p) {
    this.progress = { done: p.done, assigned: p.assigned ?? this.progress?.assigned ?? 0 };
    const el = this.els.progress;
    el.dataset.done = String(this.progress.done);
    el.dataset.assigned = String(this.progress.assigned);
    el.textContent = `${this.progress.done} / ${this.progress.assigned} frames done`;
  }

  /** Keep the counters current between page loads.
   *
   * The backend counts an assigned frame as done when every cell of the grid is labelled
   * (`project_svc.progress`); the page applies the same rule to this frame, relative to the
   * count it was given, unless the context says the frame is not assigned to this user.
   */
  updateProgressLocally() {
    const labelled = this.cells.filter((v) => v !== null).length;
    const total = this.cells.length;
    const count = this.els.cellCount;
    if (count) {
      count.dataset.labelled = String(labelled);
      count.dataset.total = String(total);
      count.textContent = `${labelled} / ${total} cells labelled`;
    }
    if (!this.progress || this.cfg.frame.assigned === false) return;
    const base = this.cfg.progress.done - (this.completeAtLoad ? 1 : 0);
    const done = Math.max(0, base + (labelled === total ? 1 : 0));
    if (done !== this.progress.done) this.setProgress({ done, assigned: this.progress.assigned });
  }

  // ------------------------------------------------------------------ navigation & keys

  navigate(url) {
    if (!url) return;
    if (this.stroke) this.endStroke();
    if (!this.hasUnsaved()) {
      window.location.assign(url);
      return;
    }
    this.pendingNav = url;
    this.showNotice("Saving your changes before moving on…");
  }

  maybeNavigate() {
    if (this.pendingNav && !this.hasUnsaved()) {
      const url = this.pendingNav;
      this.pendingNav = null;
      window.location.assign(url);
    }
  }

  bindKeys() {
    const byKey = new Map(this.cfg.labels.map((l) => [String(l.key), l.name]));
    document.addEventListener("keydown", (e) => {
      const t = e.target;
      if (t && (t.isContentEditable || /^(INPUT|TEXTAREA|SELECT)$/.test(t.tagName))) return;
      if (e.altKey || e.metaKey) return;
      let key = e.key.length === 1 ? e.key.toLowerCase() : e.key;
      // Digits by position too, for layouts where they need Shift (AZERTY).
      const digit = /^(?:Digit|Numpad)(\d)$/.exec(e.code || "");
      if (digit && !/^\d$/.test(key)) key = digit[1];
      if (e.ctrlKey) {
        // Ctrl+Z / Ctrl+Shift+Z / Ctrl+Y, as in other editors.
        if (key === "z") this.handled(e, () => (e.shiftKey ? this.redo() : this.undo()));
        else if (key === "y") this.handled(e, () => this.redo());
        return;
      }
      if (byKey.has(key)) return this.handled(e, () => this.selectLabel(byKey.get(key)));
      switch (key) {
        case "0":
          return this.handled(e, () => this.selectLabel(null));
        case "z":
          return this.handled(e, () => (e.shiftKey ? this.redo() : this.undo()));
        case "y":
          return this.handled(e, () => this.redo());
        case "c":
          if (!e.repeat) this.handled(e, () => this.copyPrevious());
          return;
        case "ArrowLeft":
        case "j":
          if (!e.repeat) this.handled(e, () => this.navigate(this.cfg.prev_url));
          else e.preventDefault();
          return;
        case "ArrowRight":
        case "k":
          if (!e.repeat) this.handled(e, () => this.navigate(this.cfg.next_url));
          else e.preventDefault();
          return;
        default:
      }
    });
  }

  handled(e, fn) {
    e.preventDefault();
    fn();
  }
}

/** Cells on the straight line from `a` to `b` (inclusive), 8-connected (Bresenham). */
export function cellLine([r0, c0], [r1, c1]) {
  const out = [];
  const dr = Math.abs(r1 - r0);
  const dc = Math.abs(c1 - c0);
  const sr = r0 < r1 ? 1 : -1;
  const sc = c0 < c1 ? 1 : -1;
  let err = dc - dr;
  let r = r0;
  let c = c0;
  for (;;) {
    out.push([r, c]);
    if (r === r1 && c === c1) break;
    const e2 = 2 * err;
    if (e2 > -dr) {
      err -= dr;
      c += sc;
    }
    if (e2 < dc) {
      err += dc;
      r += sr;
    }
  }
  return out;
}

function boot() {
  const root = document.getElementById("annotate");
  const cfgEl = document.getElementById("annotate-config");
  if (!root || !cfgEl) return;
  let cfg;
  try {
    cfg = JSON.parse(cfgEl.textContent);
  } catch (err) {
    root.insertAdjacentText("afterbegin", `annotate: bad page config (${err.message})`);
    return;
  }
  const page = new AnnotatePage(root, cfg);
  window.monoobsAnnotate = page; // for debugging from the console
  page.start();
}

if (typeof document !== "undefined") boot();
