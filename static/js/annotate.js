// The annotation page's entry: paint the cells of one frame wall/floor/ceiling/object.
//
// State lives in the browser (one label or null per cell, `GridPainter`) and is pushed to the
// labels API one stroke at a time: a stroke (a click, or a drag across cells) is one undo step
// and one PUT carrying every cell it changed, sent through the ordered `SaveQueue`.  This module
// only wires the parts together:
//   frame-viewer.js  the frame, its overlay, zoom/pan, opacity, hold-to-hide (the shared viewer)
//   paint.js         the cell model and strokes      undo.js        the undo history
//   save-queue.js    ordered, retried PUTs           navigation.js  Prev/Next waiting for the save
//   keys.js          the shortcuts (one table, also the `?` help, help.js)
//   status.js        save indicator, error banner, notices           api.js  HTTP helpers
// docs/annotation.md describes the behaviour, the keys and the data-testid hooks.
// The colours are the label set's own (`labels[].color` from the server), nothing else.

import { fetchJson, freshCsrfToken, isTransient } from "./api.js";
import { FrameViewer } from "./frame-viewer.js";
import { HelpOverlay } from "./help.js";
import { Keymap } from "./keys.js";
import { Navigator, prevLabelsUrl } from "./navigation.js";
import { GridPainter } from "./paint.js";
import { SaveQueue, backoff } from "./save-queue.js";
import { StatusBar } from "./status.js";
import { UndoHistory } from "./undo.js";
import { attachPrelabels } from "./prelabel.js";
import { ReviewView, withAsMe } from "./review-view.js";

const SELECTED_KEY = "monoobs.annotate.label";
const OPACITY_KEY = "monoobs.annotate.opacity";

function $(sel, root = document) {
  return root.querySelector(sel);
}

function stored(key) {
  try {
    return localStorage.getItem(key);
  } catch {
    return null; // private mode: remembering is a nicety
  }
}

function store(key, value) {
  try {
    localStorage.setItem(key, value);
  } catch {
    /* private mode */
  }
}

class AnnotatePage {
  constructor(root, cfg) {
    this.root = root;
    this.cfg = cfg;
    this.labelNames = cfg.labels.map((l) => l.name);
    this.ready = false; // labels loaded
    this.canWrite = cfg.can_write !== false;
    // Reviewers and admins (cfg.review) look first: the page is read-only until "label as me"
    // is on, and always while it shows someone else's labels or a combined view.
    this.review = cfg.review ? new ReviewView(this) : null;
    this.showingOther = this.review ? this.review.showingOther : cfg.view_labels_url && cfg.view_labels_url !== cfg.api_labels_url;
    this.writable = this.canWrite && !this.showingOther && (!this.review || Boolean(cfg.review.label_as_me));
    root.dataset.writable = String(this.writable);
    this.progress = cfg.progress ? { ...cfg.progress } : null;
    this.completeAtLoad = false;
    this.current = this.restoreSelected();
    const t = (id) => $(`[data-testid="${id}"]`, root);
    this.els = {
      undo: t("undo"),
      redo: t("redo"),
      copyPrev: t("copy-prev"),
      prev: t("prev"),
      next: t("next"),
      progress: t("progress"),
      cellCount: t("cells-labelled"),
      hover: t("hover-cell"),
    };
    this.status = new StatusBar({
      state: t("save-state"),
      saveRetry: t("save-retry"),
      error: t("error"),
      errorMsg: t("error-message"),
      errorRetry: t("error-retry"),
      errorDismiss: t("error-dismiss"),
      notice: t("notice"),
    });
    this.csrf = cfg.csrf_token || $('meta[name="csrf-token"]')?.content || "";
    this.queue = new SaveQueue({
      url: cfg.api_labels_url,
      csrf: this.csrf,
      onState: (state, info) => this.showState(state, info),
      onSaved: (data, drained) => this.saved(data, drained),
      onRejected: (err) => this.rejected(err),
    });
    this.queue.beforeRetry = () => this.refreshCsrf();
    this.history = new UndoHistory();
    this.nav = new Navigator({
      busy: () => this.hasUnsaved(),
      beforeLeave: () => this.endStroke(),
      notify: (msg) => this.status.showNotice(msg),
    });
    const g = cfg.grid;
    this.viewer = new FrameViewer(t("stage"), {
      image: cfg.frame.image_url,
      alt: `Frame ${cfg.frame.index}`,
      rows: g.rows,
      cols: g.cols,
      cellSize: g.cell_size || 80,
      width: g.width,
      height: g.height,
      colors: Object.fromEntries(cfg.labels.map((l) => [l.name, l.color])),
      letters: Object.fromEntries(cfg.labels.map((l) => [l.name, l.name.slice(0, 1).toUpperCase()])),
      mode: this.writable ? "paint" : "read",
      opacity: this.restoreOpacity(),
      fillWindow: true,
      canPaint: () => this.ready && this.writable,
      onPaintStart: ({ erase }) => this.painter.begin(erase ? null : this.current),
      onPaintMove: (hit) => this.painter.to(hit),
      onPaintEnd: () => this.endStroke(),
      onHover: (cell) => this.showHover(cell),
      onImageError: (url) => this.status.showError(`The frame image could not be loaded (${url}).`),
      onViewChange: ({ opacity }) => store(OPACITY_KEY, String(opacity)),
    });
    this.painter = new GridPainter({ rows: g.rows, cols: g.cols, onChange: (i, v) => this.viewer.setValue(i, v) });
    this.keys = new Keymap();
  }

  // ------------------------------------------------------------------ setup

  start() {
    this.viewer.renderControls(this.root.querySelector('[data-testid="view-controls"]'));
    this.bindLegend();
    this.bindButtons();
    this.bindKeys();
    window.addEventListener("beforeunload", (e) => {
      if (this.hasUnsaved()) {
        e.preventDefault();
        e.returnValue = ""; // older browsers want a value
      }
    });
    window.addEventListener("online", () => this.queue.retryNow());
    this.selectLabel(this.current);
    this.updateUndoButtons();
    if (this.cfg.prelabel_url) this.prelabels = attachPrelabels(this);
    this.load();
  }

  bindLegend() {
    const byName = new Map(this.cfg.labels.map((l) => [l.name, l.color]));
    this.root.querySelectorAll(".label-btn").forEach((btn) => {
      const color = byName.get(btn.dataset.label);
      const swatch = btn.querySelector(".swatch");
      if (color && swatch) swatch.style.background = color;
      btn.addEventListener("click", () => this.selectLabel(btn.dataset.label || null));
    });
  }

  bindButtons() {
    this.els.undo.addEventListener("click", () => this.undo());
    this.els.redo.addEventListener("click", () => this.redo());
    this.els.copyPrev.addEventListener("click", () => this.copyPrevious());
    this.nav.bindLinks(this.els.prev, this.els.next);
    this.status.els.errorRetry.addEventListener("click", () => {
      if (!this.ready) this.load();
      else this.queue.retryNow();
    });
    this.status.els.saveRetry.addEventListener("click", () => this.queue.retryNow());
    $('[data-testid="help-button"]', this.root)?.addEventListener("click", () => this.help.toggle());
    if (this.els.next && this.els.next.tagName !== "A") this.els.next.addEventListener("click", () => this.goNext());
    $('[data-testid="next-unlabelled"]', this.root)?.addEventListener("click", () => this.nextUnlabelled());
    this.review?.start();
    this.syncWritable();
  }

  bindKeys() {
    const edit = "Label";
    const labelKeys = this.cfg.labels.map((l) => ({
      keys: [String(l.key).toLowerCase()],
      show: String(l.key),
      label: `Pick ${l.name}`,
      group: edit,
      down: () => this.selectLabel(l.name),
    }));
    const nav = "Frames";
    this.keys.add(
      labelKeys,
      { keys: ["0"], show: "0", label: "Pick the eraser (clear cells)", group: edit, down: () => this.selectLabel(null) },
      { keys: ["z"], shift: false, show: "Z", label: "Undo the last stroke", group: edit, down: () => this.undo() },
      { keys: ["z"], shift: true, show: "Shift+Z", label: "Redo", group: edit, down: () => this.redo() },
      { keys: ["y"], show: "Y", label: "Redo", group: edit, down: () => this.redo() },
      { keys: ["z"], ctrl: true, shift: false, show: "Ctrl+Z", label: "Undo", group: edit, down: () => this.undo() },
      { keys: ["z"], ctrl: true, shift: true, show: "Ctrl+Shift+Z", label: "Redo", group: edit, down: () => this.redo() },
      { keys: ["y"], ctrl: true, show: "Ctrl+Y", label: "Redo", group: edit, down: () => this.redo() },
      { keys: ["c"], show: "C", label: "Copy the previous frame's labels", group: edit, repeat: false, down: () => this.copyPrevious() },
      { keys: ["ArrowLeft", "j"], show: "← / J", label: "Previous sampled frame", group: nav, repeat: false, down: () => this.goPrev() },
      { keys: ["ArrowRight", "k"], show: "→ / K", label: "Next sampled frame", group: nav, repeat: false, down: () => this.goNext() },
      { keys: ["n"], show: "N", label: "Next frame you have not finished labelling", group: nav, repeat: false, down: () => this.nextUnlabelled() },
      ...(this.review ? [{ keys: ["l"], show: "L", label: "Label as me on / off (reviewers, admins)", group: edit, repeat: false, down: () => this.setLabelAsMe(!this.writable) }] : []),
      this.viewer.keyBindings(),
      { keys: ["?"], show: "?", label: "Show or hide this help", group: "Help", down: () => this.help.toggle() },
      { keys: ["Escape"], show: "Esc", label: "Close this help", group: "Help", down: () => this.help.close() },
    );
    const mouse = {
      group: "Mouse",
      items: [
        { show: "Click / drag", label: "Paint the selected label (touch and pen too)" },
        { show: "Right-click / right-drag", label: "Erase cells, whatever label is selected" },
        { show: "Wheel", label: "Zoom about the pointer" },
        { show: "Middle-drag, Space + drag", label: "Pan the zoomed frame" },
      ],
    };
    this.help = new HelpOverlay($('[data-testid="help"]', this.root), [...this.keys.help(), mouse]);
  }

  // ------------------------------------------------------------------ loading

  async load() {
    clearTimeout(this.loadTimer);
    this.showState("loading", {});
    try {
      let data;
      if (this.review && this.review.view) {
        data = await this.review.loadCombined(); // the consensus; nothing here is the caller's to edit
        this.painter.adopt([]);
      } else {
        data = await fetchJson(this.cfg.view_labels_url || this.cfg.api_labels_url);
        this.painter.adopt((data && data.cells) || []);
      }
      this.completeAtLoad = this.painter.complete;
      this.updateProgressLocally();
      this.ready = true;
      this.root.dataset.ready = "true";
      this.status.hideError();
      const { rows, cols } = this.painter;
      if (data && data.rows !== undefined && (data.rows !== rows || data.cols !== cols)) {
        this.status.showError(
          `The server's grid is ${data.rows}x${data.cols} cells but this page drew ` +
            `${rows}x${cols}; labels outside the page grid are not shown.`,
        );
      }
      if (!this.canWrite) {
        this.status.showNotice("Read-only: you may look at this frame but not label it.", { sticky: true });
      }
      this.showState("saved", { pending: 0 });
    } catch (err) {
      // Painting waits for the labels: a stroke on an unknown state could undo someone's work.
      let message = `Could not load this frame's labels: ${err.message}.`;
      if (isTransient(err.status)) {
        this.loadAttempt = (this.loadAttempt || 0) + 1;
        const delay = backoff(this.loadAttempt);
        this.loadTimer = setTimeout(() => this.load(), delay);
        message += ` Trying again in ${Math.max(1, Math.round(delay / 1000))} s.`;
      }
      this.status.showError(message, { retry: true, login: err.status === 401 });
      this.showState("error", { message: "labels not loaded" });
    }
  }

  adopt(list) {
    this.painter.adopt(list);
    this.updateProgressLocally();
  }

  // ------------------------------------------------------------------ painting and history

  selectLabel(name) {
    if (name && !this.labelNames.includes(name)) name = this.labelNames[0] || null;
    this.current = name;
    this.root.dataset.current = name || "";
    this.root.querySelectorAll(".label-btn").forEach((btn) => {
      const on = (btn.dataset.label || null) === name;
      btn.classList.toggle("active", on);
      btn.setAttribute("aria-checked", on ? "true" : "false");
    });
    store(SELECTED_KEY, name || "");
  }

  restoreSelected() {
    const saved = stored(SELECTED_KEY);
    if (saved === "") return null;
    if (saved && this.labelNames.includes(saved)) return saved;
    return this.labelNames[0] || null;
  }

  restoreOpacity() {
    const v = Number(stored(OPACITY_KEY));
    return stored(OPACITY_KEY) !== null && Number.isFinite(v) && v >= 0 && v <= 1 ? v : 0.4;
  }

  endStroke() {
    if (!this.painter.painting) return;
    const changes = this.painter.end();
    if (changes) this.commit(changes);
    else if (this.queue.pending === 0) this.nav.settled();
  }

  /** Record a finished change as one undo step and queue its PUT. */
  commit(changes) {
    this.history.push(changes);
    this.send(changes, "after");
    this.updateUndoButtons();
  }

  send(changes, side) {
    this.queue.push(changes.map((ch) => ({ row: ch.row, col: ch.col, label: ch[side] })));
    this.updateProgressLocally();
  }

  undo() {
    this.step("undo", "before");
  }

  redo() {
    this.step("redo", "after");
  }

  step(which, side) {
    if (!this.writable) return;
    this.endStroke();
    const changes = this.history[which]();
    if (!changes) return;
    this.painter.applyChanges(changes, side);
    this.send(changes, side);
    this.updateUndoButtons();
  }

  updateUndoButtons() {
    this.els.undo.disabled = !this.history.canUndo;
    this.els.redo.disabled = !this.history.canRedo;
  }

  /** Paint the previous sampled frame's labels onto this one, as one undoable stroke.
   *
   * Cells the previous frame labels take its label; cells it leaves empty keep theirs.
   */
  async copyPrevious() {
    if (!this.ready || !this.writable) return;
    const url = prevLabelsUrl(this.cfg);
    if (!url) {
      this.status.showNotice("This is the first sampled frame: there is no previous frame to copy.");
      return;
    }
    this.endStroke();
    this.els.copyPrev.disabled = true;
    try {
      const data = await fetchJson(url);
      const cells = (data && data.cells) || [];
      if (!cells.length) {
        this.status.showNotice("The previous frame has no labels of yours to copy.");
        return;
      }
      const changes = this.painter.changesFor(cells);
      if (!changes.length) {
        this.status.showNotice("This frame already matches the previous one.");
        return;
      }
      this.painter.applyChanges(changes, "after");
      this.commit(changes);
      this.status.showNotice(`Copied ${changes.length} cell${changes.length === 1 ? "" : "s"} from the previous frame (Z undoes).`);
    } catch (err) {
      this.status.showError(`Could not read the previous frame's labels: ${err.message}`);
    } finally {
      this.els.copyPrev.disabled = false;
    }
  }

  // ------------------------------------------------------------------ saving

  /** After logging in again (in another tab) the session has a new CSRF token. */
  async refreshCsrf() {
    const token = await freshCsrfToken();
    if (token) {
      this.csrf = token;
      this.queue.csrf = token;
    }
  }

  hasUnsaved() {
    return this.queue.pending > 0 || this.painter.strokeSize > 0;
  }

  showState(state, info) {
    this.status.showState(state, info);
    if (state === "saved") this.nav.settled();
  }

  saved(data, drained) {
    if (data && data.progress && typeof data.progress.done === "number") this.setProgress(data.progress);
    // With nothing else in flight the server's answer is the truth: adopt it, so a second tab
    // or a rejected cell can never leave the page showing what is not stored.
    if (drained && !this.painter.painting && data && Array.isArray(data.cells)) this.adopt(data.cells);
  }

  rejected(err) {
    this.status.showError(
      `A change was refused and not saved (${err.message}). The page now shows the labels the server holds.`,
    );
    // Forget the local history: it may refer to a state that never existed on the server.
    this.history.clear();
    this.updateUndoButtons();
    this.resync();
  }

  async resync() {
    await this.queue.drained();
    try {
      const data = await fetchJson(this.cfg.api_labels_url);
      if (!this.painter.painting && this.queue.pending === 0) this.adopt((data && data.cells) || []);
    } catch (err) {
      this.status.showError(`Could not reload the labels: ${err.message}`);
    }
  }

  // ------------------------------------------------------------------ counters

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
    if (this.review && this.review.view) return; // the combined views show no one's own cells
    const labelled = this.painter.labelled;
    const total = this.painter.cells.length;
    const count = this.els.cellCount;
    if (count) {
      count.dataset.labelled = String(labelled);
      count.dataset.total = String(total);
      const whose = this.showingOther && this.review ? ` by ${this.review.review.annotator}` : this.showingOther ? " by them" : "";
      count.textContent = `${labelled} / ${total} cells labelled${whose}`;
    }
    // someone else's labels on screen: the caller's progress is not theirs to change
    if (!this.progress || this.cfg.frame.assigned === false || this.showingOther) return;
    const base = this.cfg.progress.done - (this.completeAtLoad ? 1 : 0);
    const done = Math.max(0, base + (labelled === total ? 1 : 0));
    if (done !== this.progress.done) this.setProgress({ done, assigned: this.progress.assigned });
  }

  showHover(cell) {
    const el = this.els.hover;
    if (!el) return;
    const combined = this.review?.hoverText(cell);
    el.textContent = combined || (cell ? `cell ${cell.row}, ${cell.col}${cell.value ? ` · ${cell.value}` : ""}` : "");
  }

  // ------------------------------------------------------------------ navigation and review

  goPrev() {
    if (this.cfg.prev_url) this.nav.go(this.cfg.prev_url);
    else this.status.showNotice(`This is the first sampled frame of ${this.videoName()}.`);
  }

  goNext() {
    if (this.cfg.next_url) {
      this.nav.go(this.cfg.next_url);
      return;
    }
    const nextVideo = this.cfg.next_video;
    if (nextVideo && this.endNoticeShown) {
      this.nav.go(nextVideo.url); // asked once already: cross into the next video
      return;
    }
    this.endNoticeShown = true; // a second Next within the notice's 6 s crosses over
    clearTimeout(this.endNoticeTimer);
    this.endNoticeTimer = setTimeout(() => { this.endNoticeShown = false; }, 6000);
    this.status.showNotice(
      `This is the last sampled frame of ${this.videoName()}` +
        `${this.cfg.video ? ` (${this.cfg.video.sampled} of ${this.cfg.video.sampled})` : ""}. ` +
        (nextVideo
          ? `Press K (or Next) again for the next video, ${nextVideo.name}; N for the next frame you have not finished.`
          : "It is the project's last video: press N for the next frame you have not finished labelling."),
    );
  }

  videoName() {
    return this.cfg.video ? this.cfg.video.name : "this video";
  }

  /** Jump to the next frame (after this one, wrapping round) the caller has not fully labelled. */
  async nextUnlabelled() {
    if (!this.cfg.next_unlabelled_url) return;
    try {
      const data = await fetchJson(this.cfg.next_unlabelled_url);
      if (data && data.annotate_url) {
        const keep = new URL(window.location.href).searchParams;
        const u = new URL(data.annotate_url, window.location.origin);
        keep.forEach((v, k) => u.searchParams.set(k, v));
        this.nav.go(u.pathname + u.search);
      } else {
        this.status.showNotice("Every other frame is fully labelled by you: nothing left to label.");
      }
    } catch (err) {
      this.status.showError(`Could not find the next unlabelled frame: ${err.message}`);
    }
  }

  /** Buttons and hints that only make sense while the page may label. */
  syncWritable() {
    if (this.els.copyPrev && this.cfg.prev_url) this.els.copyPrev.disabled = !this.writable;
    const hint = this.root.querySelector(".ann-hint");
    if (hint && this.review) {
      hint.textContent = this.writable
        ? "Drag to paint, right-drag to erase; press ? for every shortcut."
        : "Read-only: drag to pan, wheel to zoom; press ? for every shortcut.";
    }
  }

  /** "Label as me" on or off (reviewers, admins): the viewer paints or only looks. */
  setLabelAsMe(on) {
    if (!this.review || !this.canWrite) return;
    if (on && this.showingOther) {
      // someone else's labels are on screen: reload on the caller's own, labelling
      this.nav.go(withAsMe(`/annotate/${this.cfg.frame.id}`, true));
      return;
    }
    if (!on) this.endStroke();
    this.writable = on;
    this.root.dataset.writable = String(on);
    this.viewer.setMode(on ? "paint" : "read");
    this.syncWritable();
    if (this.review.asMe) this.review.asMe.checked = on;
    this.cfg.prev_url = withAsMe(this.cfg.prev_url, on);
    this.cfg.next_url = withAsMe(this.cfg.next_url, on);
    if (this.cfg.next_video) this.cfg.next_video.url = withAsMe(this.cfg.next_video.url, on);
    for (const link of [this.els.prev, this.els.next]) {
      if (link && link.tagName === "A") link.setAttribute("href", withAsMe(link.getAttribute("href"), on));
    }
    try {
      window.history.replaceState(null, "", withAsMe(window.location.pathname + window.location.search, on));
    } catch {
      /* a sandboxed page: the toggle still works */
    }
    this.review.describe();
  }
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
