// HTTP helpers shared by the pages: JSON requests with a timeout, readable API errors.
//
// Every failure is an `HttpError` with the response's status (0 for a network failure or a
// timeout), so callers decide on `isTransient(status)` whether to try again.

export const REQUEST_TIMEOUT_MS = 20000;

/** A readable message from an API error body ({type, detail}, or FastAPI's 422 list). */
export function errorDetail(status, body, fallback) {
  let detail = body && body.detail;
  if (Array.isArray(detail)) {
    detail = detail
      .map((d) => (d && d.msg ? `${(d.loc || []).slice(1).join(".") || "request"}: ${d.msg}` : String(d)))
      .join("; ");
  } else if (detail && typeof detail === "object") {
    detail = JSON.stringify(detail);
  }
  return `${status ? `HTTP ${status}: ` : ""}${detail || fallback || "request failed"}`;
}

export class HttpError extends Error {
  constructor(status, message) {
    super(message);
    this.status = status;
  }
}

async function readJson(resp) {
  const text = await resp.text();
  if (!text) return null;
  try {
    return JSON.parse(text);
  } catch {
    return { detail: text.slice(0, 300) };
  }
}

/**
 * `fetch` a JSON resource.
 *
 * Parameters: `url`; options `method` ("GET"), `body` (sent as JSON), `csrf` (sent as
 * `X-CSRF-Token` on anything but GET), `timeout` in ms.
 * Returns the parsed body (null when empty); throws `HttpError`.
 */
export async function fetchJson(url, { method = "GET", body, csrf, timeout = REQUEST_TIMEOUT_MS } = {}) {
  const ctrl = new AbortController();
  const timer = setTimeout(() => ctrl.abort(), timeout);
  const headers = { Accept: "application/json" };
  if (body !== undefined) headers["Content-Type"] = "application/json";
  if (csrf && method !== "GET") headers["X-CSRF-Token"] = csrf;
  try {
    const resp = await fetch(url, {
      method,
      headers,
      body: body === undefined ? undefined : JSON.stringify(body),
      credentials: "same-origin",
      signal: ctrl.signal,
      cache: "no-store",
    });
    const data = await readJson(resp);
    if (!resp.ok) throw new HttpError(resp.status, errorDetail(resp.status, data, resp.statusText));
    return data;
  } catch (err) {
    if (err instanceof HttpError) throw err;
    // Network failure or timeout: status 0 means "try again".
    const why = err && err.name === "AbortError" ? "request timed out" : "network error";
    throw new HttpError(0, why);
  } finally {
    clearTimeout(timer);
  }
}

/** Status codes worth retrying as they are: the server or the network may recover. */
export function isTransient(status) {
  return status === 0 || status === 408 || status === 425 || status === 429 || status >= 500;
}

/** Read the session's current CSRF token from a fresh copy of `url` (`<meta name="csrf-token">`). */
export async function freshCsrfToken(url = window.location.href) {
  const resp = await fetch(url, { credentials: "same-origin", cache: "no-store" });
  if (!resp.ok) return null;
  const doc = new DOMParser().parseFromString(await resp.text(), "text/html");
  return doc.querySelector('meta[name="csrf-token"]')?.content || null;
}
