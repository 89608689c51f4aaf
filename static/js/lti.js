// Instructor page, "LMS (LTI 1.3)" section: the tool's values to paste into the LMS, the registered
// platforms (register, remove), and the score passback queue with a retry for failed scores.
// It starts once the instructor is signed in (instructor.js shows #tools then).
import { ApiError, el, getJSON, request } from "./api.js";

const $ = (id) => document.getElementById(id);
const BASE = "/api/instructor/lti";
const FIELDS = ["issuer", "client_id", "deployment_id", "auth_login_url", "auth_token_url", "key_set_url"];
const TOOL_ROWS = [["login_url", "Login (OIDC initiation) URL"], ["launch_url", "Launch / redirect URL"],
  ["jwks_url", "Public JWK set (JWKS) URL"], ["deep_linking_url", "Deep-linking URL"],
  ["target_link_uri", "Target link URI"], ["domain", "Domain"]];
const when = (iso) => (iso ? new Date(iso).toLocaleString() : "");
const points = (x) => (x === null || x === undefined ? "" : String(Math.round(x * 100) / 100));

function problem(boxId, err) {
  const box = $(boxId);
  box.textContent = err instanceof ApiError ? err.message : `Could not reach the server: ${err.message}`;
  box.hidden = false;
}

/** A value to copy into the LMS: read-only text and a Copy button. */
function copyable(value, label) {
  const input = el("input", { type: "text", readonly: true, value, "aria-label": label, class: "codes", size: 52 });
  const button = el("button", { type: "button", onclick: async () => {
    input.select();
    try { await navigator.clipboard.writeText(value); button.textContent = "Copied"; } catch { button.textContent = "Selected: Ctrl+C"; }
    setTimeout(() => { button.textContent = "Copy"; }, 1500);
  } }, "Copy");
  return el("div", { class: "row" }, input, button);
}

async function loadTool() {
  try {
    const tool = await getJSON(`${BASE}/tool`);
    $("lti-tool").replaceChildren(el("table", { class: "grid", "aria-label": "values for the LMS" },
      el("tbody", {}, ...TOOL_ROWS.map(([k, label]) => el("tr", {}, el("th", { scope: "row" }, label), el("td", {}, copyable(tool[k], label)))),
        el("tr", {}, el("th", { scope: "row" }, "Scopes (Assignment and Grade Services)"), el("td", {}, el("code", {}, (tool.scopes || []).join(" ")))),
        el("tr", {}, el("th", { scope: "row" }, "Key id"), el("td", {}, el("code", {}, tool.key_id))))));
  } catch (err) { problem("lti-error", err); }
}

async function loadPlatforms() {
  try {
    const rows = await getJSON(`${BASE}/platforms`);
    $("lti-platforms").replaceChildren(rows.length
      ? el("table", { class: "grid", "aria-label": "registered platforms" },
        el("thead", {}, el("tr", {}, ...["issuer", "client id", "deployment", "registered", ""].map((c) => el("th", { scope: "col" }, c)))),
        el("tbody", {}, ...rows.map((p) => el("tr", { "data-platform": p.id }, el("td", {}, p.issuer), el("td", {}, p.client_id),
          el("td", {}, p.deployment_id), el("td", {}, when(p.created_at)),
          el("td", {}, el("button", { type: "button", onclick: () => removePlatform(p) }, "Remove"))))))
      : el("p", { class: "muted" }, "No LMS registered yet."));
  } catch (err) { problem("lti-error", err); }
}

async function removePlatform(p) {
  if (!window.confirm(`Remove ${p.issuer} (deployment ${p.deployment_id})? Its links stop working; its students keep their submissions.`)) return;
  try { await request("DELETE", `${BASE}/platforms/${encodeURIComponent(p.id)}`); } catch (err) { problem("lti-error", err); }
  await Promise.all([loadPlatforms(), loadPassback()]);
}

function resetErrors(form) {
  for (const name of FIELDS) {
    const box = form.querySelector(`[data-field="lti-${name}"]`);
    box.classList.remove("invalid");
    box.querySelector("input").removeAttribute("aria-invalid");
    box.querySelector(".error").textContent = "";
  }
  $("lti-form-error").hidden = true;
}

/** The server's per-field errors next to their inputs (loc ["body", field]); the rest in the form's box. */
function markErrors(form, err) {
  let marked = false;
  for (const d of (err instanceof ApiError && err.detail) || []) {
    const name = (d.loc || []).filter((x) => x !== "body")[0];
    const box = name && form.querySelector(`[data-field="lti-${name}"]`);
    if (!box) continue;
    box.classList.add("invalid");
    box.querySelector("input").setAttribute("aria-invalid", "true");
    box.querySelector(".error").textContent = d.msg;
    if (!marked) box.querySelector("input").focus();
    marked = true;
  }
  if (!marked) problem("lti-form-error", err);
}

async function register(ev) {
  ev.preventDefault();
  const form = $("lti-form");
  resetErrors(form);
  const body = Object.fromEntries(FIELDS.map((k) => [k, $(`lti-${k}`).value.trim()]));
  const empty = FIELDS.filter((k) => !body[k]);
  if (empty.length) {
    markErrors(form, new ApiError(422, "required", empty.map((k) => ({ loc: ["body", k], msg: "required: copy it from the LMS" }))));
    return;
  }
  $("lti-register").disabled = true;
  try {
    const p = await request("POST", `${BASE}/platforms`, body);
    $("lti-form-status").textContent = `Registered ${p.issuer} (deployment ${p.deployment_id}).`;
    for (const k of FIELDS) $(`lti-${k}`).value = "";
    await loadPlatforms();
  } catch (err) { markErrors(form, err); } finally { $("lti-register").disabled = false; }
}

async function loadPassback() {
  const status = $("lti-passback-status").value;
  try {
    const rows = await getJSON(`${BASE}/passback${status ? `?status=${encodeURIComponent(status)}` : ""}`);
    $("lti-passback").replaceChildren(rows.length
      ? el("table", { class: "grid", "aria-label": "score passback" },
        el("thead", {}, el("tr", {}, ...["student", "exercise", "status", "tries", "score", "when", "last error", ""].map((c) => el("th", { scope: "col" }, c)))),
        el("tbody", {}, ...rows.map((r) => el("tr", { "data-passback": r.id, "data-status": r.status },
          el("td", {}, r.student_id), el("td", {}, r.exercise_id), el("td", {}, r.status + (r.next_try_at ? ` (next try ${when(r.next_try_at)})` : "")),
          el("td", { class: "num" }, String(r.attempts)), el("td", { class: "num" }, `${points(r.score_given)} / ${points(r.score_maximum)}`),
          el("td", {}, when(r.sent_at || r.created_at)), el("td", {}, r.last_error || ""),
          el("td", {}, r.status === "failed" ? el("button", { type: "button", onclick: () => retry(r) }, "Retry") : "")))))
      : el("p", { class: "muted" }, status ? `No score is ${status}.` : "No score has been sent to an LMS yet."));
  } catch (err) { problem("lti-error", err); }
}

async function retry(r) {
  try { await request("POST", `${BASE}/passback/${encodeURIComponent(r.id)}/retry`); } catch (err) { problem("lti-error", err); }
  await loadPassback();
}

async function start() {
  await Promise.all([loadTool(), loadPlatforms(), loadPassback()]);
  document.body.dataset.ltiReady = "1";
}

function main() {
  $("lti-form").addEventListener("submit", register);
  $("lti-passback-refresh").addEventListener("click", loadPassback);
  $("lti-passback-status").addEventListener("change", loadPassback);
  // #tools is shown once the instructor is signed in; load then (and only once)
  const tools = $("tools");
  let started = false;
  const maybeStart = () => { if (!started && !tools.hidden) { started = true; start(); } };
  new MutationObserver(maybeStart).observe(tools, { attributes: true, attributeFilter: ["hidden"] });
  maybeStart();
}
main();
