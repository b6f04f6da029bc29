// The reviewer view of the annotation page: whose labels the page shows, "label as me",
// and the "all annotators" / consensus views.
//
// Reviewers and admins (the page's `review` context; annotators never get it, and the server
// refuses them another annotator's labels) pick what to show in `review-picker`:
//   a:NAME      one annotator's labels (`?annotator=NAME`), read-only
//   all         the consensus in the main viewer, the cells where annotators differ hatched
//               (`data-disagree="true"` on the cell), each annotator's grid in a small
//               read-only FrameViewer below it, and a per-cell breakdown on hover
//   consensus   the consensus alone, disagreements hatched
// Both come from GET /api/frames/{id}/adjudication (every annotator's label of each cell and
// the consensus, app/agreement).  Picking reloads the page with the new query, so the URL is
// always the view (and Prev / Next keep it).  "Label as me" (`label-as-me`, key L) is off by
// default: while off, the viewer is in read mode and nothing on the page sends a PUT.

import { fetchJson } from "./api.js";
import { FrameViewer } from "./frame-viewer.js";

/** `url` with `as_me=1` set (on) or removed (off); other parameters kept. */
export function withAsMe(url, on) {
  if (!url) return url;
  const u = new URL(url, window.location.origin);
  if (on) u.searchParams.set("as_me", "1");
  else u.searchParams.delete("as_me");
  return u.pathname + u.search + u.hash;
}

/** The annotation URL of this frame for a picker value (`a:NAME`, `all`, `consensus`). */
export function viewUrl(frameId, value, me) {
  const q = new URLSearchParams();
  if (value === "all" || value === "consensus") q.set("view", value);
  else if (value.startsWith("a:") && value.slice(2) !== me) q.set("annotator", value.slice(2));
  const s = q.toString();
  return `/annotate/${frameId}${s ? `?${s}` : ""}`;
}

/** Cells whose annotators do not all give the same label (two or more raters). */
export function disagreements(cells) {
  const out = [];
  cells.forEach((c, i) => {
    if (new Set(Object.values(c.labels || {})).size > 1) out.push(i);
  });
  return out;
}

export class ReviewView {
  /**
   * @param page the AnnotatePage (its cfg, viewer, status, nav, root)
   */
  constructor(page) {
    this.page = page;
    this.cfg = page.cfg;
    this.review = page.cfg.review;
    this.root = page.root;
    this.data = null; // the adjudication answer in "all" / "consensus"
    this.minis = [];
    const t = (id) => this.root.querySelector(`[data-testid="${id}"]`);
    this.picker = t("review-picker");
    this.asMe = t("label-as-me");
    this.state = t("review-state");
    this.grids = t("review-grids");
  }

  /** "all" / "consensus", or null for one annotator's labels. */
  get view() {
    return this.review.view || null;
  }

  /** Whether the page shows someone else's labels (or a combined view): never writable. */
  get showingOther() {
    return Boolean(this.view) || this.review.annotator !== this.cfg.user?.name;
  }

  start() {
    this.picker?.addEventListener("change", () => {
      this.page.nav.go(viewUrl(this.cfg.frame.id, this.picker.value, this.cfg.user?.name));
    });
    // A focused <select> swallows the page's keys (keys.js ignores it) and the left / right
    // arrows would step to another annotator: keep those two for Prev / Next.
    this.picker?.addEventListener("keydown", (e) => {
      if (e.key !== "ArrowLeft" && e.key !== "ArrowRight") return;
      e.preventDefault();
      this.picker.blur();
      if (e.key === "ArrowLeft") this.page.goPrev();
      else this.page.goNext();
    });
    this.asMe?.addEventListener("change", () => this.page.setLabelAsMe(this.asMe.checked));
    this.describe();
  }

  describe() {
    if (!this.state) return;
    let text;
    if (this.view === "all") text = "All annotators: consensus shown, hatched cells disagree; each annotator's grid is below.";
    else if (this.view === "consensus") text = "Consensus of the annotators (hatched cells: they disagree).";
    else if (this.showingOther) text = `${this.review.annotator}'s labels (read-only).`;
    else if (this.page.writable) text = "Labelling as you.";
    else text = "Read-only: turn on “Label as me” (L) to label this frame yourself.";
    this.state.textContent = text;
    this.root.dataset.review = this.view || (this.showingOther ? "annotator" : "me");
  }

  /** Load the combined view's cells into the viewer. */
  async loadCombined() {
    const data = await fetchJson(this.review.adjudication_url);
    this.data = data;
    const values = data.cells.map((c) => c.consensus ?? null);
    const disagree = disagreements(data.cells);
    this.page.viewer.setValues(values);
    this.page.viewer.setHatched(disagree);
    const marks = new Set(disagree);
    this.page.viewer.cellEls.forEach((el, i) => {
      el.dataset.disagree = String(marks.has(i));
      el.dataset.labels = Object.entries(data.cells[i].labels || {}).map(([a, l]) => `${a}:${l}`).join(" ");
    });
    this.root.dataset.disagree = String(disagree.length);
    const who = data.annotators.length;
    this.state.textContent = `${this.view === "all" ? "All annotators" : "Consensus"}: ${who} annotator${who === 1 ? "" : "s"}, ` +
      `${disagree.length} cell${disagree.length === 1 ? "" : "s"} where they disagree (hatched)` +
      `${data.min_votes ? `; consensus needs ${data.min_votes} votes` : ""}.`;
    if (this.view === "all") this.renderGrids(data, marks);
    return data;
  }

  renderGrids(data, marks) {
    this.minis.forEach((v) => v.destroy());
    this.minis = [];
    this.grids.replaceChildren();
    this.grids.hidden = false;
    const colors = Object.fromEntries(this.cfg.labels.map((l) => [l.name, l.color]));
    if (!data.annotators.length) {
      const p = document.createElement("p");
      p.setAttribute("data-testid", "review-grids-empty");
      p.textContent = "No one has labelled this frame yet.";
      this.grids.append(p);
    }
    for (const name of data.annotators) {
      const box = document.createElement("figure");
      box.className = "ann-grid";
      box.setAttribute("data-testid", `review-grid-${name}`);
      const cap = document.createElement("figcaption");
      const values = data.cells.map((c) => (c.labels || {})[name] ?? null);
      cap.textContent = `${name} · ${values.filter((v) => v !== null).length} cells`;
      const stage = document.createElement("div");
      stage.className = "ann-grid-stage";
      stage.style.aspectRatio = `${data.width} / ${data.height}`;
      box.append(cap, stage);
      this.grids.append(box);
      const v = new FrameViewer(stage, {
        image: data.image_url, rows: data.rows, cols: data.cols, cellSize: data.cell_size,
        width: data.width, height: data.height, mode: "read", opacity: this.page.viewer.opacity,
        colors, letters: true, onHover: (cell) => this.page.showHover(cell),
      });
      v.setValues(values);
      v.setHatched([...marks]);
      this.minis.push(v);
    }
  }

  /** The hover text of a cell in the combined views: every annotator's label, the consensus. */
  hoverText(cell) {
    if (!this.data || !cell) return null;
    const c = this.data.cells[cell.index];
    if (!c) return null;
    const each = Object.entries(c.labels || {}).map(([a, l]) => `${a}: ${l}`).join(", ") || "no labels";
    return `cell ${c.row}, ${c.col} · ${each} · consensus ${c.consensus ?? "none"}${c.tie ? " (tie)" : ""}`;
  }
}
