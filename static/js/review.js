// The review page of a prediction job: every Nth predicted frame as a thumbnail with the model's
// overlay, sorted and filtered on the server (GET /api/jobs/{id}/review), one page at a time
// (the next page loads when the end of the grid comes into view, or with "Load more").
// The overlay is a second thumbnail (the library's overlay_frame) stacked on the plain one, so
// the opacity slider and the toggle fade it without re-rendering anything.

import { fetchJson } from "./api.js";

const PAGE = 15; // about a screen and a half of thumbnails; more load as the end comes into view
const root = document.getElementById("review");
const t = (id) => root.querySelector(`[data-testid="${id}"]`);
const jobId = root.dataset.jobId;
const grid = t("review-grid");
const more = t("load-more");
const state = { offset: 0, total: 0, loading: false, opacity: 1, shown: true, seq: 0 };

function needPlain() {
  return !state.shown || state.opacity < 1;
}

function params() {
  return new URLSearchParams({ step: t("step").value, sort: t("sort").value, filter: t("filter").value });
}

function syncUrl() {
  history.replaceState(null, "", `${location.pathname}?${params()}`);
}

const every = Number(root.dataset.every);

/** The step field as a multiple of the job's `every` (rounded to the nearest one, at least 1x). */
function fixStep() {
  const v = Math.max(1, Math.round(Number(t("step").value) / every) || 1) * every;
  t("step").value = String(v);
}

function restore() {
  const q = new URLSearchParams(location.search);
  for (const name of ["sort", "filter"]) {
    const v = q.get(name);
    if (v && [...t(name).options].some((o) => o.value === v)) t(name).value = v;
  }
  if (q.get("step")) t("step").value = q.get("step");
  fixStep();
}

function applyOverlay() {
  for (const img of grid.querySelectorAll("img.rv-over")) img.style.opacity = state.shown ? String(state.opacity) : "0";
  if (needPlain()) {
    for (const img of grid.querySelectorAll("img.rv-plain:not([src])")) img.src = img.dataset.src;
  }
  root.dataset.opacity = String(state.opacity);
  root.dataset.overlayHidden = String(!state.shown);
}

function card(f) {
  const a = document.createElement("a");
  a.className = "rv-card";
  a.href = f.page_url;
  a.dataset.testid = `review-frame-${f.frame_index}`;
  a.dataset.frameIndex = f.frame_index;
  a.dataset.margin = f.margin;
  const thumb = document.createElement("div");
  thumb.className = "rv-thumb";
  const plain = new Image();
  // the plain thumbnail shows only through a faded or hidden overlay: fetched when first
  // needed (the first screen then costs one image request per card, not two)
  plain.dataset.src = f.plain_thumb_url;
  if (needPlain()) plain.src = f.plain_thumb_url;
  plain.alt = "";
  plain.className = "rv-plain";
  plain.loading = "lazy";
  const over = new Image();
  over.src = f.thumb_url;
  over.alt = `frame ${f.frame_index} with the model's overlay`;
  over.className = "rv-over";
  over.loading = "lazy";
  over.dataset.testid = `review-thumb-${f.frame_index}`;
  over.style.opacity = state.shown ? String(state.opacity) : "0";
  thumb.append(plain, over);
  const meta = document.createElement("div");
  meta.className = "rv-meta";
  const bits = [`<b>#${f.frame_index}</b>`, `margin ${f.margin.toFixed(2)}`, `${f.objects} object`];
  if (f.unknown) bits.push(`${f.unknown} unknown`);
  if (f.labelled) bits.push(f.disagreement ? `<span class="bad">${f.disagreement} wrong of ${f.labelled_cells}</span>` : `<span class="ok">agrees with ${f.labelled_cells} labels</span>`);
  if (f.reviewed) bits.push('<span class="ok">reviewed</span>');
  meta.innerHTML = bits.map((b) => `<span>${b}</span>`).join("");
  a.append(thumb, meta);
  return a;
}

async function load(reset) {
  if (state.loading && !reset) return;
  const seq = ++state.seq;
  if (reset) {
    state.offset = 0;
    grid.replaceChildren();
  }
  state.loading = true;
  root.dataset.ready = "false";
  try {
    const q = params();
    q.set("offset", state.offset);
    q.set("limit", PAGE);
    const page = await fetchJson(`/api/jobs/${jobId}/review?${q}`);
    if (seq !== state.seq) return;
    state.total = page.total;
    state.offset += page.frames.length;
    grid.append(...page.frames.map(card));
    t("review-count").textContent = `${state.offset} of ${page.total} frames shown`;
    more.hidden = state.offset >= page.total;
    t("review-error").hidden = true;
  } catch (err) {
    t("review-error").textContent = err.message;
    t("review-error").hidden = false;
  } finally {
    if (seq === state.seq) {
      state.loading = false;
      root.dataset.ready = "true";
    }
  }
}

restore();
for (const name of ["step", "sort", "filter"]) {
  t(name).addEventListener("change", () => {
    fixStep();
    syncUrl();
    load(true);
  });
}
t("opacity").addEventListener("input", (e) => {
  state.opacity = Number(e.target.value) / 100;
  applyOverlay();
});
t("overlay-toggle").addEventListener("click", (e) => {
  state.shown = !state.shown;
  e.target.textContent = state.shown ? "Hide overlay" : "Show overlay";
  e.target.setAttribute("aria-pressed", String(state.shown));
  applyOverlay();
});
more.addEventListener("click", () => load(false));
new IntersectionObserver((entries) => {
  if (entries.some((e) => e.isIntersecting) && !more.hidden) load(false);
}).observe(more);
applyOverlay();
load(true);
