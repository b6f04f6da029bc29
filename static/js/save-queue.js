// The save queue: ordered, one-at-a-time delivery of label writes (docs/annotation.md, "Saving").

import { fetchJson, isTransient } from "./api.js";

export const RETRY_BASE_MS = 500;
export const RETRY_MAX_MS = 15000;

/** The backoff delay before attempt `attempt + 1` (1-based `attempt`), without jitter. */
export function backoff(attempt) {
  return Math.min(RETRY_BASE_MS * 2 ** (attempt - 1), RETRY_MAX_MS);
}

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
        const base = backoff(this.attempt);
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
