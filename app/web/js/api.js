// The REST client. Every request that changes state carries the operator token (issue 7:
// "Authorization: Bearer …"); the token is asked for once and kept in sessionStorage, so it lives
// as long as the tab and never lands on disk. A server that does not check tokens ignores it.

const TOKEN_KEY = "dbap.operatorToken";
const MUTATING = new Set(["POST", "PUT", "PATCH", "DELETE"]);

export const operatorToken = {
  get: () => sessionStorage.getItem(TOKEN_KEY) ?? "",
  set: (value) => (value ? sessionStorage.setItem(TOKEN_KEY, value) : sessionStorage.removeItem(TOKEN_KEY)),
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
      const loc = (err.loc ?? []).filter((part) => part !== "body");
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

/** fetch('/api' + path) with JSON in and out; throws ApiError on a non-2xx answer. A mutating request
 *  refused for want of a token asks the operator once and is retried with the token they give. */
export async function api(path, { method = "GET", body, retried = false } = {}) {
  const headers = { Accept: "application/json" };
  if (body !== undefined) headers["Content-Type"] = "application/json";
  const token = operatorToken.get();
  if (MUTATING.has(method) && token) headers.Authorization = `Bearer ${token}`;
  let response;
  try {
    response = await fetch(`/api${path}`, { method, headers, body: body === undefined ? undefined : JSON.stringify(body) });
  } catch {
    throw new ApiError(0, null);
  }
  const data = response.status === 204 ? null : await response.json().catch(() => null);
  if (response.ok) return data;
  const error = new ApiError(response.status, data);
  if ((response.status === 401 || response.status === 403) && MUTATING.has(method) && !retried) {
    if (await askForToken(error.message)) return api(path, { method, body, retried: true });
  }
  throw error;
}

/** A query string from an object, leaving out empty values. */
export function query(params) {
  const entries = Object.entries(params).filter(([, v]) => v !== undefined && v !== null && v !== "");
  return entries.length ? `?${new URLSearchParams(entries)}` : "";
}
