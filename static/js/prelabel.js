// Pre-labelling on the annotation page (app/reviews/prelabel.py): "Start from the model" shows
// the latest prediction of this frame as pre-labels on the cells you have not labelled, drawn
// hatched so they never look like your labels.  Nothing is saved until you confirm:
//   - "Confirm pre-labels" (Enter) keeps every pre-label still shown as your label
//     (POST .../prelabels/confirm: stored with source "prelabel");
//   - painting a cell makes it an ordinary label of yours (source "annotator") and drops its
//     pre-label; erasing a pre-labelled cell just drops it.
// Unconfirmed pre-labels are gone when you leave the page.

import { fetchJson } from "./api.js";

export function attachPrelabels(page) {
  const root = page.root;
  const t = (id) => root.querySelector(`[data-testid="${id}"]`);
  const start = t("prelabel-start");
  const confirmBtn = t("prelabel-confirm");
  const status = t("prelabel-status");
  const cols = page.painter.cols;
  const pre = new Map(); // cell index -> label name (shown, not saved)
  let jobId = null;

  const show = () => {
    page.viewer.setHatched([...pre.keys()]);
    root.dataset.prelabels = String(pre.size);
    confirmBtn.hidden = pre.size === 0;
    if (jobId !== null) status.textContent = pre.size ? `${pre.size} pre-label(s) from job ${jobId}, not saved until confirmed` : "";
  };

  // a painted (or erased) cell is the annotator's decision: its pre-label goes
  const onChange = page.painter.onChange;
  page.painter.onChange = (i, v) => {
    onChange(i, v);
    if (pre.delete(i)) show();
  };

  async function begin() {
    if (!page.ready || !page.writable) return;
    status.textContent = "loading the model's predictions…";
    try {
      const data = await fetchJson(page.cfg.prelabel_url);
      jobId = data.job_id;
      pre.clear();
      for (const c of data.cells) {
        const i = c.row * cols + c.col;
        if (page.painter.cells[i] === null) {
          pre.set(i, c.label);
          page.viewer.setValue(i, c.label);
        }
      }
      show();
    } catch (err) {
      status.textContent = err.status === 404 ? "No finished prediction of this frame yet." : err.message;
    }
  }

  async function confirm() {
    if (!pre.size || jobId === null || !page.writable) return;
    const cells = [...pre.keys()].filter((i) => page.painter.cells[i] === null).map((i) => ({ row: Math.floor(i / cols), col: i % cols }));
    status.textContent = "saving…";
    try {
      const out = await fetchJson(`${page.cfg.prelabel_url}/confirm`, { method: "POST", body: { job_id: jobId, cells }, csrf: page.csrf });
      pre.clear();
      page.adopt(out.cells);
      show();
      status.textContent = `${out.changed} pre-label(s) confirmed as your labels`;
      root.dataset.prelabelsConfirmed = String(out.changed);
    } catch (err) {
      status.textContent = err.message;
    }
  }

  start.addEventListener("click", begin);
  confirmBtn.addEventListener("click", confirm);
  page.keys.add(
    { keys: ["p"], show: "P", label: "Start from the model (pre-labels)", group: "Label", repeat: false, down: begin },
    { keys: ["Enter"], show: "Enter", label: "Confirm the pre-labels shown", group: "Label", repeat: false, down: confirm },
  );
  return { begin, confirm, pending: pre };
}
