// Small helpers shared by the pages: fetch JSON, readable API errors, DOM building.

/** An API error: status, the server's one-line message and its per-field details. */
export class ApiError extends Error {
  constructor(status, message, detail) {
    super(message);
    this.status = status;
    this.detail = detail || [];
  }
}

async function parse(resp) {
  const text = await resp.text();
  let body = null;
  try { body = text ? JSON.parse(text) : null; } catch { body = null; }
  if (!resp.ok) {
    const msg = (body && body.message) || `${resp.status} ${resp.statusText}`;
    throw new ApiError(resp.status, msg, body && body.detail);
  }
  return body;
}

export async function getJSON(url) {
  return parse(await fetch(url, { headers: { accept: "application/json" }, credentials: "same-origin" }));
}

/** The session's CSRF token: the readable `lab_csrf` cookie (or the one /api/auth/me returned). */
export function csrfToken() {
  const m = document.cookie.match(/(?:^|;\s*)lab_csrf=([^;]*)/);
  return m ? decodeURIComponent(m[1]) : (window.__labCsrf || "");
}

/** A JSON (or FormData / text) request; state-changing methods carry the X-CSRF-Token header. */
export async function request(method, url, data, opts = {}) {
  const headers = { accept: "application/json" };
  let body;
  if (data instanceof FormData) body = data;
  else if (typeof data === "string") { body = data; headers["content-type"] = opts.type || "text/plain"; }
  else if (data !== undefined) { body = JSON.stringify(data); headers["content-type"] = "application/json"; }
  if (method !== "GET" && method !== "HEAD") { const t = csrfToken(); if (t) headers["X-CSRF-Token"] = t; }
  return parse(await fetch(url, { method, headers, body, signal: opts.signal, credentials: "same-origin" }));
}

export async function postJSON(url, data, opts = {}) {
  return request("POST", url, data, opts);
}

/** Who is signed in: {role: "anonymous"|"student"|"instructor", student_id, name, csrf_token}. */
export async function whoami() {
  try {
    const me = await getJSON("/api/auth/me");
    if (me && me.csrf_token) window.__labCsrf = me.csrf_token;
    return me || { role: "anonymous" };
  } catch {
    return { role: "anonymous", student_id: null, name: null };
  }
}

/** A banner under the header when the server cannot grade or store (from /api/health), once per page. */
export async function showServiceBanner() {
  if (document.getElementById("service-banner")) return;
  let health;
  try {
    const resp = await fetch("/api/health", { headers: { accept: "application/json" }, credentials: "same-origin" });
    health = await resp.json();
  } catch { return; /* the server is down: every request says so */ }
  const problems = [];
  if (health && health.grading && !health.grading.available) {
    problems.push([el("strong", {}, "Grading is unavailable on this server:"),
      " code cannot be run or submitted here; the playground still works.", el("br"),
      el("span", { class: "small" }, `Why: ${health.grading.reason}`)]);
  }
  if (health && health.database && !health.database.writable) {
    problems.push([el("strong", {}, "The server cannot save anything right now."), el("br"),
      el("span", { class: "small" }, `Why: ${health.database.reason || "unknown"}`)]);
  }
  if (!problems.length) return;
  const banner = el("div", { id: "service-banner", class: "service-banner", role: "alert" },
    ...problems.map((parts) => el("p", {}, ...parts)));
  const header = document.querySelector("header.top");
  if (header) header.after(banner); else document.body.prepend(banner);
}

/** The header's sign-in state: "Signed in as ..." + sign out, or a sign-in link. */
export function showIdentity(me) {
  showServiceBanner();
  const box = document.getElementById("whoami");
  if (!box) return;
  if (me.role === "anonymous") {
    if (location.pathname === "/signin") { box.replaceChildren(); return; }
    box.replaceChildren(el("a", { href: `/signin?next=${encodeURIComponent(location.pathname + location.search)}` }, "Sign in"));
    return;
  }
  const who = me.role === "instructor" ? "instructor" : `${me.name || me.student_id} (${me.student_id})`;
  const out = el("button", { type: "button", class: "link", onclick: async () => {
    try { await request("POST", "/api/auth/logout", {}); } catch { /* already signed out */ }
    location.reload();
  } }, "Sign out");
  box.replaceChildren(el("span", {}, `Signed in as ${who}`), out);
}

/** el("div", {class: "x", onclick: f}, child, "text") */
export function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (v === null || v === undefined || v === false) continue;
    if (k.startsWith("on") && typeof v === "function") node.addEventListener(k.slice(2), v);
    else if (v === true) node.setAttribute(k, "");
    else node.setAttribute(k, String(v));
  }
  for (const c of children.flat()) if (c !== null && c !== undefined) node.append(c instanceof Node ? c : String(c));
  return node;
}

/** Save text as a download. */
export function download(name, text, type = "application/json") {
  const url = URL.createObjectURL(new Blob([text], { type }));
  const a = el("a", { href: url, download: name });
  document.body.append(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(url), 5000);
}
