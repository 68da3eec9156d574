// The REST client. Every request carries the operator token once one is given (
// "Authorization: Bearer …"; the server requires it for changes, and for reads too when started
// with DBAP_AUTH_READS); the token is asked for once and kept in localStorage, so a sign-in holds in
// every tab of this origin and across browser restarts until "Sign out". It is sent as a header, never
// as a cookie, so another site cannot make the browser send it (no CSRF), and the page loads no
// script from elsewhere that could read it.

const TOKEN_KEY = "dbap.operatorToken";
const LOCATIONS = new Set(["body", "query", "path", "header"]);
const READS_KEY = "dbap.readsNeedToken"; // set when a read was refused: the event stream needs it too

export const operatorToken = {
  get: () => localStorage.getItem(TOKEN_KEY) ?? "",
  set: (value) => (value ? localStorage.setItem(TOKEN_KEY, value) : localStorage.removeItem(TOKEN_KEY)),
  /** Call `changed` when another tab signs in or out. */
  watch: (changed) => window.addEventListener("storage", (event) => event.key === TOKEN_KEY && changed()),
};

/** An HTTP error with the server's message kept for display. The server answers errors as
 *  {"detail": "one readable line"}, a 422 also with "errors": pydantic's [{loc, msg, type}]. */
export class ApiError extends Error {
  constructor(status, body) {
    super(describe(status, body?.detail));
    this.status = status;
    this.errors = body?.errors ?? (Array.isArray(body?.detail) ? body.detail : null);
  }

  /** Validation errors as [{field, message}]; field is null for errors about the whole request. */
  get fieldErrors() {
    if (!this.errors) return [{ field: null, message: this.message }];
    return this.errors.map((err) => {
      const loc = (err.loc ?? []).slice(LOCATIONS.has(err.loc?.[0]) ? 1 : 0); // "body", "query": not a field
      return { field: loc.length ? String(loc[0]) : null, message: err.msg ?? String(err) };
    });
  }
}

function describe(status, detail) {
  if (typeof detail === "string") return detail;
  if (Array.isArray(detail)) return detail.map((e) => e.msg ?? String(e)).join("; ");
  if (status === 0) return "The server cannot be reached.";
  return `The server answered ${status}.`;
}

let askForToken = async () => null;

/** The UI registers how to ask the operator for a token (a dialog); the client calls it on 401/403. */
export function onTokenRequired(ask) {
  askForToken = ask;
}

/** fetch('/api' + path) with JSON in and out; throws ApiError on a non-2xx answer. A request refused
 *  for want of a token asks the operator once (unless `ask` is false) and is retried with the token they give. */
export async function api(path, { method = "GET", body, retried = false, ask = true } = {}) {
  const headers = { Accept: "application/json" };
  if (body !== undefined) headers["Content-Type"] = "application/json";
  const token = operatorToken.get();
  if (token) headers.Authorization = `Bearer ${token}`;
  let response;
  try {
    response = await fetch(`/api${path}`, { method, headers, body: body === undefined ? undefined : JSON.stringify(body) });
  } catch {
    throw new ApiError(0, null);
  }
  const data = response.status === 204 ? null : await response.json().catch(() => null);
  if (response.ok) return data;
  const error = new ApiError(response.status, data);
  if ((response.status === 401 || response.status === 403) && !retried && ask) {
    if (method === "GET") localStorage.setItem(READS_KEY, "1");
    if (await askForToken(error.message)) return api(path, { method, body, retried: true });
  }
  throw error;
}

/** The name of the operator `token` signs in (GET /me with it, not with the stored token), or null:
 *  not valid, or the server unreachable. */
export async function operatorOf(token) {
  try {
    const response = await fetch("/api/me", { headers: { Accept: "application/json", Authorization: `Bearer ${token}` } });
    return response.ok ? (await response.json()).name : null;
  } catch {
    return null;
  }
}

/** The event stream's URL. EventSource cannot send headers, so where reads need the token it goes
 *  as ?access_token= (only then: a URL can end up in logs). */
export function eventsUrl() {
  return readUrl("/events");
}

/** The URL of a read the browser makes itself (the event stream, a download link), with the token
 *  as ?access_token= only where reads need it. */
export function readUrl(path, params = {}) {
  const token = operatorToken.get();
  const auth = localStorage.getItem(READS_KEY) && token ? { access_token: token } : {};
  return `/api${path}${query({ ...params, ...auth })}`;
}

/** A query string from an object, leaving out empty values. */
export function query(params) {
  const entries = Object.entries(params).filter(([, v]) => v !== undefined && v !== null && v !== "");
  return entries.length ? `?${new URLSearchParams(entries)}` : "";
}
