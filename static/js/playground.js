// The playground: build a scenario from forms, run it, animate it in 3-D, plot it, compare, share.
import { ApiError, download, el, getJSON, postJSON, showIdentity, whoami } from "./api.js";
import { fieldFor, fieldsFor, getPath, readFields, readInput, setPath } from "./forms.js";
import { drawDamping, drawRuns, loadPlotly, runCSV, setCursor, TIME_PLOTS } from "./plots.js";
import { View3D } from "./view3d.js";

const $ = (id) => document.getElementById(id);
const state = { models: [], controllers: [], trajectories: [], presets: {}, runs: { A: null, B: null }, notebook: [], view: null, anim: null };
window.lab = state; // for the browser tests and the curious
state.buildScenario = () => buildScenario();

// What each kind of run asks POST /api/simulations for (?fields=): what the page shows, never the 3-D frames
// (the 3-D view is drawn by /api/viz/animation from t, q and q_d).
// A run: the plots, the metrics table and the CSV download (t, q, qd, q_d, error, tau, signals, overlays).
export const RUN_FIELDS = "t,q,qd,q_d,error,tau,signals,metrics,overlays";
// Live mode: only what the plots and the metrics table draw.
export const LIVE_FIELDS = "t,q,q_d,error,tau,signals,metrics,overlays";
state.fields = { run: RUN_FIELDS, live: LIVE_FIELDS };

const byName = (list, name) => list.find((x) => x.name === name);
const model = () => byName(state.models, $("model-name").value);
// A chain's joint count is its number of links (an imported URDF, a preset); other models say theirs.
const nOf = () => state.chainN || (model() && model().n) || 1;
const fill = (n, x) => Array.from({ length: n }, () => x);

// -- default trajectories sized to the plant ---------------------------------------------
function trajectoryDefaults(type, n) {
  const z = fill(n, 0), h = fill(n, 0.5);
  switch (type) {
    case "setpoint": return { q: h };
    case "step": return { q_initial: z, q_final: h, time: 0 };
    case "cubic": case "quintic": return { points: [z, h], durations: [2] };
    case "sinusoid": return { offset: z, amplitude: fill(n, 0.3), frequency: 0.5 };
    case "sampled": return { t: [0, 1, 2], q: [z, h, h] };
    default: return {};
  }
}

// -- building the forms ------------------------------------------------------------------
function buildModelForms(values = {}, estimate = null) {
  const m = model();
  $("model-desc").textContent = m.description;
  $("model-params").replaceChildren(...fieldsFor("model.params", m.params_schema, values));
  const est = { ...m.defaults, ...values, ...(estimate || {}) };
  $("estimate-params").replaceChildren(...fieldsFor("model_estimate.params", m.params_schema, est));
}

function buildControllerForm(values = {}) {
  const c = byName(state.controllers, $("controller-name").value);
  $("controller-desc").textContent = c.description;
  $("controller-params").replaceChildren(...fieldsFor("controller.params", c.params_schema, values));
}

function buildTrajectoryForm(values = null) {
  const tr = byName(state.trajectories, $("trajectory-type").value);
  $("trajectory-desc").textContent = tr.description;
  const v = values || trajectoryDefaults(tr.name, nOf());
  const fields = fieldsFor("trajectory", tr.params_schema, v, ["type"]);
  // required trajectory fields have no default: always send them
  for (const i of fields.map((f) => f.querySelector("[data-path]"))) if (i && (tr.params_schema.required || []).includes(i.dataset.path.split(".")[1])) i.dataset.always = "1";
  $("trajectory-params").replaceChildren(...fields);
}

const RUN_SCHEMA = {
  properties: {
    duration: { type: "number", default: 5, title: "Duration", description: "simulated time [s], > 0, at most 600" },
    servo_rate: { type: "number", default: 1000, title: "Servo rate", description: "servo (sampling) rate [Hz], 1 to 100000" },
    substeps: { type: "integer", default: 1, title: "Integration substeps", description: "RK4 steps per servo tick, 1 to 100" },
    computation_delay: { type: "boolean", default: false, title: "Torque applied one tick late", description: "computation delay of one servo period (Section 10.5)" },
    "initial_state.q": { type: "array", items: { type: "number" }, default: null, title: "Initial positions q(0)", description: "blank = the desired position at t = 0 [rad or m]" },
    "initial_state.qd": { type: "array", items: { type: "number" }, default: null, title: "Initial velocities", description: "blank = zero [rad/s or m/s]" },
  },
};

const DIST_SCHEMA = {
  properties: {
    "disturbance.type": { enum: ["none", "constant", "step", "pulse", "sinusoid"], default: "none", title: "Disturbance torque", description: "added at the joints (Fig. 10.8)" },
    "disturbance.torque": { type: "array", items: { type: "number" }, default: null, title: "Torque", description: "per joint [N m or N]" },
    "disturbance.start": { type: "number", default: null, title: "Start", description: "switch-on time of step / pulse [s]" },
    "disturbance.width": { type: "number", default: null, title: "Pulse width", description: "[s]" },
    "disturbance.frequency": { type: "number", default: null, title: "Frequency", description: "of a sinusoidal disturbance [Hz]" },
    "noise.q_std": { anyOf: [{ type: "number" }, { type: "array", items: { type: "number" } }], default: 0, title: "Position noise", description: "standard deviation of the measured q [rad or m]" },
    "noise.qd_std": { anyOf: [{ type: "number" }, { type: "array", items: { type: "number" } }], default: 0, title: "Velocity noise", description: "standard deviation of the measured qd [rad/s or m/s]" },
    "noise.seed": { type: "integer", default: 0, title: "Noise seed", description: "seed of the noise generator, >= 0" },
  },
};

function buildFixedForms() {
  $("run-params").replaceChildren(...fieldsFor("", RUN_SCHEMA));
  $("dist-params").replaceChildren(...fieldsFor("", DIST_SCHEMA));
}

function input(path) { return document.querySelector(`#scenario [data-path="${path}"]`); }

function setInput(path, value) {
  const i = input(path);
  if (!i) return;
  if (i.type === "checkbox") i.checked = Boolean(value);
  else if (i.dataset.kind === "json") i.value = JSON.stringify(value);
  else i.value = Array.isArray(value) ? value.join(", ") : value ?? "";
}

// -- the scenario document ---------------------------------------------------------------
export function buildScenario() {
  const form = $("scenario");
  const doc = {
    model: { name: $("model-name").value, params: readFields($("model-params"), "model.params") },
    controller: { name: $("controller-name").value, params: readFields($("controller-params"), "controller.params") },
    trajectory: { type: $("trajectory-type").value, ...readFields($("trajectory-params"), "trajectory") },
  };
  const run = readFields($("run-params"));
  for (const k of ["duration", "servo_rate", "substeps", "computation_delay"]) if (run[k] !== undefined) doc[k] = run[k];
  if (run.initial_state) doc.initial_state = run.initial_state;
  // duration is always written, so a shared scenario says how long it runs
  if (doc.duration === undefined) doc.duration = readInput(input("duration")) ?? 5;
  if ($("mismatch").checked) {
    // only the parameters where the estimate differs from the plant
    const plant = { ...model().defaults, ...doc.model.params };
    const est = {};
    for (const i of $("estimate-params").querySelectorAll("[data-path]")) {
      const v = readInput(i), key = i.dataset.path.split(".").pop();
      if (v !== undefined && JSON.stringify(v) !== JSON.stringify(plant[key])) est[key] = v;
    }
    doc.model_estimate = { params: est };
  }
  const dtype = input("disturbance.type").value;
  if (dtype !== "none") {
    const d = { type: dtype };
    for (const k of ["torque", "start", "width", "frequency"]) {
      const i = input(`disturbance.${k}`);
      const v = readInput(i);
      if (v !== undefined && !i.closest(".field").hidden) d[k] = v;
    }
    doc.disturbance = d;
  }
  const noise = {};
  for (const k of ["q_std", "qd_std", "seed"]) { const v = readInput(input(`noise.${k}`)); if (v !== undefined && v !== 0) noise[k] = v; }
  if (noise.q_std !== undefined || noise.qd_std !== undefined) doc.noise = noise;
  form.dataset.scenario = JSON.stringify(doc);
  return doc;
}

function showDisturbanceFields() {
  const type = input("disturbance.type").value;
  const need = { none: [], constant: ["torque"], step: ["torque", "start"], pulse: ["torque", "start", "width"], sinusoid: ["torque", "frequency"] }[type];
  for (const k of ["torque", "start", "width", "frequency"]) input(`disturbance.${k}`).closest(".field").hidden = !need.includes(k);
}

/** Put a scenario document into the forms. */
/** Throw a readable error when the forms cannot show a scenario (e.g. a Cartesian path from a shared link). */
function checkLoadable(doc) {
  const offered = { model: state.models, controller: state.controllers, trajectory: state.trajectories };
  const names = { model: doc.model && doc.model.name, controller: doc.controller && doc.controller.name,
    trajectory: doc.trajectory && doc.trajectory.type };
  for (const [what, name] of Object.entries(names)) {
    if (!offered[what].some((x) => x.name === name)) {
      throw new Error(`the playground's forms have no ${what} "${name}"; run this scenario through the API ` +
        "(POST /api/simulations) instead. The programming exercise is loaded.");
    }
  }
}

function loadScenario(doc) {
  checkLoadable(doc);
  $("model-name").value = doc.model.name;
  const links = doc.model.params && doc.model.params.links;
  state.chainN = Array.isArray(links) ? links.length : null;
  buildModelForms(doc.model.params || {}, doc.model_estimate ? doc.model_estimate.params : null);
  $("controller-name").value = doc.controller.name;
  buildControllerForm(doc.controller.params || {});
  const { type, ...traj } = doc.trajectory;
  $("trajectory-type").value = type;
  buildTrajectoryForm(traj);
  buildFixedForms();
  for (const k of ["duration", "servo_rate", "substeps", "computation_delay"]) if (doc[k] !== undefined) setInput(k, doc[k]);
  if (doc.initial_state) for (const k of ["q", "qd"]) if (doc.initial_state[k]) setInput(`initial_state.${k}`, doc.initial_state[k]);
  $("mismatch").checked = Boolean(doc.model_estimate);
  $("estimate-params").hidden = !doc.model_estimate;
  if (doc.disturbance) for (const [k, v] of Object.entries(doc.disturbance)) setInput(`disturbance.${k}`, v);
  if (doc.noise) for (const [k, v] of Object.entries(doc.noise)) setInput(`noise.${k}`, v);
  wireFixed();
  refreshScene();
}

function wireFixed() {
  input("disturbance.type").addEventListener("change", showDisturbanceFields);
  showDisturbanceFields();
}

// -- errors next to the fields -------------------------------------------------------------
function clearErrors() {
  for (const f of document.querySelectorAll("#scenario .field.invalid")) f.classList.remove("invalid");
  for (const e of document.querySelectorAll("#scenario .error")) e.textContent = "";
  for (const i of document.querySelectorAll("#scenario [aria-invalid]")) i.removeAttribute("aria-invalid");
  $("form-error").hidden = true;
}

function fieldError(path, msg) {
  const i = input(path);
  if (!i) return false;
  const wrap = i.closest(".field");
  for (let d = wrap.closest("details"); d; d = d.parentElement.closest("details")) d.open = true;
  if (wrap.closest("[hidden]") && wrap.closest("#estimate-params")) { $("mismatch").checked = true; $("estimate-params").hidden = false; }
  wrap.classList.add("invalid");
  i.setAttribute("aria-invalid", "true");
  const e = wrap.querySelector(".error");
  e.textContent = e.textContent ? `${e.textContent}; ${msg}` : msg;
  return true;
}

/** Show each 422 detail next to the input it names (the longest field path found in its text). */
function showApiError(err, focus = true) {
  const paths = [...document.querySelectorAll("#scenario [data-path]")].map((i) => i.dataset.path).sort((a, b) => b.length - a.length);
  const details = err.detail && err.detail.length ? err.detail : [{ loc: [], msg: err.message }];
  let first = null;
  for (const d of details) {
    const loc = (d.loc || []).filter((x) => x !== "body").join(".");
    const text = `${loc}: ${d.msg}`;
    let target = paths.find((p) => new RegExp(`(^|[^\\w.])${p.replace(/\./g, "\\.")}(?![\\w])`).test(text));
    if (!target) target = paths.find((p) => loc && (loc === p || loc.startsWith(p + ".")));
    if (!target) {
      const top = loc.split(".")[0];
      target = { model: "model.name", controller: "controller.name", trajectory: "trajectory.type", model_estimate: "model.name" }[top]
        || paths.find((p) => p.startsWith(top + "."));
    }
    const clean = d.msg.replace(/^[\w.]+: /, "");
    if (target && fieldError(target, clean)) first = first || input(target);
  }
  const box = $("form-error");
  box.textContent = `The server did not accept the scenario: ${err.message}`;
  box.hidden = false;
  if (first && focus) first.focus();
}

// -- 3-D ------------------------------------------------------------------------------------
let sceneTimer = null;
function refreshScene() {
  clearTimeout(sceneTimer);
  sceneTimer = setTimeout(async () => {
    if (!state.view) return;
    try {
      const doc = buildScenario();
      const q = (doc.initial_state && doc.initial_state.q) || null;
      const ok = Array.isArray(q) && q.length === nOf();
      const res = await postJSON("/api/viz/scene", { model: doc.model, q: ok ? q : null });
      state.view.apply(res.commands);
      state.view.duration = 0;
      setPlayer(false);
    } catch { /* an invalid parameter: the run button reports it */ }
  }, 150);
}

function setPlayer(enabled) {
  for (const id of ["play", "scrub"]) $(id).disabled = !enabled;
  $("scrub").max = String(state.view ? state.view.duration : 1);
}

function tick() {
  const v = state.view;
  if (v && v.duration > 0) {
    const t = v.time;
    if (!$("scrub").matches(":active")) $("scrub").value = String(t);
    $("time").textContent = `${t.toFixed(2)} s`;
    $("scrub").setAttribute("aria-valuetext", `${t.toFixed(2)} s`);
    $("play").textContent = v.playing ? "Pause" : "Play";
    // the linked time cursor on the plots, at most ~8 times a second (a relayout per plot is not free)
    const now = performance.now();
    if (now - (tick.last || 0) > 120) { tick.last = now; setCursor(t); }
  }
  requestAnimationFrame(tick);
}

// -- runs -----------------------------------------------------------------------------------
function fmt(x) {
  if (x === null || x === undefined) return "–";
  if (Array.isArray(x)) return x.map(fmt).join(", ");
  if (typeof x === "number") return Math.abs(x) >= 1e4 || (Math.abs(x) < 1e-3 && x !== 0) ? x.toExponential(3) : x.toPrecision(4);
  return String(x);
}

// The metrics the table shows, with readable names and units ({u}: rad or m, {tau}: N m or N).
const METRIC_LABELS = {
  rms_error: "RMS error per joint [{u}]",
  rms_error_total: "RMS error, all joints [{u}]",
  max_abs_error: "largest |error| per joint [{u}]",
  final_error: "error at the end [{u}]",
  max_abs_torque: "largest |torque| per joint [{tau}]",
};

/** Joint count of a kept run (its answer's model). */
const jointsOf = (run) => ((run.response.model || {}).n ?? (run.response.q && run.response.q[0] ? run.response.q[0].length : 0));

/** The runs drawn beside the latest: the previous one when "Compare" is ticked, and the ticked notebook runs;
 * never a run of a plant with another joint count (its curves would not mean the same joints). */
function references() {
  const { A, B } = state.runs;
  const refs = [];
  const skipped = [];
  if ($("compare").checked && A) (jointsOf(A) === jointsOf(B) ? refs : skipped).push({ ...A, tag: "A", label: "A (previous)" });
  for (const k of state.notebook) {
    if (!k.shown) continue;
    (jointsOf(k.run) === jointsOf(B) ? refs : skipped).push({ ...k.run, tag: `#${k.id}`, label: `#${k.id} (kept)` });
  }
  const note = $("compare-note");
  if (note) note.textContent = skipped.length
    ? `Not drawn: ${skipped.map((r) => r.label).join(", ")} (${jointsOf(skipped[0])} joints; the latest run has ${jointsOf(B)}).` : "";
  return refs;
}

function showMetrics(refs) {
  const { B } = state.runs;
  const runs = refs.length ? [...refs.map((r) => [r.label, r]), ["B (latest)", B]] : [["latest", B]];
  const keys = Object.keys(METRIC_LABELS)
    .filter((k) => runs.some(([, r]) => r.response.metrics && r.response.metrics[k] !== undefined));
  const info = (B.response.model || {});
  const unit = info.angular === false ? "m" : "rad", tunit = info.angular === false ? "N" : "N m";
  const label = (k) => METRIC_LABELS[k].replace("{u}", unit).replace("{tau}", tunit);
  const head = el("tr", {}, el("th", { scope: "col" }, "metric"), ...runs.map(([n, r]) => el("th", { scope: "col" }, `${n}: ${r.scenario.controller.name}`)));
  const rows = [el("tr", {}, el("td", {}, "status"), ...runs.map(([, r]) => el("td", {}, r.response.status + (r.response.message ? ` (${r.response.message})` : ""))))]
    .concat(keys.map((k) => el("tr", {}, el("td", { title: k }, label(k)), ...runs.map(([, r]) => el("td", {}, fmt(r.response.metrics[k]))))));
  $("metrics").replaceChildren(el("table", { class: "metrics", "aria-label": "run metrics" }, el("thead", {}, head), el("tbody", {}, ...rows)));
}

function redraw() {
  const { B } = state.runs;
  if (!B) return;
  const refs = references();
  drawRuns(B, refs);
  showMetrics(refs);
  $("keep").disabled = false;
  if (state.notebook.length) showNotebook();  // which kept runs can be drawn with this one
  // click a time plot: the 3-D view jumps to that time (the cursor follows)
  for (const id of TIME_PLOTS) {
    const gd = $(id);
    if (!gd || !gd.on || gd.dataset.linked) continue;
    gd.dataset.linked = "1";
    gd.on("plotly_click", (ev) => {
      const x = ev && ev.points && ev.points[0] ? Number(ev.points[0].x) : NaN;
      if (state.view && state.view.duration > 0 && Number.isFinite(x)) { state.view.seek(Math.min(Math.max(x, 0), state.view.duration)); setPlayer(true); }
    });
  }
}

function shareURL(doc) {
  const b64 = btoa(unescape(encodeURIComponent(JSON.stringify(doc)))).replace(/\+/g, "-").replace(/\//g, "_").replace(/=+$/, "");
  return `${location.origin}/playground#s=${b64}`;
}

function fromHash() {
  const h = new URLSearchParams(location.hash.slice(1));
  if (h.get("s")) {
    const b64 = h.get("s").replace(/-/g, "+").replace(/_/g, "/");
    return JSON.parse(decodeURIComponent(escape(atob(b64 + "===".slice((b64.length + 3) % 4)))));
  }
  if (h.get("preset") && state.presets[h.get("preset")]) return state.presets[h.get("preset")];
  return null;
}

/** Load a run's motion into the 3-D view (POST /api/viz/animation) and play it. */
async function loadAnimation(doc, response) {
  const body = { model: doc.model, t: response.t, q: response.q, q_d: response.q_d };
  state.anim = body;
  if (!state.view) return;  // the 3-D view could not be built (no WebGL): the plots still show the run
  const viz = await postJSON("/api/viz/animation", body);
  state.view.load(viz.commands, viz.info);
  state.view.speed = Number($("speed").value);
  state.animStale = false;
  setPlayer(true);
  state.view.play();
}

// -- the notebook: runs kept to compare later ones with (like a lab notebook, or MATLAB's Simulation Data Inspector)
const NOTEBOOK_MAX = 12;
let notebookId = 0;

/** A short description of a run for the notebook: law, its gains, the plant. */
function describeRun(run) {
  const c = run.scenario.controller || {}, p = c.params || {};
  const gains = Object.entries(p).filter(([, v]) => typeof v === "number" || Array.isArray(v)).slice(0, 3)
    .map(([k, v]) => `${k} = ${Array.isArray(v) ? v.join("/") : v}`).join(", ");
  return `${c.name}${gains ? ` (${gains})` : ""} on ${run.scenario.model.name}, ${jointsOf(run)} joint${jointsOf(run) === 1 ? "" : "s"}`;
}

function keepInNotebook() {
  const B = state.runs.B;
  if (!B) return;
  state.notebook.push({ id: ++notebookId, run: { ...B, live: false }, shown: true, label: describeRun(B) });
  if (state.notebook.length > NOTEBOOK_MAX) state.notebook.shift();  // the oldest goes
  showNotebook();
  redraw();
}

function showNotebook() {
  const B = state.runs.B;
  $("notebook-box").hidden = state.notebook.length === 0;
  $("notebook-count").textContent = String(state.notebook.length);
  $("notebook").replaceChildren(...state.notebook.map((k) => {
    const other = B && jointsOf(k.run) !== jointsOf(B);
    const box = el("input", { type: "checkbox", id: `nb-${k.id}`, disabled: other ? true : null,
      onchange: (e) => { k.shown = e.target.checked; redraw(); } });
    box.checked = k.shown && !other;
    const m = k.run.response.metrics || {};
    return el("li", { "data-run": String(k.id) }, box,
      el("label", { for: `nb-${k.id}` }, el("strong", {}, `#${k.id}`), ` ${k.label}`,
        m.rms_error_total !== undefined ? el("span", { class: "muted" }, ` — RMS error ${fmt(m.rms_error_total)}`) : null,
        other ? el("span", { class: "muted" }, " (another joint count: not comparable with the latest run)") : null),
      el("button", { type: "button", class: "link", "aria-label": `remove run #${k.id}`,
        onclick: () => { state.notebook = state.notebook.filter((x) => x !== k); showNotebook(); redraw(); } }, "remove"));
  }));
}

/** Keep a finished run: B becomes A, except that a live run is a draft: the next run (live or not) replaces it,
 * so A stays the run the tuning is compared with. */
function keepRun(doc, response, live) {
  if (!(state.runs.B && state.runs.B.live)) state.runs.A = state.runs.B;
  state.runs.B = { scenario: doc, response, live };
}

// -- live mode: a run on every change, asking only for what the plots and the table show ----------------------
let liveTimer = null, liveAbort = null;
function scheduleLive() {
  if (!$("live").checked) return;
  clearTimeout(liveTimer);
  liveTimer = setTimeout(liveRun, 250);
}

async function liveRun() {
  if (liveAbort) liveAbort.abort();  // the answer to an older change is no longer wanted
  const abort = liveAbort = new AbortController();
  const status = $("status"), t0 = performance.now();
  let doc;
  try { doc = buildScenario(); } catch { return; }  // the forms are being rebuilt
  try {
    const response = await postJSON(`/api/simulations?fields=${LIVE_FIELDS}`, doc, { signal: abort.signal });
    if (abort !== liveAbort) return;
    clearErrors();
    if (!response.t || !response.t.length) throw new ApiError(0, `the run failed: ${response.message}`, []);
    keepRun(doc, response, true);
    if (response.signals && response.signals.theta_hat) {
      try { state.runs.B.thetaNames = (await postJSON("/api/viz/estimates", doc)).names; } catch { /* numbered labels then */ }
    }
    redraw();
    state.anim = { model: doc.model, t: response.t, q: response.q, q_d: response.q_d };
    state.animStale = true;  // the 3-D view loads this run when Play is pressed
    if (state.view) { state.view.pause(); setPlayer(true); }
    status.className = response.status === "ok" ? "status ok" : "status error";
    status.textContent = response.status === "ok" ? `Live: updated in ${Math.round(performance.now() - t0)} ms.`
      : `Live run ${response.status}: ${response.message}`;
    history.replaceState(null, "", shareURL(doc));
    for (const id of ["share", "dl-csv", "dl-html"]) $(id).disabled = false;
    document.body.dataset.liveRuns = String(Number(document.body.dataset.liveRuns || 0) + 1);
  } catch (err) {
    if (err.name === "AbortError" || abort !== liveAbort) return;
    clearErrors();
    status.className = "status error";
    if (err instanceof ApiError && err.status === 422) { showApiError(err, false); status.textContent = "Live: fix the highlighted field."; }
    else status.textContent = `Live: ${err.message}`;
  }
}

// A run that answered within this many seconds is cheap: live tuning turns on by itself after it.
const LIVE_AUTO_S = 1.5;
let runAbort = null;

async function run(ev) {
  ev.preventDefault();
  clearErrors();
  if (liveAbort) liveAbort.abort();
  clearTimeout(liveTimer);
  const doc = buildScenario();
  const btn = $("run"), status = $("status"), cancel = $("cancel");
  const abort = runAbort = new AbortController();
  btn.disabled = true;
  cancel.hidden = false;
  document.body.dataset.running = "1";
  const t0 = performance.now();
  status.className = "status";
  const clock = el("span", {}, "Simulating…");
  status.replaceChildren(el("span", { class: "spinner", "aria-hidden": "true" }), clock);
  let timer = setInterval(() => { clock.textContent = `Simulating… ${((performance.now() - t0) / 1000).toFixed(0)} s`; }, 1000);
  const stopClock = () => { clearInterval(timer); timer = null; };
  try {
    const response = await postJSON(`/api/simulations?fields=${RUN_FIELDS}`, doc, { signal: abort.signal });
    stopClock();
    const simulated = (performance.now() - t0) / 1000;
    if (!response.t || !response.t.length) throw new ApiError(0, `the run failed: ${response.message}`, []);
    keepRun(doc, response, false);
    await loadPlotly();  // fetched since the page was ready: usually in already
    if (response.signals && response.signals.theta_hat) {
      try { state.runs.B.thetaNames = (await postJSON("/api/viz/estimates", doc)).names; } catch { /* numbered labels then */ }
    }
    redraw();
    mapDamping(false);
    // one column (a phone): the form is above the results, so go to the 3-D view and the plots
    if (window.matchMedia("(max-width: 980px)").matches) $("viewer").closest("section").scrollIntoView({ block: "start" });
    history.replaceState(null, "", shareURL(doc));
    for (const id of ["share", "dl-csv", "dl-html"]) $(id).disabled = false;
    const ok = response.status === "ok";
    status.className = ok ? "status" : "status error";
    status.textContent = ok ? `Simulated in ${simulated.toFixed(1)} s; loading the 3-D animation…` : `Run ${response.status}: ${response.message}`;
    await loadAnimation(doc, response);
    // cheap: it came back quickly (a hybrid run, the compiled plant around a Python law, may not: the PUMA's
    // Cartesian law takes seconds), or the compiled loop ran it all
    const cheap = response.engine === "fast" || simulated <= LIVE_AUTO_S;
    const live = ok && cheap && !state.liveOffByUser && !$("live").checked;
    if (live) $("live").checked = true;
    if (ok) {
      status.className = "status ok";
      status.textContent = `Done in ${((performance.now() - t0) / 1000).toFixed(1)} s (simulated in ${simulated.toFixed(1)} s).`
        + (live ? " Live tuning is on: change a gain and the plots follow." : "");
    }
    document.body.dataset.runs = String(Number(document.body.dataset.runs || 0) + 1);
  } catch (err) {
    status.className = "status error";
    if (err.name === "AbortError") { status.className = "status"; status.textContent = "Cancelled."; }
    else if (err instanceof ApiError && err.status === 422) { showApiError(err); status.textContent = "Fix the highlighted field."; }
    else status.textContent = `Error: ${err.message}`;
  } finally {
    if (timer) stopClock();
    btn.disabled = false;
    cancel.hidden = true;
    if (runAbort === abort) runAbort = null;
    delete document.body.dataset.running;
  }
}

// -- the quasi-static damping map -----------------------------------------------------------------
async function mapDamping(explicit) {
  const doc = buildScenario();
  await loadPlotly();
  const status = $("damping-status");
  status.className = "status";
  status.replaceChildren(el("span", { class: "spinner", "aria-hidden": "true" }), "Computing…");
  try {
    const map = await postJSON("/api/viz/damping", { model: doc.model, controller: doc.controller });
    if (!map.available) {
      window.Plotly.purge("plot-damping");
      $("plot-damping").hidden = true;
      $("damping-note").textContent = "";
      status.textContent = map.message;
      document.body.dataset.damping = "1";
      return;
    }
    $("plot-damping").hidden = false;
    const B = state.runs.B;
    const sameRun = B && JSON.stringify(B.scenario.model) === JSON.stringify(doc.model);
    drawDamping(map, sameRun ? B.response : null, map.law);
    status.textContent = "";
    document.body.dataset.damping = "1";
  } catch (err) {
    status.className = "status error";
    status.textContent = err instanceof ApiError ? err.message : `Error: ${err.message}`;
    if (!explicit) status.textContent = `No damping map: ${status.textContent}`;
  }
}

// -- start-up -------------------------------------------------------------------------------
function startViewer() {
  try { state.view = new View3D($("viewer")); } catch (e) { $("viewer").textContent = `3-D view unavailable: ${e.message}`; }
  document.body.dataset.viewerMs = String(Math.round(performance.now()));
  refreshScene();
}

/** Read the chosen URDF file through POST /api/models/urdf and make it the plant (a serial_chain). */
async function importURDF() {
  const file = $("urdf-file").files[0];
  $("err-urdf").textContent = "";
  $("urdf-status").textContent = "";
  if (!file) return;
  try {
    const arm = await postJSON("/api/models/urdf", { urdf: await file.text() });
    $("model-name").value = arm.model.name;
    state.chainN = arm.n;
    buildModelForms(arm.model.params);
    buildTrajectoryForm();
    for (const p of ["initial_state.q", "initial_state.qd", "disturbance.torque"]) setInput(p, "");
    $("urdf-status").textContent = `${arm.name}: ${arm.n} joint${arm.n === 1 ? "" : "s"} (${arm.joint_names.join(", ")}). ${arm.notes.join("; ")}.`;
    refreshScene();
  } catch (err) {
    $("err-urdf").textContent = err.message;
  }
}

async function main() {
  whoami().then(showIdentity);  // the header's sign-in state; the playground itself needs no sign-in
  const [models, controllers, trajectories, presets] = await Promise.all(
    ["/api/models", "/api/controllers", "/api/trajectories", "/api/presets"].map(getJSON));
  Object.assign(state, { models, controllers, trajectories, presets });
  $("model-name").replaceChildren(...models.map((m) => el("option", { value: m.name }, m.name)));
  $("controller-name").replaceChildren(...controllers.map((c) => el("option", { value: c.name }, c.name)));
  $("trajectory-type").replaceChildren(...trajectories.map((t) => el("option", { value: t.name }, t.name)));
  $("preset").append(...Object.entries(presets).map(([k, p]) => el("option", { value: k }, p.title || k)));

  $("model-name").addEventListener("change", () => {
    state.chainN = null;
    buildModelForms();
    buildTrajectoryForm();
    // vectors sized for the previous plant would not fit the new one
    for (const p of ["initial_state.q", "initial_state.qd", "disturbance.torque"]) setInput(p, "");
    refreshScene();
  });
  $("urdf-file").addEventListener("change", importURDF);
  $("controller-name").addEventListener("change", () => buildControllerForm());
  $("trajectory-type").addEventListener("change", () => buildTrajectoryForm());
  $("model-params").addEventListener("change", refreshScene);
  $("mismatch").addEventListener("change", () => { $("estimate-params").hidden = !$("mismatch").checked; });
  $("preset").addEventListener("change", () => {
    const p = presets[$("preset").value];
    if (p) { loadScenario(p.scenario); $("preset").dataset.loaded = $("preset").value; }
  });
  $("scenario").addEventListener("submit", run);
  $("compare").addEventListener("change", redraw);
  $("keep").addEventListener("click", keepInNotebook);
  $("play").addEventListener("click", async () => {
    const B = state.runs.B;
    if (state.animStale && B) {  // a live run: its motion is fetched now, when the 3-D view asks for it
      $("play").disabled = true;
      try { await loadAnimation(B.scenario, B.response); } catch (err) { $("status").textContent = `3-D view: ${err.message}`; }
      finally { $("play").disabled = false; }
      return;
    }
    state.view.playing ? state.view.pause() : state.view.play();
  });
  $("live").addEventListener("change", () => {
    state.liveOffByUser = !$("live").checked;  // a choice the automatic switch-on respects
    if ($("live").checked) scheduleLive();
  });
  $("cancel").addEventListener("click", () => { if (runAbort) runAbort.abort(); });
  // not for the URDF box: its answer rebuilds the forms (and a live run would clear its error under it)
  $("scenario").addEventListener("input", (ev) => { if (ev.target.id !== "urdf-file") scheduleLive(); });
  $("scenario").addEventListener("change", (ev) => { if (ev.target.id !== "live" && ev.target.id !== "urdf-file") scheduleLive(); });
  $("scrub").addEventListener("input", () => state.view.seek(Number($("scrub").value)));
  $("damping-run").addEventListener("click", () => mapDamping(true));

  $("speed").addEventListener("change", () => { state.view.speed = Number($("speed").value); });
  $("share").addEventListener("click", async () => {
    const url = shareURL(buildScenario());
    $("share").dataset.url = url;
    try { await navigator.clipboard.writeText(url); $("share-status").textContent = "Link copied."; }
    catch { $("share-status").textContent = `Link: ${url}`; }
  });
  $("dl-scenario").addEventListener("click", () => download("scenario.json", JSON.stringify(buildScenario(), null, 2) + "\n"));
  $("dl-csv").addEventListener("click", () => state.runs.B && download("run.csv", runCSV(state.runs.B.response), "text/csv"));
  $("dl-html").addEventListener("click", async () => {
    if (!state.anim) return;
    $("share-status").textContent = "Building the 3-D page…";
    const resp = await fetch("/api/viz/export", { method: "POST", headers: { "content-type": "application/json" },
      body: JSON.stringify({ ...state.anim, title: `${state.runs.B.scenario.controller.name} on ${state.runs.B.scenario.model.name}` }) });
    download("animation.html", await resp.text(), "text/html");
    $("share-status").textContent = "3-D page downloaded.";
  });

  const start = fromHash();
  const doc = start ? (start.scenario || start) : (presets.programming_exercise ? presets.programming_exercise.scenario : null);
  const presetName = start ? new URLSearchParams(location.hash.slice(1)).get("preset") : (doc ? "programming_exercise" : null);
  let loaded = false, shared = false;
  if (doc) {
    try {
      loadScenario(doc);
      loaded = true;
      shared = Boolean(start) && !presetName;
      if (presetName && presets[presetName]) $("preset").value = presetName;
    } catch (err) {
      $("form-error").textContent = `This scenario cannot be shown: ${err.message}`;
      $("form-error").hidden = false;
      if (presets.programming_exercise && doc !== presets.programming_exercise.scenario) {
        loadScenario(presets.programming_exercise.scenario);
        $("preset").value = "programming_exercise";
        loaded = true;
      }
    }
  }
  if (!loaded) { buildModelForms(); buildControllerForm(); buildTrajectoryForm(); buildFixedForms(); wireFixed(); refreshScene(); }
  requestAnimationFrame(tick);
  document.body.dataset.readyMs = String(Math.round(performance.now()));  // from navigation start
  document.body.dataset.ready = "1";
  // The 3-D viewer (meshcat's WebGL scene: a few hundred ms, software-rendered on a school laptop without a
  // GPU) is built in the next task, so that the browser paints the filled form first.
  setTimeout(startViewer, 0);
  loadPlotly().catch(() => { /* the run says so when it needs it */ });
  // a shared link opens on its run, not on empty plots (a preset link waits for Run: it is a starting point)
  if (shared) $("scenario").requestSubmit();
}

// At once, not on "load": a module runs after the page is parsed and after the deferred meshcat.js before it,
// and "load" would also wait for everything else the page fetches.
main().catch((err) => {
  const box = $("form-error");
  box.textContent = `Could not start the playground: ${err.message}`;
  box.hidden = false;
});
