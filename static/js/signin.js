// Sign-in page: a student's ID and access code, filled from a sign-in link's fragment
// (#student=&code=, never sent to the server, so never in an access log; ?student=&code= of older links
// still works).
import { ApiError, request, showIdentity, whoami } from "./api.js";

const $ = (id) => document.getElementById(id);
const params = new URLSearchParams(location.search);
for (const [k, v] of new URLSearchParams(location.hash.slice(1))) params.set(k, v);

function nextURL() {
  const n = params.get("next") || "/";
  // same-site paths only ("//host" and "/\\host" would leave the site)
  return /^\/(?![\/\\])/.test(n) ? n : "/";
}

function fieldError(name, msg) {
  const f = document.querySelector(`[data-field="${name}"]`);
  if (!f) return false;
  f.classList.add("invalid");
  f.querySelector("input").setAttribute("aria-invalid", "true");
  f.querySelector(".error").textContent = msg;
  return true;
}

function clearErrors() {
  for (const f of document.querySelectorAll(".field.invalid")) f.classList.remove("invalid");
  for (const e of document.querySelectorAll(".field .error")) e.textContent = "";
  for (const i of document.querySelectorAll("[aria-invalid]")) i.removeAttribute("aria-invalid");
  $("form-error").hidden = true;
}

async function signIn(ev) {
  ev.preventDefault();
  clearErrors();
  const student_id = $("student_id").value.trim(), code = $("code").value.trim();
  let bad = false;
  if (!student_id) bad = fieldError("student_id", "enter your student ID");
  if (!code) bad = fieldError("code", "enter your access code") || bad;
  if (bad) { document.querySelector("[aria-invalid]").focus(); return; }
  $("signin-btn").disabled = true;
  $("status").textContent = "Signing in…";
  try {
    const me = await request("POST", "/api/auth/login", { student_id, code });
    if (me && me.csrf_token) window.__labCsrf = me.csrf_token;
    $("status").textContent = `Signed in as ${me.name || me.student_id}.`;
    document.body.dataset.signedIn = "1";
    location.assign(nextURL());
  } catch (err) {
    $("status").textContent = "";
    const box = $("form-error");
    if (err instanceof ApiError && err.status === 401) {
      fieldError("code", "this student ID and access code do not match");
      $("code").focus();
      box.textContent = "Sign-in failed: check your student ID and access code (ask your instructor for a new code if needed).";
    } else if (err instanceof ApiError && err.status === 429) {
      box.textContent = `Too many attempts: ${err.message}. Wait a minute and try again.`;
    } else if (err instanceof ApiError && err.status === 422) {
      let shown = false;
      for (const d of err.detail || []) shown = fieldError(String((d.loc || []).slice(-1)[0]), d.msg) || shown;
      box.textContent = shown ? "Fix the highlighted field." : err.message;
    } else {
      box.textContent = `Could not sign in: ${err.message}`;
    }
    box.hidden = false;
  } finally {
    $("signin-btn").disabled = false;
  }
}

async function main() {
  $("signin").addEventListener("submit", signIn);
  if (params.get("student")) $("student_id").value = params.get("student");
  if (params.get("code")) $("code").value = params.get("code");
  const me = await whoami();
  showIdentity(me);
  if (me.role !== "anonymous") $("current").textContent = `You are signed in as ${me.role === "instructor" ? "the instructor" : me.name || me.student_id}; signing in again replaces that.`;
  // a sign-in link carries both: sign in at once, then drop the code from the address bar
  if (params.get("student") && params.get("code")) {
    history.replaceState(null, "", location.pathname + (params.get("next") ? `?next=${encodeURIComponent(params.get("next"))}` : ""));
    $("signin").requestSubmit();
  } else {
    (params.get("student") ? $("code") : $("student_id")).focus();
  }
  document.body.dataset.ready = "1";
}
main();
