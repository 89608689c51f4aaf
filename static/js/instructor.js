// Instructor pages: sign in with the token, roster import, gradebook + CSV, one student's submissions,
// batch grading of a zip with a progress bar, Gradescope / PrairieLearn export links.
import { ApiError, download, el, getJSON, request, showIdentity, whoami } from "./api.js";
import { loadPlotly, reportView } from "./report.js";

const $ = (id) => document.getElementById(id);
const state = { job: null, poll: null, students: [] };
window.labInstructor = state; // for the browser tests

const num = (x) => (x === null || x === undefined || x === "" ? "" : typeof x === "number" ? String(Math.round(x * 100) / 100) : String(x));
const fmtDate = (iso) => { if (!iso) return ""; const d = typeof iso === "number" ? new Date(iso * 1000) : new Date(iso); return Number.isNaN(d.getTime()) ? String(iso) : d.toLocaleString(); };

function fail(boxId, err) {
  const box = $(boxId);
  box.textContent = err instanceof ApiError ? err.message : `Could not reach the server: ${err.message}`;
  box.hidden = false;
}

function fieldError(field, msg) {
  const f = document.querySelector(`[data-field="${field}"]`);
  if (!f) return;
  f.classList.add("invalid");
  const i = f.querySelector("input, select, textarea");
  if (i) { i.setAttribute("aria-invalid", "true"); i.focus(); }
  const e = f.querySelector(".error");
  if (e) e.textContent = msg;
}

function clearErrors(form) {
  for (const f of form.querySelectorAll(".field.invalid")) f.classList.remove("invalid");
  for (const e of form.querySelectorAll(".error")) e.textContent = "";
  for (const i of form.querySelectorAll("[aria-invalid]")) i.removeAttribute("aria-invalid");
  for (const b of form.querySelectorAll(".errorbox")) b.hidden = true;
}

/** A table from {columns, rows}, rows being objects or arrays. */
/** A table of ``rows`` (objects or arrays) under ``columns``; ``opts.labels`` maps a column to its header
 * (the column's own name stays as the header's tooltip); ``opts.blank`` is shown for a null cell. */
function table(columns, rows, label, opts = {}) {
  const cell = (r, c, j) => (Array.isArray(r) ? r[j] : r[c]);
  const labels = opts.labels || {};
  return el("table", { class: "grid", "aria-label": label },
    el("thead", {}, el("tr", {}, ...columns.map((c) => el("th", { scope: "col", title: labels[c] ? c : null }, labels[c] || c)))),
    el("tbody", {}, ...rows.map((r) => el("tr", {}, ...columns.map((c, j) => {
      const v = cell(r, c, j);
      if ((v === null || v === undefined) && opts.blank) return el("td", { class: "num blank", title: "nothing submitted" }, opts.blank);
      return el("td", { class: typeof v === "number" ? "num" : null }, num(v));
    })))));
}

// -- sign-in ---------------------------------------------------------------------------------
async function login(ev) {
  ev.preventDefault();
  clearErrors($("login"));
  const token = $("token").value.trim();
  if (!token) { fieldError("instructor_token", "enter the instructor token"); return; }
  $("login-btn").disabled = true;
  try {
    const me = await request("POST", "/api/auth/login", { instructor_token: token });
    if (me.csrf_token) window.__labCsrf = me.csrf_token;
    $("token").value = "";
    await start(me);
  } catch (err) {
    if (err instanceof ApiError && err.status === 401) fieldError("instructor_token", "this is not the instructor token");
    else if (err instanceof ApiError && err.status === 429) fieldError("instructor_token", `too many attempts: ${err.message}`);
    else fieldError("instructor_token", err.message);
  } finally {
    $("login-btn").disabled = false;
  }
}

// -- roster ------------------------------------------------------------------------------------
function studentsOf(res) {
  if (Array.isArray(res)) return res;
  return (res && (res.students || res.created || res.items)) || [];
}

async function importRoster(ev) {
  ev.preventDefault();
  clearErrors($("roster-form"));
  const file = $("roster-file").files[0];
  const text = $("roster-text").value.trim();
  if (!file && !text) { fieldError("roster-text", "choose a CSV file or paste the CSV"); $("err-roster").textContent = "choose a CSV file or paste the CSV"; return; }
  $("roster-btn").disabled = true;
  $("roster-status").textContent = "Importing…";
  try {
    let res;
    if (file) { const fd = new FormData(); fd.append("file", file); res = await request("POST", "/api/instructor/roster", fd); }
    else res = await request("POST", "/api/instructor/roster", text, { type: "text/csv" });
    const list = studentsOf(res);
    const withCodes = list.filter((s) => s.access_code || s.code);
    $("roster-status").textContent = `Imported ${list.length} student${list.length === 1 ? "" : "s"}.`;
    if (withCodes.length) showCodes(withCodes);
    await loadRoster();
    await loadGradebook();
  } catch (err) {
    $("roster-status").textContent = "";
    const msg = err instanceof ApiError ? err.message : err.message;
    fieldError(file ? "roster-file" : "roster-text", msg);
    $("err-roster").textContent = msg;
  } finally {
    $("roster-btn").disabled = false;
  }
}

/** A CSV cell a spreadsheet will not evaluate: text starting with = + - @ tab or CR gets a leading
 * apostrophe (OWASP's rule, as app/spreadsheet.py does for the server's CSVs); numbers stay numbers. */
export function csvSafe(v) {
  const s = String(v);
  const number = /^[+-]?(\d+(\.\d*)?|\.\d+)([eE][+-]?\d+)?$/.test(s);
  return /^[=+\-@\t\r]/.test(s) && !number ? `'${s}` : s;
}

function showCodes(list) {
  const link = (s) => s.signin_url || s.signin_link || s.link || `${location.origin}/signin#student=${encodeURIComponent(s.student_id)}&code=${encodeURIComponent(s.access_code || s.code)}`;
  const abs = (u) => (u.startsWith("/") ? location.origin + u : u);
  const rows = list.map((s) => el("tr", {}, el("td", {}, s.student_id), el("td", {}, s.name || [s.first_name, s.last_name].filter(Boolean).join(" ")),
    el("td", { class: "codes" }, s.access_code || s.code), el("td", {}, el("a", { href: abs(link(s)) }, "sign-in link"))));
  const csv = ["student_id,name,access_code,signin_link", ...list.map((s) => [s.student_id, s.name || "", s.access_code || s.code, abs(link(s))]
    .map((v) => `"${csvSafe(v).replace(/"/g, '""')}"`).join(","))].join("\n") + "\n";
  $("codes").replaceChildren(el("div", { class: "errorbox", style: "color:inherit;background:#fffbe8;border-color:#eedc9a" },
    el("p", { style: "margin:.1rem 0 .4rem" }, el("strong", {}, "Access codes are shown only now. "), "Download them before leaving this page."),
    el("button", { type: "button", id: "codes-csv", onclick: () => download("access-codes.csv", csv, "text/csv") }, "Download the codes (CSV)"),
    el("div", { class: "table-wrap" }, el("table", { class: "grid", id: "codes-table", "aria-label": "new access codes" },
      el("thead", {}, el("tr", {}, ...["student", "name", "access code", "link"].map((h) => el("th", { scope: "col" }, h)))),
      el("tbody", {}, ...rows)))));
}

async function loadRoster() {
  try {
    const list = studentsOf(await getJSON("/api/instructor/roster"));
    state.students = list;
    const pick = $("student-pick"), cur = pick.value;
    pick.replaceChildren(el("option", { value: "" }, "(choose a student)"),
      ...list.map((s) => el("option", { value: s.student_id }, `${s.student_id} – ${s.name || [s.first_name, s.last_name].filter(Boolean).join(" ")}`)));
    pick.value = cur;
    $("roster").replaceChildren(list.length ? table(["student_id", "name", "email"], list.map((s) => ({ ...s,
      name: s.name || [s.first_name, s.last_name].filter(Boolean).join(" ") })), "students")
      : el("p", { class: "muted" }, "No students yet: import a roster."));
  } catch (err) {
    $("roster").replaceChildren(el("p", { class: "errorbox" }, `Could not load the roster: ${err.message}`));
  }
}

// -- gradebook ---------------------------------------------------------------------------------
async function loadGradebook() {
  $("grades-status").textContent = "Loading…";
  try {
    const g = await getJSON("/api/instructor/gradebook");
    const cols = g.columns || (g.rows && g.rows[0] && !Array.isArray(g.rows[0]) ? Object.keys(g.rows[0]) : []);
    $("grades").replaceChildren(g.rows && g.rows.length ? table(cols, g.rows, "gradebook", { labels: g.labels, blank: "—" }) : el("p", { class: "muted" }, "No students or grades yet."));
    $("grades-status").textContent = `${(g.rows || []).length} row${(g.rows || []).length === 1 ? "" : "s"}.`;
  } catch (err) {
    $("grades-status").textContent = "";
    $("grades").replaceChildren(el("p", { class: "errorbox" }, `Could not load the gradebook: ${err.message}`));
  }
}

// -- one student's submissions -------------------------------------------------------------------
async function showStudent(ev) {
  ev.preventDefault();
  clearErrors($("student-form"));
  const sid = $("student-pick").value;
  if (!sid) { fieldError("student-pick", "choose a student"); return; }
  const box = $("student-subs");
  box.replaceChildren(el("p", { class: "muted" }, "Loading…"));
  try {
    const res = await getJSON(`/api/instructor/students/${encodeURIComponent(sid)}/submissions`);
    const subs = Array.isArray(res) ? res : res.submissions || [];
    if (!subs.length) { box.replaceChildren(el("p", { class: "muted" }, "No submissions.")); return; }
    const views = [];
    box.replaceChildren(...subs.map((s) => {
      const exp = (f) => el("a", { href: `/api/instructor/submissions/${encodeURIComponent(s.id)}/export?format=${f}`, download: `${s.id}-${f}.json` }, f === "gradescope" ? "Gradescope JSON" : "PrairieLearn JSON");
      const body = el("div", {});
      const d = el("details", { class: "panel", "data-submission": s.id },
        el("summary", {}, `${s.exercise_id} · ${fmtDate(s.submitted_at)} · ${num(s.score)} / ${num(s.max_score)}${s.late ? " · late" : ""}${s.origin ? ` · ${s.origin}` : ""}`),
        el("p", { class: "row small" }, "Export: ", exp("gradescope"), exp("prairielearn")), body);
      d.addEventListener("toggle", async () => {
        if (!d.open || body.childElementCount) return;
        body.append(el("h4", {}, "Code"), el("pre", { class: "codebox", tabindex: "0", "aria-label": "submitted code" }, s.source || "(no code stored)"));
        if (s.report) { const v = reportView(s.report, { mode: "instructor", meta: s }); body.append(el("h4", {}, "Report"), v.node); views.push(v); await v.drawPlots(); }
      });
      return d;
    }));
  } catch (err) {
    box.replaceChildren(el("p", { class: "errorbox", role: "alert" }, `Could not load the submissions: ${err.message}`));
  }
}

// -- batch grading -----------------------------------------------------------------------------------
async function uploadBatch(ev) {
  ev.preventDefault();
  clearErrors($("batch-form"));
  const file = $("batch-file").files[0];
  if (!file) { fieldError("batch-file", "choose a zip file of submissions"); return; }
  const fd = new FormData();
  fd.append("file", file);
  if ($("batch-exercise").value) fd.append("exercise", $("batch-exercise").value);
  $("batch-btn").disabled = true;
  $("batch-results").replaceChildren();
  try {
    const res = await request("POST", "/api/instructor/batches", fd);
    state.job = res.job_id;
    document.body.dataset.batchJob = res.job_id;
    $("batch-progress").hidden = false;
    $("batch-cancel").hidden = false;
    $("batch-bar").value = 0;
    $("batch-status").textContent = "Queued…";
    pollBatch();
  } catch (err) {
    $("batch-btn").disabled = false;
    const loc = (err.detail || []).map((d) => (d.loc || []).slice(-1)[0]);
    if (loc.includes("exercise")) fieldError("batch-exercise", err.message);
    else if (err instanceof ApiError && [400, 413, 422].includes(err.status)) fieldError("batch-file", err.message);
    else fail("batch-error", err);
  }
}

const DONE = new Set(["done", "finished", "completed", "succeeded", "failed", "cancelled", "canceled", "error"]);

async function pollBatch() {
  clearTimeout(state.poll);
  if (!state.job) return;
  try {
    const p = await getJSON(`/api/instructor/batches/${encodeURIComponent(state.job)}`);
    const total = p.total || 0, done = (p.done || 0) + (p.failed || 0);
    $("batch-bar").max = Math.max(total, 1);
    $("batch-bar").value = done;
    const eta = p.remaining_s !== null && p.remaining_s !== undefined && !DONE.has(p.status) ? `, about ${Math.ceil(p.remaining_s)} s left` : "";
    $("batch-label").textContent = `Grading: ${done} of ${total}${p.failed ? ` (${p.failed} failed)` : ""}`;
    $("batch-status").textContent = `${p.status}${eta}${p.elapsed_s ? ` · ${Number(p.elapsed_s).toFixed(0)} s elapsed` : ""}`;
    showStalled(p.stalled || []);
    if (DONE.has(p.status)) { finishBatch(p); return; }
  } catch (err) {
    $("batch-status").textContent = `Could not read the progress (retrying): ${err.message}`;
  }
  state.poll = setTimeout(pollBatch, 800);
}

// Items whose lease expired (their worker is gone) or that run longer than LAB_STALL_S, with the worker
// holding each: the instructor sees which files are stuck and where, before the batch is given up on.
function showStalled(items) {
  const box = $("batch-stalled");
  box.hidden = !items.length;
  if (!items.length) { box.replaceChildren(); return; }
  const rows = items.map((s) => ({ item: s.index, student: s.student_id, file: s.filename, worker: s.lease_owner,
                                   attempts: s.attempts, why: s.reason }));
  // no role="alert": the list is redrawn at every poll and must not be announced again each time
  box.replaceChildren(el("p", { class: "warnbox" }, `${items.length} item(s) look stalled:`),
    table(["item", "student", "file", "worker", "attempts", "why"], rows, "stalled items"));
}

function finishBatch(p) {
  $("batch-btn").disabled = false;
  $("batch-cancel").hidden = true;
  $("batch-retry").hidden = !(p.failed > 0 && p.status !== "cancelled");
  document.body.dataset.batchStatus = p.status;
  const results = p.results || [];
  if (results.length) {
    const rows = results.map((r) => {
      const entry = r.entry || r;
      const rep = r.report || {};
      return { student: entry.student_id, exercise: entry.exercise_id, file: entry.filename,
               score: rep.score ?? r.score, max: rep.max_score ?? r.max_score, status: r.status, message: r.message || "" };
    });
    $("batch-results").replaceChildren(table(["student", "exercise", "file", "score", "max", "status", "message"], rows, "batch results"));
  }
  loadGradebook();
}

async function cancelBatch() {
  if (!state.job) return;
  try { await request("DELETE", `/api/instructor/batches/${encodeURIComponent(state.job)}`); $("batch-status").textContent = "Cancelling…"; }
  catch (err) { fail("batch-error", err); }
}

// Grade the failed items again (POST /api/instructor/jobs/{id}/retry): the graded ones are kept.
async function retryBatch() {
  if (!state.job) return;
  $("batch-retry").disabled = true;
  try {
    const res = await request("POST", `/api/instructor/jobs/${encodeURIComponent(state.job)}/retry`);
    $("batch-retry").hidden = true;
    $("batch-cancel").hidden = false;
    $("batch-btn").disabled = true;
    delete document.body.dataset.batchStatus;
    $("batch-status").textContent = `${res.requeued} failed item(s) queued again…`;
    pollBatch();
  } catch (err) { fail("batch-error", err); }
  finally { $("batch-retry").disabled = false; }
}

// -- assignments ------------------------------------------------------------------------------------
async function loadAssignments() {
  try {
    const list = await getJSON("/api/instructor/assignments");
    state.assignments = list;
    if (!list.length) { $("assignments").replaceChildren(el("p", { class: "muted" }, "No assignments yet: the gradebook then has one column per exercise.")); return; }
    const late = (p) => (p && p.per_day ? `${Math.round(p.per_day * 100)} % per day${p.max_days !== null && p.max_days !== undefined ? `, at most ${p.max_days} days` : ""}` : "none");
    $("assignments").replaceChildren(el("table", { class: "grid", "aria-label": "assignments" },
      el("thead", {}, el("tr", {}, ...["ID", "title", "exercises", "due", "late penalty", "limit", "counts", "", ""].map((h) => el("th", { scope: "col" }, h)))),
      el("tbody", {}, ...list.map((a) => el("tr", { "data-assignment": a.id },
        el("td", {}, a.id), el("td", {}, a.title), el("td", {}, a.exercises.join(", ")), el("td", {}, fmtDate(a.due_at)),
        el("td", {}, late(a.late_policy)), el("td", {}, a.submission_limit ?? "none"), el("td", {}, a.counts),
        el("td", {}, el("a", { href: `/api/instructor/gradebook.csv?assignment=${encodeURIComponent(a.id)}`, download: `gradebook-${a.id}.csv` }, "gradebook CSV")),
        el("td", {}, el("button", { type: "button", class: "small", "aria-label": `delete assignment ${a.id}`, onclick: () => deleteAssignment(a.id) }, "Delete")))))));
  } catch (err) {
    $("assignments").replaceChildren(el("p", { class: "errorbox" }, `Could not load the assignments: ${err.message}`));
  }
}

async function deleteAssignment(id) {
  if (!confirm(`Delete assignment ${id}? The submissions stay.`)) return;
  try { await request("DELETE", `/api/instructor/assignments/${encodeURIComponent(id)}`); await Promise.all([loadAssignments(), loadGradebook()]); }
  catch (err) { $("assign-error").textContent = err.message; $("assign-error").hidden = false; }
}

async function createAssignment(ev) {
  ev.preventDefault();
  clearErrors($("assign-form"));
  const v = (id) => $(id).value.trim();
  const intOrNull = (id) => (v(id) === "" ? null : Number(v(id)));
  const due = v("a-due_at");
  const body = { id: v("a-id"), title: v("a-title"), exercises: [...$("a-exercises").querySelectorAll("input[type=checkbox]:checked")].map((o) => o.value),
                 due_at: due ? new Date(due).toISOString() : "", counts: $("a-counts").value,
                 late_policy: { per_day: Number(v("a-per_day") || 0), max_days: intOrNull("a-max_days") },
                 submission_limit: intOrNull("a-submission_limit") };
  let bad = false;
  if (!body.id) { fieldError("a-id", "give the assignment an ID, e.g. hw1"); bad = true; }
  if (!body.title) { fieldError("a-title", "give it a title"); bad = true; }
  if (!body.exercises.length) { fieldError("a-exercises", "choose at least one exercise"); bad = true; }
  if (!due) { fieldError("a-due_at", "choose the due date and time"); bad = true; }
  if (bad) return;
  $("assign-btn").disabled = true;
  try {
    await request("POST", "/api/instructor/assignments", body);
    $("assign-status").textContent = `Assignment ${body.id} created.`;
    $("assign-form").reset();  // ready for the next one (the choices of Counts and the exercises cleared too)
    await Promise.all([loadAssignments(), loadGradebook()]);
  } catch (err) {
    let shown = false;
    for (const d of err.detail || []) {
      const loc = (d.loc || []).filter((x) => x !== "body");
      const key = loc[0] === "late_policy" ? loc[1] : loc[0];
      if (key && document.querySelector(`[data-field="a-${key}"]`)) { fieldError(`a-${key}`, d.msg); shown = true; }
    }
    if (!shown) fail("assign-error", err);
  } finally {
    $("assign-btn").disabled = false;
  }
}

// -- similarity -----------------------------------------------------------------------------------------
async function similarity(ev) {
  ev.preventDefault();
  clearErrors($("sim-form"));
  const ex = $("sim-exercise").value;
  if (!ex) { fieldError("sim-exercise", "choose an exercise"); return; }
  $("sim").replaceChildren(el("p", { class: "muted" }, "Comparing…"));
  try {
    const r = await getJSON(`/api/instructor/similarity?exercise=${encodeURIComponent(ex)}&threshold=${encodeURIComponent($("sim-threshold").value || "0.9")}`);
    const pairs = r.pairs || [];
    $("sim").replaceChildren(pairs.length
      ? table(["student A", "student B", "similarity"], pairs.map((p) => [p.a.student_id, p.b.student_id, p.similarity]), "similar pairs")
      : el("p", { class: "muted" }, `No pair above the threshold among ${r.compared ?? "the"} students' latest submissions.`));
  } catch (err) {
    const loc = (err.detail || []).map((d) => (d.loc || []).slice(-1)[0]);
    $("sim").replaceChildren();
    fieldError(loc.includes("threshold") ? "sim-threshold" : "sim-exercise", err.message);
  }
}

// -- start-up ---------------------------------------------------------------------------------------
async function start(me) {
  showIdentity(me);
  if (me.role !== "instructor") {
    $("login").hidden = false;
    $("tools").hidden = true;
    if (me.role === "student") $("login-status").textContent = `You are signed in as student ${me.student_id}; sign in with the instructor token to continue.`;
    $("token").focus();
    document.body.dataset.ready = "1";
    return;
  }
  $("login").hidden = true;
  $("tools").hidden = false;
  try {
    const cat = await getJSON("/api/exercises");
    const items = (cat.sections || []).flatMap((s) => s.items || []).filter((x) => x.kind !== "example");
    $("batch-exercise").replaceChildren(el("option", { value: "" }, "(from the file names)"),
      ...items.map((x) => el("option", { value: x.id }, `${x.number}: ${x.title}`)));
    const opts = () => items.map((x) => el("option", { value: x.id }, `${x.number}: ${x.title}`));
    $("a-exercises").replaceChildren(...items.map((x) => el("label", { class: "check-item" },
      el("input", { type: "checkbox", value: x.id, name: "a-exercises" }), ` ${x.number}: ${x.title}`)));
    $("sim-exercise").replaceChildren(el("option", { value: "" }, "(choose an exercise)"), ...opts());
  } catch { /* the file names then have to say */ }
  await Promise.all([loadRoster(), loadGradebook(), loadAssignments()]);
  document.body.dataset.ready = "1";
  document.body.dataset.instructor = "1";
  setTimeout(() => loadPlotly().catch(() => {}), 50); // for the reports' plots, after the page is usable
}

async function main() {
  $("login").addEventListener("submit", login);
  $("roster-form").addEventListener("submit", importRoster);
  $("batch-form").addEventListener("submit", uploadBatch);
  $("batch-cancel").addEventListener("click", cancelBatch);
  $("batch-retry").addEventListener("click", retryBatch);
  $("student-form").addEventListener("submit", showStudent);
  $("grades-refresh").addEventListener("click", loadGradebook);
  $("assign-form").addEventListener("submit", createAssignment);
  $("sim-form").addEventListener("submit", similarity);
  await start(await whoami());
}
main();
