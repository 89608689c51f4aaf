// Plots of a run with plotly (served from the installed plotly package at /vendor/plotly.js).

const COLORS = ["#2f5f98", "#d2691e", "#2a8a5a", "#8e44ad", "#b03a48", "#5d6d7e"];
const CONFIG = { responsive: true, displaylogo: false, modeBarButtonsToRemove: ["lasso2d", "select2d"] };

// plotly (4.8 MB) is loaded on demand, after the page is usable: a page never waits for it to show its form
let plotlyPromise = null;
/** Load plotly once (a script tag for /vendor/plotly.js); resolves to window.Plotly. */
export function loadPlotly() {
  if (window.Plotly) return Promise.resolve(window.Plotly);
  if (!plotlyPromise) {
    plotlyPromise = new Promise((resolve, reject) => {
      const s = document.createElement("script");
      s.src = "/vendor/plotly.js";
      s.onload = () => resolve(window.Plotly);
      s.onerror = () => { plotlyPromise = null; reject(new Error("could not load the plotting library")); };
      document.head.append(s);
    });
  }
  return plotlyPromise;
}

/** Columns of a row-major series: [[a0, b0], [a1, b1]] -> [[a0, a1], [b0, b1]]. */
export function columns(rows) {
  if (!rows || !rows.length) return [];
  const n = Array.isArray(rows[0]) ? rows[0].length : 1;
  const out = Array.from({ length: n }, () => []);
  for (const r of rows) for (let j = 0; j < n; j++) out[j].push(Array.isArray(r) ? r[j] : r);
  return out;
}

function layout(ytitle, extra = {}) {
  // t: 30 leaves plotly's toolbar (shown on hover, top right) a band of its own above the plot, off the curves and
  // the colour bar; the legend goes below the x-axis title (yanchor top at -0.3 of the plot area) so the two never overlap
  return { margin: { l: 56, r: 12, t: 30, b: 44 }, xaxis: { title: { text: "t [s]", standoff: 4 }, zeroline: false },
           yaxis: { title: { text: ytitle }, zeroline: true }, legend: { orientation: "h", y: -0.3, yanchor: "top", font: { size: 11 } },
           font: { family: "system-ui, sans-serif", size: 12, color: "#1d2430" }, paper_bgcolor: "#fff", plot_bgcolor: "#fbfcfd",
           ...extra };
}

function lines(t, rows, names, style = {}, prefix = "") {
  return columns(rows).map((y, j) => ({ x: t, y, type: "scatter", mode: "lines", name: `${prefix}${names[j] || `#${j + 1}`}`,
    line: { color: COLORS[j % COLORS.length], width: 2, ...style } }));
}

// Line styles of the runs compared with the latest one (the previous run, runs kept in the notebook).
const REF_DASHES = ["dot", "dashdot", "longdash", "longdashdot", "5px,2px,1px,2px", "1px,3px"];

/**
 * Draw every plot for run B (latest) and, thinner and dotted or dashed, the runs in ``refs``
 * (``[{response, thetaNames, tag}]``: the previous run "A", runs kept in the notebook "#3", ...).
 * The caller passes only runs of a plant with B's joint count.
 */
export function drawRuns(B, refs = []) {
  const P = window.Plotly;
  refs = (refs || []).filter(Boolean);
  const info = B.response.model || { coordinate_names: [], angular: true };
  const names = info.coordinate_names;
  const unit = info.angular ? "rad" : "m";
  const tunit = info.angular ? "N m" : "N";
  const t = B.response.t;
  const tagB = refs.length ? "B " : "";
  const refStyle = (i) => ({ width: 1.3, dash: REF_DASHES[i % REF_DASHES.length] });
  const withRefs = (fn) => refs.flatMap((ref, i) => fn(ref.response, `${ref.tag} `, refStyle(i), ref));

  // errors against the ideal response of eq. 10.17 (only runs of the servo-gain laws have one)
  let err = lines(t, B.response.error, names, {}, `${tagB}e `);
  if (B.response.ideal_error) err = err.concat(lines(t, B.response.ideal_error.error, names, { dash: "dash", width: 1.5 }, "ideal "));
  const errTitle = document.getElementById("h-err");
  if (errTitle) errTitle.textContent = B.response.ideal_error ? "Joint errors and the ideal response of eq. 10.17 (dashed)" : "Joint errors";
  err = err.concat(withRefs((r, p, st) => lines(r.t, r.error, names, st, `${p}e `)));
  P.react("plot-error", err, layout(`error [${unit}]`), CONFIG);

  let track = lines(t, B.response.q_d, names, { dash: "dash", width: 1.5 }, "desired ")
    .concat(lines(t, B.response.q, names, {}, `${tagB}actual `));
  track = track.concat(withRefs((r, p, st) => lines(r.t, r.q, names, st, `${p}actual `)));
  P.react("plot-track", track, layout(`q [${unit}]`), CONFIG);

  const tau = lines(t, B.response.tau, names, {}, `${tagB}tau `).concat(withRefs((r, p, st) => lines(r.t, r.tau, names, st, `${p}tau `)));
  P.react("plot-tau", tau, layout(`torque [${tunit}]`), CONFIG);

  const sig = [];
  for (const [key, rows] of Object.entries(B.response.signals || {})) {
    columns(rows).forEach((y, j) => sig.push({ x: t, y, type: "scatter", mode: "lines", name: `${key}[${j + 1}]`,
      line: { width: 1.6, color: COLORS[(sig.length) % COLORS.length] } }));
  }
  P.react("plot-signals", sig, layout("signal", sig.length ? {} : {
    annotations: [{ text: "this law reports no extra signals", showarrow: false, xref: "paper", yref: "paper", x: 0.5, y: 0.5 }] }), CONFIG);

  const box = document.getElementById("lyap-box");
  if (B.response.lyapunov) {
    box.hidden = false;
    document.getElementById("h-lyap").textContent = B.response.lyapunov.potential
      ? "Lyapunov function v(t) (eq. 10.47 plus the potential energy, log scale)"
      : "Lyapunov function v(t) (eq. 10.47, log scale)";
    const pos = (v) => v.map((x) => (x !== null && x > 0 ? x : null));
    const lv = [{ x: t, y: pos(B.response.lyapunov.v), type: "scatter", mode: "lines", name: `${tagB}v(t)`, line: { color: COLORS[0], width: 2 } }];
    lv.push(...withRefs((r, p, st) => (r.lyapunov ? [{ x: r.t, y: pos(r.lyapunov.v), type: "scatter", mode: "lines", name: `${p}v(t)`,
      line: { color: COLORS[1], ...st } }] : [])));
    P.react("plot-lyap", lv, layout("v [J]", { yaxis: { type: "log", exponentformat: "power", title: { text: "v [J]" } } }), CONFIG);
  } else {
    box.hidden = true;
  }

  // adaptive laws (Section 10.9) record their estimate theta-hat at every tick
  const abox = document.getElementById("adapt-box");
  const th = B.response.signals && B.response.signals.theta_hat;
  if (abox && th && th.length) {
    abox.hidden = false;
    const names = (B.thetaNames && B.thetaNames.length ? B.thetaNames : []);
    const tr = columns(th).map((y, j) => ({ x: t, y, type: "scatter", mode: "lines", name: `${tagB}${names[j] || `theta_hat[${j + 1}]`}`,
      line: { color: COLORS[j % COLORS.length], width: 2 } }));
    tr.push(...withRefs((r, p, st, ref) => {
      const thR = r.signals && r.signals.theta_hat;
      return thR ? columns(thR).map((y, j) => ({ x: r.t, y, type: "scatter", mode: "lines",
        name: `${p}${(ref.thetaNames || [])[j] || `theta_hat[${j + 1}]`}`, line: { color: COLORS[j % COLORS.length], ...st } })) : [];
    }));
    P.react("plot-adapt", tr, layout("estimate"), CONFIG);
  } else if (abox) {
    abox.hidden = true;
  }
  drawPhase(B, refs, names, unit);
  lastCursor = null;
}

/** d/dt of each column of a row-major series at the times t (central differences, one-sided at the ends). */
export function derivative(t, rows) {
  return columns(rows).map((y) => y.map((_, i) => {
    const a = Math.max(0, i - 1), b = Math.min(y.length - 1, i + 1);
    return b > a && y[a] !== null && y[b] !== null ? (y[b] - y[a]) / (t[b] - t[a]) : null;
  }));
}

/**
 * The phase portrait: e against e_dot per joint (the state plane of a one-joint plant), the ideal response of
 * eq. 10.17 dashed, and for the regulators with a known Lyapunov function (PD + gravity, the laws of Exercises
 * 10.11, 10.12 and 10.15) on one joint the level sets of v beneath: each trajectory crosses them inwards, which
 * is Section 10.6's argument (v never increases, eq. 10.48).
 */
export function drawPhase(B, refs, names, unit) {
  refs = (refs || []).filter(Boolean);
  const P = window.Plotly;
  const gd = document.getElementById("plot-phase");
  if (!gd) return;
  const r = B.response, traces = [];
  const plane = r.lyapunov && r.lyapunov.plane;
  if (plane) traces.push({ type: "contour", x: plane.e, y: plane.e_dot, z: plane.v, name: "level sets of v", showscale: false,
    ncontours: 14, contours: { coloring: "lines", showlabels: false }, line: { width: 1 },
    colorscale: [[0, "#c9d3df"], [1, "#7a8797"]], hoverinfo: "skip", showlegend: true });
  const phase = (resp, style, prefix) => {
    const e = columns(resp.error), ed = derivative(resp.t, resp.error);
    return e.map((x, j) => ({ x, y: ed[j], type: "scatter", mode: "lines", name: `${prefix}${names[j] || `#${j + 1}`}`,
      line: { color: COLORS[j % COLORS.length], width: 2, ...style } }));
  };
  traces.push(...phase(r, {}, refs.length ? "B " : ""));
  if (r.ideal_error) traces.push(...phase({ t: r.t, error: r.ideal_error.error }, { dash: "dash", width: 1.5 }, "ideal "));
  refs.forEach((ref, i) => traces.push(...phase(ref.response, { width: 1.3, dash: REF_DASHES[i % REF_DASHES.length] }, `${ref.tag} `)));
  const lay = layout(`e_dot [${unit}/s]`, { xaxis: { title: { text: `e [${unit}]`, standoff: 4 }, zeroline: true } });
  P.react(gd, traces, lay, CONFIG);
  const note = document.getElementById("phase-note");
  const vText = r.lyapunov && r.lyapunov.potential
    ? "v = 1/2 M e_dot^2 + 1/2 kp e^2 + P(q) - P(q*) (the potential energy added: the law has no gravity model, so v is least, 0, where the arm rests, short of e = 0)"
    : "v = 1/2 M e_dot^2 + 1/2 kp e^2 (eq. 10.47)";
  if (note) note.textContent = plane ? `Grey: level sets of ${vText}; the run crosses them inwards.`
    : (r.lyapunov ? "Level sets of v are drawn for one-joint plants: with several joints v depends on every joint's " +
      "state, and a run's projection onto one joint's plane need not cross a slice of them inwards; the plot of v(t) " +
      "shows the decrease." : "");
}

/** The plots that share the time axis (the linked cursor is drawn on each). */
export const TIME_PLOTS = ["plot-error", "plot-track", "plot-tau", "plot-signals", "plot-lyap", "plot-adapt"];
let lastCursor = null;

/** Move the time cursor (a vertical line at t [s]) on every visible time plot. */
export function setCursor(t) {
  if (!window.Plotly || lastCursor !== null && Math.abs(t - lastCursor) < 1e-9) return;
  lastCursor = t;
  const shape = { type: "line", xref: "x", yref: "paper", x0: t, x1: t, y0: 0, y1: 1, line: { color: "#f0a23a", width: 2 } };
  for (const id of TIME_PLOTS) {
    const gd = document.getElementById(id);
    if (!gd || !gd.data || gd.closest("[hidden]")) continue;
    window.Plotly.relayout(gd, { shapes: [shape] });
  }
}

/**
 * The quasi-static damping map (from POST /api/viz/damping): smallest damping ratio of the poles
 * of eq. 10.19 at each configuration, with the run's path in those joints drawn over it.
 */
export function drawDamping(map, run, law) {
  const P = window.Plotly;
  const x = map.x.values;
  const unit = map.x.unit;
  const cs = [[0, "#b3261e"], [0.5, "#f0a23a"], [0.8, "#f6e27a"], [1, "#2a8a5a"]];
  const traces = [];
  const title = `smallest damping ratio (${law === "fixed" ? "gains act on the arm directly, eq. 10.19" : "unit-mass gains behind M(q), eq. 10.18"})`;
  let lay;
  if (map.y) {
    traces.push({ type: "heatmap", x, y: map.y.values, z: map.z, zmin: 0, zmax: 1, colorscale: cs,
      colorbar: { title: { text: "zeta" }, thickness: 12 }, hovertemplate: `${map.x.name} %{x:.2f}<br>${map.y.name} %{y:.2f}<br>zeta %{z:.3f}<extra></extra>` });
    lay = layout(`${map.y.name} [${unit}]`, { xaxis: { title: { text: `${map.x.name} [${unit}]`, standoff: 4 } } });
    if (run) {
      const cols = columns(run.q);
      const wrap = (v) => v.map((a) => (unit === "rad" ? Math.atan2(Math.sin(a), Math.cos(a)) : a));
      traces.push({ type: "scatter", mode: "lines", x: wrap(cols[map.x.joint]), y: wrap(cols[map.y.joint]), name: "this run's path",
        line: { color: "#1d2430", width: 2 } });
    }
  } else {
    traces.push({ type: "scatter", mode: "lines", x, y: map.z[0], name: "smallest zeta", line: { color: COLORS[0], width: 2 } });
    lay = layout("zeta", { xaxis: { title: { text: `${map.x.name} [${unit}]`, standoff: 4 } }, yaxis: { title: { text: "zeta" }, range: [0, 1.05] } });
  }
  lay.legend = { orientation: "h", y: -0.3, yanchor: "top", font: { size: 11 } };
  P.react("plot-damping", traces, lay, CONFIG);
  const note = document.getElementById("damping-note");
  if (note) note.textContent = `${title}; over this grid zeta is ${map.zeta_range[0].toFixed(3)} to ${map.zeta_range[1].toFixed(3)}, natural frequencies ${map.wn_range[0].toFixed(3)} to ${map.wn_range[1].toFixed(3)} rad/s.`;
}

/** The run's series as CSV: t, then q, qd, q_d, error, tau per joint, then the controller signals. */
export function runCSV(r) {
  const names = (r.model && r.model.coordinate_names) || [];
  // a live run (?fields=) has no qd: its columns are left out
  const groups = [["q", r.q], ["qd", r.qd], ["q_d", r.q_d], ["error", r.error], ["tau", r.tau],
                  ...Object.entries(r.signals || {})].filter(([, rows]) => rows);
  const cols = [["t", r.t]];
  for (const [key, rows] of groups) columns(rows).forEach((c, j) => cols.push([`${key}_${names[j] || j + 1}`, c]));
  if (r.ideal_error) columns(r.ideal_error.error).forEach((c, j) => cols.push([`ideal_error_${names[j] || j + 1}`, c]));
  if (r.lyapunov) cols.push(["lyapunov_v", r.lyapunov.v], ["lyapunov_vdot", r.lyapunov.vdot]);
  const lines = [cols.map((c) => c[0]).join(",")];
  for (let i = 0; i < r.t.length; i++) lines.push(cols.map((c) => (c[1][i] === null || c[1][i] === undefined ? "" : c[1][i])).join(","));
  return lines.join("\n") + "\n";
}
