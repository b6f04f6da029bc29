// One predicted frame in the shared FrameViewer (frame-viewer.js): the prediction as the fill
// (white wall, red object, unknown hatched), the consensus labels as outlines, the per-cell
// decision values on hover, and the paper's figures for the frame and the whole video.
// The reviewer corrects cells in paint mode (label keys 1-4, drag; right drag erases a
// correction; the annotation page's label keys) and accepts: POST /api/jobs/{id}/frames/{index}/review {accept: true, cells}.

import { fetchJson } from "./api.js";
import { FrameViewer } from "./frame-viewer.js";
import { Keymap } from "./keys.js";

const COLORS = { wall: "#ffffff", floor: "#5aa0ff", ceiling: "#ffdc3c", object: "#ff0000", unknown: "#808080" };
const root = document.getElementById("review-frame");
const t = (id) => root.querySelector(`[data-testid="${id}"]`);
const jobId = root.dataset.jobId;
const index = root.dataset.index;
const csrf = document.querySelector('meta[name="csrf-token"]')?.content || "";
const pct = (v) => (v === null || v === undefined ? "–" : `${v.toFixed(1)} %`);
const num = (v) => (v === null || v === undefined ? "–" : v.toFixed(2));

let d;
let viewer;
let current = null;
let paintValue = null;
const corrections = new Map(); // cell index -> label name | null (back to the prediction)

function predicted(i) {
  return d.label_names[String(d.labels[Math.floor(i / d.cols)][i % d.cols])];
}

function figures() {
  const f = d.frame_score;
  const v = d.video_score;
  const head = "<tr><th></th><th>miscl.</th><th>object recall</th><th>cells</th></tr>";
  const rows = [];
  if (f) rows.push(`<tr><th>this frame</th><td data-testid="frame-miscl">${pct(f.misclassification_pct)}</td><td>${num(f.object_recall)}</td><td>${f.n}</td></tr>`);
  if (v) rows.push(`<tr><th>whole video</th><td data-testid="video-miscl">${pct(v.misclassification_pct)}</td><td data-testid="video-recall">${num(v.object_recall)}</td><td>${v.n}</td></tr>`);
  const note = !v ? d.score_reason || "No labels to compare with." : !f ? "This frame has no labels; the figures are over the video's labelled frames." : "The paper's percent misclassification (wall vs object) against the labels (consensus, gold overriding).";
  t("figures").innerHTML = `<p class="progress">${note}</p>${rows.length ? `<table>${head}${rows.join("")}</table>` : ""}`;
}

function hover(cell) {
  if (!cell) {
    t("hover-cell").textContent = "Hover a cell for its scores.";
    return;
  }
  const s = (d.scores[cell.row] || [])[cell.col] || [];
  const parts = d.classes.map((c, k) => `${c} ${s[k] !== undefined ? s[k].toFixed(2) : "–"}`);
  const lab = d.consensus ? d.consensus[cell.row][cell.col] : null;
  t("hover-cell").textContent = `cell (${cell.row}, ${cell.col}): predicted ${predicted(cell.index)}${lab ? `, labelled ${lab}` : ""} · scores ${parts.join(", ")}`;
  t("hover-cell").dataset.row = cell.row;
  t("hover-cell").dataset.col = cell.col;
}

function showCorrections() {
  t("corrections").textContent = corrections.size ? `${corrections.size} cell(s) corrected` : "";
  t("corrections").dataset.count = String(corrections.size);
  viewer.setHatched([...Array(d.rows * d.cols).keys()].filter((i) => !corrections.has(i) && predicted(i) === "unknown"));
}

function paintAt(hit) {
  if (!hit) return;
  const [r, c] = hit;
  const i = r * d.cols + c;
  if (paintValue === null) {
    corrections.delete(i);
    viewer.setValue(i, predicted(i));
  } else {
    if (paintValue === predicted(i)) corrections.delete(i);
    else corrections.set(i, paintValue);
    viewer.setValue(i, paintValue);
  }
  showCorrections();
}

function setMode(paint) {
  viewer.setMode(paint ? "paint" : "read");
  t("paint-toggle").setAttribute("aria-pressed", String(paint));
  root.dataset.mode = paint ? "paint" : "read";
}

function select(name) {
  current = name;
  for (const b of t("label-keys").querySelectorAll("button")) b.setAttribute("aria-pressed", String(b.dataset.label === name));
  setMode(true);
}

async function accept() {
  t("review-error").hidden = true;
  t("review-status").textContent = "saving…";
  const cells = [...corrections].map(([i, label]) => ({ row: Math.floor(i / d.cols), col: i % d.cols, label }));
  try {
    const out = await fetchJson(`/api/jobs/${jobId}/frames/${index}/review`, { method: "POST", body: { accept: true, cells }, csrf });
    t("review-status").textContent = `saved: ${out.changed} cell(s) changed${out.skipped_unknown ? `, ${out.skipped_unknown} unknown skipped` : ""}${out.created_frame ? " (frame added for labelling)" : ""}`;
    t("review-status").dataset.saved = "true";
    root.dataset.frameId = out.frame_id;
  } catch (err) {
    t("review-status").textContent = "";
    t("review-error").textContent = err.message;
    t("review-error").hidden = false;
  }
}

async function main() {
  d = await fetchJson(`/api/jobs/${jobId}/frames/${index}`);
  viewer = new FrameViewer(t("stage"), {
    image: d.image_url, rows: d.rows, cols: d.cols, cellSize: d.cell_size, width: d.width, height: d.height,
    colors: COLORS, mode: "read", opacity: 0.45, hatchValues: ["unknown"],
    onHover: hover,
    onPaintStart: ({ erase }) => {
      paintValue = erase ? null : current;
    },
    onPaintMove: paintAt,
    onPaintEnd: () => {},
  });
  viewer.renderControls(t("viewer-controls"));
  viewer.setValues([...Array(d.rows * d.cols).keys()].map(predicted));
  if (d.consensus) viewer.setOutline(d.consensus.flat());
  showCorrections();
  figures();
  const keys = t("label-keys");
  d.label_set.forEach((name) => {
    const b = document.createElement("button");
    b.type = "button";
    b.dataset.label = name;
    b.dataset.testid = `label-${name}`;
    b.textContent = `${d.label_keys[name]} ${name}`;
    b.addEventListener("click", () => select(name));
    keys.append(b);
  });
  const km = new Keymap();
  d.label_set.forEach((name) => km.add({ keys: [d.label_keys[name]], label: name, down: () => select(name) }));
  km.add({ keys: ["p"], label: "Paint mode", down: () => setMode(viewer.mode !== "paint"), repeat: false });
  km.add({ keys: ["Enter"], label: "Accept", down: accept, repeat: false });
  for (const b of viewer.keyBindings()) km.add(b);
  t("paint-toggle").addEventListener("click", () => setMode(viewer.mode !== "paint"));
  t("accept").addEventListener("click", accept);
  for (const [id, url] of [["prev-frame", d.prev_url], ["next-frame", d.next_url]]) {
    if (url) {
      t(id).href = url;
      t(id).hidden = false;
    }
  }
  root.dataset.ready = "true";
}

main().catch((err) => {
  t("review-error").textContent = err.message;
  t("review-error").hidden = false;
});
