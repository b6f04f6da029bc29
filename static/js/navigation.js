// Moving between sampled frames without losing a stroke.
//
// `Navigator.go(url)` leaves at once when nothing is unsaved; otherwise it remembers the target,
// says so, and leaves when `settled()` is called with nothing left to save (the page calls it
// whenever the save queue drains).  `bindLinks` makes plain left clicks on the Prev/Next links
// go through it (a click with a modifier, for a new tab, is left to the browser).

export class Navigator {
  constructor({ busy, beforeLeave = () => {}, notify = () => {}, assign = (url) => window.location.assign(url) }) {
    this.busy = busy;
    this.beforeLeave = beforeLeave;
    this.notify = notify;
    this.assign = assign;
    this.pending = null;
  }

  go(url) {
    if (!url) return;
    this.beforeLeave();
    if (!this.busy()) {
      this.assign(url);
      return;
    }
    this.pending = url;
    this.notify("Saving your changes before moving on…");
  }

  /** Leave for the remembered target once nothing is unsaved. */
  settled() {
    if (this.pending && !this.busy()) {
      const url = this.pending;
      this.pending = null;
      this.assign(url);
    }
  }

  bindLinks(...links) {
    for (const el of links) {
      if (!el || el.tagName !== "A") continue;
      el.addEventListener("click", (e) => {
        if (e.button !== 0 || e.ctrlKey || e.metaKey || e.shiftKey) return;
        e.preventDefault();
        this.go(el.getAttribute("href"));
      });
    }
  }
}

/**
 * The labels URL of the previous sampled frame: the context's `prev_labels_url`, else derived
 * from `prev_url` (`/annotate/{id}` -> the same labels URL with that frame id), else null.
 */
export function prevLabelsUrl(cfg) {
  if (cfg.prev_labels_url) return cfg.prev_labels_url;
  const m = cfg.prev_url ? /\/annotate\/([^/?#]+)/.exec(cfg.prev_url) : null;
  if (!m) return null;
  const id = String(cfg.frame.id).replace(/[.*+?^${}()|[\]\\]/g, "\\$&");
  return cfg.api_labels_url.replace(new RegExp(`/frames/${id}/`), `/frames/${m[1]}/`);
}
