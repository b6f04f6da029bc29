// What the annotation page tells the user: the save indicator, the error banner, notices.
//
// `showState(state, info)` sets `data-testid="save-state"` (`data-state`, `data-pending`, a text
// saying how many changes are unsaved and why); `showError` fills the banner (`error`,
// `error-message`, with *Retry* and *Dismiss* buttons; a banner about unsaved work cannot be
// dismissed); `showNotice` a short message that goes away by itself unless sticky.

export class StatusBar {
  constructor(els) {
    this.els = els; // {state, saveRetry, error, errorMsg, errorRetry, errorDismiss, notice}
    this.state = "loading";
    this.errorKind = null; // "save" (unsaved work) | "info" | null
    els.errorDismiss.addEventListener("click", () => this.hideError());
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
    if (state === "saved" && this.errorKind === "save") this.hideError();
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
}
