// The exercise page: statement, editor with the student's code, run / submit, the graded report,
// earlier submissions. Examples (kind "example") get a guided demo that opens the playground.
import { ApiError, el, getJSON, request, showIdentity, whoami } from "./api.js";
import { CodeEditor } from "./editor.js";
import { loadPlotly, reportView } from "./report.js";

const $ = (id) => document.getElementById(id);
const exerciseId = decodeURIComponent(location.pathname.split("/").filter(Boolean).pop() || "");
const storeKey = `lab.code.${exerciseId}`;
const state = { me: { role: "anonymous" }, ex: null, editor: null, busy: false };
window.labExercise = state; // for the browser tests

function scenarioURL(doc) {
  const b64 = btoa(unescape(encodeURIComponent(JSON.stringify(doc)))).replace(/\+/g, "-").replace(/\//g, "_").replace(/=+$/, "");
  return `/playground#s=${b64}`;
}

function fmtDate(iso) {
  if (!iso) return "";
  const d = typeof iso === "number" ? new Date(iso * 1000) : new Date(iso);
  return Number.isNaN(d.getTime()) ? String(iso) : d.toLocaleString();
}

const pts = (x) => (x === null || x === undefined ? "–" : String(Math.round(Number(x) * 100) / 100));

// -- the statement ---------------------------------------------------------------------------
function showExercise(ex) {
  document.title = `Nonlinear Control Lab: ${ex.kind === "example" ? "Example" : "Exercise"} ${ex.number}`;
  $("title").textContent = `${ex.kind === "example" ? "Example" : /^\d/.test(ex.number) ? "Exercise" : ""} ${ex.number}: ${ex.title}`.trim();
  $("crumb-section").textContent = ex.section ? `Section ${ex.section}` : "";
  // statement_html is rendered by the server from the exercise author's Markdown (MathML for the math)
  $("statement").innerHTML = ex.statement_html || "";
  if (ex.diagram_svg) { $("diagram").innerHTML = ex.diagram_svg; $("diagram-box").hidden = false; }
  $("ex-layout").hidden = false;
  if (ex.kind === "example") { showExample(ex); return; }
  showVariant(ex);

  if (ex.functions && ex.functions.length) {
    $("functions").replaceChildren(...ex.functions.map((f) => el("li", {}, el("code", {}, f.signature || f.name),
      f.doc ? el("span", { class: "muted" }, ` – ${f.doc}`) : null)));
    $("functions-box").hidden = false;
  }
  const checks = ex.checks || [];
  $("checks").replaceChildren(...checks.map((c) => el("li", {}, el("span", {}, c.name),
    el("span", { class: "badge" }, `${pts(c.points)} pt${c.points === 1 ? "" : "s"}`))));
  const hidden = ex.hidden || { count: 0, points: 0 };
  $("hidden-note").textContent = hidden.count
    ? `Plus ${hidden.count} hidden check${hidden.count === 1 ? "" : "s"} (${pts(hidden.points)} points), graded when you submit; their details are not shown.`
    : "";
  $("checks-box").hidden = false;
  showAssignment(ex.assignment);
  $("code-box").hidden = false;
  const saved = localStorage.getItem(storeKey);
  let saveTimer = null;
  state.editor = new CodeEditor($("editor"), {
    id: "code", label: `Python code for ${$("title").textContent}`, describedBy: "code-help", value: saved ?? ex.starter ?? "",
    onChange: (text) => {
      clearTimeout(saveTimer);
      saveTimer = setTimeout(() => {
        saveTimer = null;
        try { localStorage.setItem(storeKey, text); $("saved").textContent = "saved in this browser"; } catch { $("saved").textContent = "(could not save in this browser)"; }
      }, 300);
    },
  });
  // Leaving or reloading the page must not lose the last keystrokes still waiting for the debounce.
  window.addEventListener("pagehide", () => {
    if (saveTimer === null) return;
    clearTimeout(saveTimer);
    try { localStorage.setItem(storeKey, state.editor.value); } catch { /* storage full or disabled */ }
  });
  if (saved !== null && saved !== ex.starter) $("saved").textContent = "restored from this browser";
  $("run-checks").addEventListener("click", () => grade("run"));
  $("submit").addEventListener("click", () => grade("submit"));
  $("reset").addEventListener("click", () => {
    if (!confirm("Replace your code with the starter code? (Your current code is lost.)")) return;
    state.editor.value = ex.starter || "";
    state.editor.markError(null);
    localStorage.removeItem(storeKey);
    $("saved").textContent = "starter code restored";
  });
  if (state.me.role === "anonymous") {
    $("submit").setAttribute("aria-describedby", "signin-note");
    $("submit").after(el("span", { id: "signin-note", class: "muted small" }, "Submitting needs ",
      el("a", { href: `/signin?next=${encodeURIComponent(location.pathname)}` }, "sign-in"), "."));
  }
  if (state.me.role === "student") loadSubmissions();
}

function showExample(ex) {
  $("example-box").hidden = false;
  document.querySelector(".skip").hidden = true; // there is no editor to skip to
  if (ex.scenario) {
    $("open-playground").href = scenarioURL(ex.scenario);
    $("scenario-json").textContent = JSON.stringify(ex.scenario, null, 2);
  } else {
    $("open-playground").replaceWith(el("span", { class: "muted" }, "This example has no scenario to run."));
  }
}

// -- grading -------------------------------------------------------------------------------
// Run and submit are queued with ?wait=false: the answer (202) is the grading's state, which the page
// follows at its status_url (GET /api/gradings/{id}) until it is done, showing the place in the queue
// ("position 3 in the queue, about 20 s") and, while it runs, the grader's progress if it reports any.
const sleep = (ms) => new Promise((r) => setTimeout(r, ms));
const secs = (x) => `${Math.max(1, Math.round(Number(x) || 0))} s`;

function setBusy(on, label) {
  state.busy = on;
  for (const id of ["run-checks", "submit", "reset"]) $(id).disabled = on;
  $("report").setAttribute("aria-busy", on ? "true" : "false");
  document.body.dataset.grading = on ? "1" : "";
  if (!on) delete document.body.dataset.gradingState;
  const status = $("status");
  clearInterval(state.timer);
  if (!on) return;
  const t0 = performance.now();
  state.waitLine = `${label}…`;
  status.className = "status";
  const text = el("span", { id: "status-text" }, state.waitLine);
  status.replaceChildren(el("span", { class: "spinner", "aria-hidden": "true" }), text);
  const tick = () => { text.textContent = `${state.waitLine} · ${((performance.now() - t0) / 1000).toFixed(0)} s so far`; };
  state.timer = setInterval(tick, 1000);
  state.tick = tick;
}

/** The status line for a grading's state: its place in the queue, or what it is doing. */
function waitLine(g) {
  if (g.state === "queued") {
    const about = g.estimated_wait_s > 0 ? `, about ${secs(g.estimated_wait_s)}` : "";
    return `Waiting: position ${g.position} in the queue${about}`;
  }
  const p = g.progress;
  if (p && p.current) return `Running check ${Math.min(p.done + 1, p.total)} of ${p.total}: ${p.current}`;
  if (p && p.total) return `Running: ${p.done} of ${p.total} checks done`;
  const what = g.checks ? `${g.checks} check${g.checks === 1 ? "" : "s"}` : "the checks";
  return g.estimated_left_s > 0 ? `Running ${what}, about ${secs(g.estimated_left_s)} left` : `Running ${what}`;
}

function showWait(g) {
  state.waitLine = waitLine(g);
  document.body.dataset.gradingState = g.state;
  if (state.tick) state.tick();
}

/** Queue a grading and follow it until it has ended; its result (what the synchronous call answers). */
async function queued(url, source) {
  let g = await request("POST", `${url}?wait=false`, { source });
  for (;;) {
    if (g.state === "done") return g.result;
    if (g.state === "failed") {
      const e = g.error || { status: 500, message: "the grading failed" };
      throw new ApiError(e.status, e.message, e.detail);
    }
    showWait(g);
    await sleep(g.state === "queued" ? 1000 : 500);
    g = await getJSON(g.status_url);
  }
}

/** Per-student numbers (issue 15): say whose numbers the statement shows, and link the playground to that plant
 *  (the server builds the link, a #s= share link of the playground, from the same numbers as the checks). */
function showVariant(ex) {
  const v = ex.variant;
  if (v && !v.book) {
    $("variant-note").textContent = `These are your own numbers (${v.label}); other students have different ones. Your submissions are graded with them.`;
    $("variant-note").hidden = false;
  }
  if (ex.playground_url) {
    $("try-link").href = ex.playground_url;
    $("try-link").textContent = v ? "Try my numbers in the playground" : "Try this plant in the playground";
    $("try-numbers").hidden = false;
  }
}

/** The assignment line: due date and submissions left (null: no assignment holds this exercise). */
function showAssignment(a) {
  if (!a) return;
  const left = a.submissions_left === null || a.submissions_left === undefined ? "no limit on submissions" : `${a.submissions_left} submission${a.submissions_left === 1 ? "" : "s"} left`;
  $("assignment").textContent = `Assignment "${a.title}": due ${fmtDate(a.due_at)}; ${left}.`;
}

/** After a submission (or a refusal): the server's count of submissions left, without a reload. */
async function refreshAssignment() {
  try {
    const ex = await getJSON(`/api/exercises/${encodeURIComponent(exerciseId)}`);
    showAssignment(ex.assignment);
  } catch { /* the line stays as it was; the next page load corrects it */ }
}

function showActionError(html) {
  const box = $("action-error");
  box.replaceChildren(...html);
  box.hidden = false;
}

async function grade(mode) {
  if (state.busy) return;
  $("action-error").hidden = true;
  if (mode === "submit" && state.me.role !== "student") {
    showActionError(state.me.role === "instructor"
      ? ["Submissions are made by students; sign in as a student to submit (Run visible checks works for everyone)."]
      : ["You need to sign in to submit. ", el("a", { href: `/signin?next=${encodeURIComponent(location.pathname)}` }, "Sign in with your access code"),
         " (your code stays here)."]);
    $("status").textContent = "";
    return;
  }
  const source = state.editor.value;
  state.editor.markError(null);
  setBusy(true, mode === "run" ? "Running the visible checks" : "Grading your submission");
  try {
    let report, meta = null;
    const base = `/api/exercises/${encodeURIComponent(exerciseId)}`;
    if (mode === "run") {
      report = await queued(`${base}/run`, source);
      report = report.report || report;
    } else {
      const sub = await queued(`${base}/submissions`, source);
      report = sub.report;
      meta = sub;
    }
    await showReport(report, { mode, meta });
    const note = (report.grading || (meta && meta.grading) || {}).note;
    if (note) $("report").prepend(el("p", { class: "muted small", id: "grading-note" }, `Time limit: ${note}.`));
    $("status").className = "status ok";
    $("status").textContent = mode === "run" ? "Visible checks done (not recorded)." : "Submitted and graded.";
    if (mode === "submit") { loadSubmissions(); refreshAssignment(); }
  } catch (err) {
    if (mode === "submit") refreshAssignment();
    $("status").className = "status error";
    $("status").textContent = "";
    if (err instanceof ApiError && err.status === 401) {
      showActionError(["Your session has ended: ", el("a", { href: `/signin?next=${encodeURIComponent(location.pathname)}` }, "sign in again"), " to submit."]);
    } else if (err instanceof ApiError && err.status === 422 && (err.detail || []).some((d) => (d.loc || []).includes("source"))) {
      showActionError([`Your code: ${err.message}`]);
      state.editor.focus();
    } else {
      showActionError([err instanceof ApiError ? err.message : `Could not reach the server: ${err.message}`]);
    }
  } finally {
    setBusy(false);
    document.body.dataset.graded = String(Number(document.body.dataset.graded || 0) + 1);
  }
}

/** The line of the student's file that a report blames: the first check's ``error_line`` (the server
 * reads it from the check's message, "... line N ..."), else a "line N" in the load error; or null. */
function errorLine(report) {
  const n = (report.checks || []).map((c) => c.error_line).find((x) => Number.isInteger(x) && x > 0);
  if (n) return n;
  const m = /\bline (\d+)\b/.exec(report.load_error || "");
  return m ? Number(m[1]) : null;
}

async function showReport(report, { mode, meta }) {
  const box = $("report");
  const view = reportView(report, {
    mode, meta, hidden: state.ex.hidden,
    onLine: (n) => { state.editor.markError(n); state.editor.focus(); },
  });
  box.replaceChildren(view.node);
  $("report-box").hidden = false;
  // an earlier submission's report ("view") is about that submission's code, not the editor's
  if (mode !== "view") state.editor.markError(errorLine(report));
  await view.drawPlots();
  document.body.dataset.reportScore = String(report.score);
}

// -- earlier submissions ------------------------------------------------------------------------
async function loadSubmissions() {
  $("subs-box").hidden = false;
  try {
    const list = await getJSON(`/api/exercises/${encodeURIComponent(exerciseId)}/submissions`);
    const items = Array.isArray(list) ? list : list.submissions || [];
    if (!items.length) { $("subs").replaceChildren(el("p", { class: "muted" }, "No submissions yet.")); return; }
    const rows = items.map((s) => el("tr", {},
      el("td", {}, fmtDate(s.submitted_at)),
      el("td", {}, `${pts(s.score)} / ${pts(s.max_score)}`),
      el("td", {}, s.late ? `late (−${pts(s.penalty)})` : "on time"),
      el("td", {}, el("button", { type: "button", class: "small", onclick: () => openSubmission(s.id) }, "View"))));
    $("subs").replaceChildren(el("table", { class: "metrics subs" },
      el("thead", {}, el("tr", {}, ...["Submitted", "Score", "", ""].map((h) => el("th", { scope: "col" }, h)))),
      el("tbody", {}, ...rows)));
  } catch (err) {
    $("subs").replaceChildren(el("p", { class: "errorbox" }, `Could not load your submissions: ${err.message}`));
  }
}

async function openSubmission(id) {
  try {
    const s = await getJSON(`/api/submissions/${encodeURIComponent(id)}`);
    await showReport(s.report, { mode: "view", meta: s });
    const load = el("button", { type: "button", onclick: () => {
      if (!confirm("Replace the code in the editor with this submission's code?")) return;
      state.editor.value = s.source || "";
      localStorage.setItem(storeKey, state.editor.value);
    } }, "Load this submission's code into the editor");
    $("report").prepend(el("p", {}, `Submission of ${fmtDate(s.submitted_at)}. `, load));
    $("report-box").scrollIntoView({ block: "start" });
  } catch (err) {
    showActionError([`Could not open the submission: ${err.message}`]);
  }
}

// -- start-up -------------------------------------------------------------------------------------
async function main() {
  const [me, ex] = await Promise.all([whoami(), getJSON(`/api/exercises/${encodeURIComponent(exerciseId)}`).catch((e) => e)]);
  state.me = me;
  showIdentity(me);
  if (ex instanceof Error) {
    $("title").textContent = "Exercise not found";
    $("load-error").textContent = ex.status === 404 ? `There is no exercise "${exerciseId}". ` : `Could not load the exercise: ${ex.message}`;
    $("load-error").append(el("a", { href: "/" }, "Back to the chapter map"));
    $("load-error").hidden = false;
    return;
  }
  state.ex = ex;
  showExercise(ex);
  // the code is shown (in a plain text box) at once; the page is ready once the real editor is in
  if (state.editor) await state.editor.ready;
  document.body.dataset.readyMs = String(Math.round(performance.now()));
  document.body.dataset.ready = "1";
  // plotly (4.8 MB) is fetched after the page is usable, so the first report draws at once
  setTimeout(() => loadPlotly().catch(() => {}), 50);
}

main().catch((err) => {
  $("load-error").textContent = `Could not start the page: ${err.message}`;
  $("load-error").hidden = false;
});
