// The page's only way to the service: same-origin fetch of the public REST API, with the
// bearer token (asked for once on a 401, kept in sessionStorage for this tab) and RFC 9457
// problem+json answers turned into errors that the page shows.

const TOKEN_KEY = "celldepth.token";
let asking = null;

/** An API failure: HTTP status, the problem's title/detail and its errors [{field,index,reason}]. */
export class ApiError extends Error {
  constructor(status, title, detail, errors = [], requestId = "") {
    super(`${title}: ${detail}`);
    this.status = status;
    this.title = title;
    this.detail = detail;
    this.errors = errors;
    this.requestId = requestId;
  }
}

function withAuth(init = {}) {
  const headers = new Headers(init.headers || {});
  const token = sessionStorage.getItem(TOKEN_KEY);
  if (token) headers.set("Authorization", `Bearer ${token}`);
  return { ...init, headers, credentials: "same-origin" };
}

/** Show the token dialog; resolve to the token typed, or null if the user cancels. */
function askToken() {
  if (asking) return asking;
  const dialog = document.getElementById("token-dialog");
  const input = document.getElementById("token-input");
  asking = new Promise((resolve) => {
    const done = () => {
      asking = null;
      const value = dialog.returnValue === "ok" ? input.value.trim() : "";
      input.value = "";
      resolve(value || null);
    };
    dialog.addEventListener("close", done, { once: true });
    dialog.returnValue = ""; // Escape closes with the previous value otherwise
    dialog.showModal();
    input.focus();
  });
  return asking;
}

/** fetch() with the token; on 401 ask for a token once and retry once. */
export async function call(path, init = {}) {
  let res = await fetch(path, withAuth(init));
  if (res.status === 401) {
    const token = await askToken();
    if (token) {
      sessionStorage.setItem(TOKEN_KEY, token);
      res = await fetch(path, withAuth(init));
    }
  }
  if (!res.ok) throw await problemOf(res);
  return res;
}

/** The ApiError of a failed answer (problem+json when the server sent one). */
export async function problemOf(res) {
  const text = await res.text();
  try {
    const p = JSON.parse(text);
    if (p && typeof p === "object" && "detail" in p) {
      const errors = Array.isArray(p.errors) ? p.errors : [];
      return new ApiError(res.status, p.title || res.statusText, String(p.detail), errors,
        p.request_id || res.headers.get("x-request-id") || "");
    }
  } catch (_) {
    // not JSON: fall through to the raw text
  }
  return new ApiError(res.status, res.statusText || "HTTP error", text.slice(0, 300) || "no body",
    [], res.headers.get("x-request-id") || "");
}

/** JSON of a GET (with the token). */
export async function getJson(path) {
  return (await call(path, { headers: { Accept: "application/json" } })).json();
}

/** POST a multipart form; `accept` picks the answer's representation. */
export async function postForm(path, form, accept = "application/json") {
  return call(path, { method: "POST", body: form, headers: { Accept: accept } });
}

/** Float32Array of a base64 little-endian float32 string. */
export function floatsOfBase64(b64) {
  const bin = atob(b64);
  const bytes = new Uint8Array(bin.length);
  for (let i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
  return new Float32Array(bytes.buffer);
}

/** The enum of one multipart field of an operation in the OpenAPI document, or null. */
export function formEnum(openapi, path, field) {
  try {
    const body = openapi.paths[path].post.requestBody.content["multipart/form-data"];
    const values = body.schema.properties[field].enum;
    return Array.isArray(values) ? values : null;
  } catch (_) {
    return null;
  }
}
