// The agreement report page (templates/agreement.html): the cell-level disagreement map of one
// frame, drawn over the frame with the FrameViewer in read mode.  Each cell's colour is the
// share of annotator pairs agreeing on it (GET /api/frames/{id}/adjudication); cells with one
// label or none are hatched.

import { fetchJson } from "./api.js";
import { FrameViewer } from "./frame-viewer.js";

// viridis: 0 = no two agree ... 1 = all agree (the legend beside the map)
const BUCKETS = [
  ["none", "#440154"],
  ["low", "#3b528b"],
  ["split", "#21918c"],
  ["most", "#5ec962"],
  ["all", "#fde725"],
  ["single", "#dddddd"],
];

function bucket(cell) {
  if (cell.agreement === null || cell.agreement === undefined) return cell.n_raters ? "single" : null;
  const a = cell.agreement;
  if (a >= 1 - 1e-9) return "all";
  if (a >= 0.75) return "most";
  if (a >= 0.5) return "split";
  if (a > 0) return "low";
  return "none";
}

async function showFrame(host, frameId, openLink) {
  host.dataset.ready = "false";
  const data = await fetchJson(`/api/frames/${frameId}/adjudication`);
  host.replaceChildren();
  host._viewer?.destroy();
  const viewer = new FrameViewer(host, {
    image: data.image_url, rows: data.rows, cols: data.cols, cellSize: data.cell_size,
    width: data.width, height: data.height, mode: "read", opacity: 0.6,
    colors: Object.fromEntries(BUCKETS), hatchValues: ["single"],
    onHover(cell) {
      if (!cell) return;
      const c = data.cells[cell.index];
      host.title = `row ${c.row}, col ${c.col}: ` + (Object.entries(c.labels).map(([a, l]) => `${a} ${l}`).join(", ") || "no labels");
    },
  });
  host._viewer = viewer;
  viewer.setValues(data.cells.map(bucket));
  host.dataset.frameId = String(frameId);
  host.dataset.disputed = String(data.cells.filter((c) => c.agreement !== null && c.agreement < 1).length);
  if (openLink) openLink.href = `/frames/${frameId}/adjudicate`;
  host.dataset.ready = "true";
}

const host = document.getElementById("cellmap");
const picker = document.getElementById("cellmap-frame");
const openLink = document.getElementById("cellmap-open");
if (host && picker) {
  const go = () => showFrame(host, picker.value, openLink).catch((err) => {
    host.textContent = `Could not load the frame: ${err.message}`;
    host.dataset.ready = "error";
  });
  picker.addEventListener("change", go);
  go();
}
