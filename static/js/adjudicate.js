// Adjudication of one frame (templates/adjudicate.html).
//
// GET /api/frames/{id}/adjudication gives every cell's labels by annotator, the consensus
// (majority vote, object wins ties), Dawid-Skene's label and the gold label.  Each source is
// shown in a small read-only FrameViewer; the large one is the gold layer (paint mode, the
// consensus as outlines).  The brush is a label, "clear", an annotator (paint takes that
// annotator's label of each painted cell), the consensus or Dawid-Skene.  "Save gold" sends the
// changed cells with PUT /api/frames/{id}/gold.

import { fetchJson } from "./api.js";
import { FrameViewer } from "./frame-viewer.js";
import { cellLine } from "./paint.js";

const root = document.getElementById("adjudicate");
const frameId = root.dataset.frameId;
const colors = JSON.parse(root.dataset.colors || "{}");
const csrf = document.querySelector('meta[name="csrf-token"]')?.content;
const state = root.querySelector('[data-testid="gold-state"]');
const saveBtn = root.querySelector('[data-testid="gold-save"]');
const info = document.getElementById("cell-info");
const goldCount = document.getElementById("gold-count");

let data = null;
let saved = []; // gold label per cell as stored
let gold = []; // gold label per cell as shown (saved + pending)
let brush = null;
let viewer = null;
let stroke = null; // {erase, last}

function setState(text, kind) {
  state.textContent = text;
  state.dataset.state = kind;
}

function pending() {
  const out = [];
  gold.forEach((v, i) => {
    if (v !== saved[i]) out.push({ row: data.cells[i].row, col: data.cells[i].col, label: v });
  });
  return out;
}

function refresh() {
  const n = pending().length;
  saveBtn.disabled = n === 0;
  root.dataset.pending = String(n);
  goldCount.textContent = `${gold.filter((v) => v !== null).length} gold cells`;
  if (n) setState(`${n} unsaved change${n === 1 ? "" : "s"}`, "dirty");
}

function brushValue(i) {
  const cell = data.cells[i];
  if (brush === null || brush === "") return null;
  if (brush === "@consensus") return cell.consensus;
  if (brush === "@dawid_skene") return cell.dawid_skene;
  if (brush.startsWith("@a:")) return cell.labels[brush.slice(3)] ?? gold[i];
  return brush;
}

function paintCell([r, c]) {
  const i = r * data.cols + c;
  const v = stroke.erase ? null : brushValue(i);
  if (gold[i] === v) return;
  gold[i] = v;
  viewer.setValue(i, v);
}

function selectBrush(btn) {
  for (const b of root.querySelectorAll("[data-brush]")) b.setAttribute("aria-checked", String(b === btn));
  brush = btn.dataset.brush;
  root.dataset.brush = brush;
}

function describe(i) {
  const c = data.cells[i];
  const by = Object.entries(c.labels).map(([a, l]) => `${a}: ${l}`).join(", ") || "no annotator labels";
  const post = c.posterior ? Object.entries(c.posterior).map(([l, p]) => `${l} ${p.toFixed(2)}`).join(" ") : "";
  return `Row ${c.row}, col ${c.col}. ${by}. Consensus: ${c.consensus ?? "none"}${c.tie ? " (tie)" : ""}. ` +
    `Dawid-Skene: ${c.dawid_skene ?? "–"}${post ? ` (${post})` : ""}. Gold: ${gold[i] ?? "none"}${gold[i] !== saved[i] ? " (unsaved)" : ""}.`;
}

function mini(title, testid, values) {
  const box = document.createElement("div");
  box.className = "adj-mini";
  box.dataset.testid = testid;
  const h = document.createElement("h3");
  h.textContent = title;
  const stage = document.createElement("div");
  stage.className = "adj-mini-stage";
  box.append(h, stage);
  document.getElementById("side").append(box);
  const v = new FrameViewer(stage, {
    image: data.image_url, rows: data.rows, cols: data.cols, cellSize: data.cell_size,
    width: data.width, height: data.height, mode: "read", opacity: 0.55, colors,
    onHover: (cell) => cell && (info.textContent = describe(cell.index)),
  });
  v.setValues(values);
  return v;
}

async function save() {
  const cells = pending();
  if (!cells.length) return;
  saveBtn.disabled = true;
  setState("Saving…", "saving");
  try {
    const out = await fetchJson(`/api/frames/${frameId}/gold`, { method: "PUT", body: { cells }, csrf });
    saved = new Array(data.rows * data.cols).fill(null);
    for (const g of out.cells) saved[g.row * data.cols + g.col] = g.label;
    for (const c of cells) gold[c.row * data.cols + c.col] = saved[c.row * data.cols + c.col];
    viewer.setValues(gold);
    refresh();
    setState(`Saved ${out.saved} cell${out.saved === 1 ? "" : "s"}`, "saved");
  } catch (err) {
    setState(`Not saved: ${err.message}`, "error");
    saveBtn.disabled = false;
  }
}

async function main() {
  data = await fetchJson(`/api/frames/${frameId}/adjudication`);
  saved = data.cells.map((c) => c.gold);
  gold = saved.slice();
  const brushes = document.getElementById("annotator-brushes");
  for (const a of data.annotators) {
    const b = document.createElement("button");
    Object.assign(b, { type: "button", className: "label-btn", textContent: `take ${a}` });
    b.setAttribute("role", "radio");
    b.dataset.testid = `brush-annotator-${a}`;
    b.dataset.brush = `@a:${a}`;
    brushes.append(b);
  }
  for (const b of root.querySelectorAll("[data-brush]")) b.addEventListener("click", () => selectBrush(b));
  selectBrush(root.querySelector("[data-brush]"));

  const consensus = data.cells.map((c) => c.consensus);
  viewer = new FrameViewer(document.getElementById("gold-stage"), {
    image: data.image_url, rows: data.rows, cols: data.cols, cellSize: data.cell_size,
    width: data.width, height: data.height, mode: "paint", opacity: 0.5, colors, letters: true,
    onHover: (cell) => cell && (info.textContent = describe(cell.index)),
    onPaintStart: ({ erase }) => { stroke = { erase, last: null }; },
    onPaintMove: (rc) => {
      if (!stroke || !rc) return;
      for (const p of stroke.last ? cellLine(stroke.last, rc) : [rc]) paintCell(p);
      stroke.last = rc;
    },
    onPaintEnd: () => { stroke = null; refresh(); },
  });
  viewer.setValues(gold);
  viewer.setOutline(consensus);
  viewer.renderControls(document.getElementById("gold-controls"));

  for (const a of data.annotators) mini(a, `mini-${a}`, data.cells.map((c) => c.labels[a] ?? null));
  mini(`consensus (≥ ${data.min_votes} vote${data.min_votes === 1 ? "" : "s"})`, "mini-consensus", consensus);
  if (data.dawid_skene_accuracy) mini("Dawid-Skene", "mini-dawid_skene", data.cells.map((c) => c.dawid_skene));

  root.querySelector('[data-testid="take-consensus"]').addEventListener("click", () => {
    data.cells.forEach((c, i) => {
      if (c.agreement !== null && c.agreement < 1 && c.consensus !== null) {
        gold[i] = c.consensus;
        viewer.setValue(i, c.consensus);
      }
    });
    refresh();
  });
  saveBtn.addEventListener("click", save);
  refresh();
  setState(data.annotators.length ? "Ready" : "No annotator has labelled this frame", "ready");
  root.dataset.ready = "true";
}

main().catch((err) => {
  setState(`Could not load: ${err.message}`, "error");
  root.dataset.ready = "error";
});
