// A grading report as HTML: the score, one card per check (points, message, plot), hidden checks
// counted but not revealed. Shared by the exercise page and the instructor pages.
import { el } from "./api.js";
import { loadPlotly } from "./plots.js";

export { loadPlotly };

const COLORS = ["#2f5f98", "#d2691e", "#2a8a5a", "#8e44ad", "#b03a48", "#5d6d7e"];

const num = (x) => (x === null || x === undefined ? "–" : String(Math.round(Number(x) * 100) / 100));

/** The line of the student's file a message names ('line N'), when the check has no error_line. */
function lineOf(check) {
  if (Number.isInteger(check.error_line) && check.error_line > 0) return check.error_line;
  return null;
}

/** Plot data {t, series: {label: [...]}, title?, x_label?, y_label?} -> plotly traces + layout.
 *
 * One colour per joint ("... (joint N)"), one line style per kind of curve: the student's response
 * solid, the first other kind (expected response, reference law) dashed, a further one dotted. The
 * figure grows with the legend, so a legend of many entries never covers the curves. */
export function plotFigure(plot) {
  if (plot.kind === "plane") return planeFigure(plot);
  const kinds = [];
  let k = 0;
  const traces = Object.entries(plot.series || {}).map(([name, y]) => {
    const m = /^(.*?)\s*\(joint (\d+)\)$/.exec(name);
    const kind = m ? m[1] : name;
    const mine = /^(your|you|student|actual|response)/i.test(kind);
    if (!mine && !kinds.includes(kind)) kinds.push(kind);
    const color = COLORS[(m ? Number(m[2]) - 1 : k++) % COLORS.length];
    const dash = mine ? "solid" : ["dash", "dot", "dashdot"][kinds.indexOf(kind) % 3];
    return { x: plot.t, y, name, type: "scatter", mode: "lines", line: { color, width: mine ? 2.2 : 1.6, dash } };
  });
  // legend rows: plotly lays a horizontal legend out in columns as wide as its widest entry
  // (its sample line plus ~6.2 px a character) across ~560 px
  const widest = Math.max(0, ...traces.map((tr) => 44 + 6.2 * tr.name.length));
  const rows = traces.length ? Math.ceil(traces.length / Math.max(1, Math.floor(560 / widest))) : 0;
  const layout = { margin: { l: 56, r: 10, t: 30, b: 52 + 20 * rows }, height: 252 + 20 * rows,
    xaxis: { title: { text: plot.x_label || "t [s]", standoff: 4 }, zeroline: false },
    yaxis: { title: { text: plot.y_label || "" } },
    legend: { orientation: "h", y: -0.26, yanchor: "top", font: { size: 11 } },
    font: { family: "system-ui, sans-serif", size: 12, color: "#1d2430" }, paper_bgcolor: "#fff", plot_bgcolor: "#fbfcfd" };
  return { traces, layout };
}

/** A state plane of the Lyapunov checks {kind: "plane", x, y, z (rows: y), rising: {x, y}, equilibrium}: the level
 * sets of the student's v, the states where it rises along the true closed loop as red crosses. */
function planeFigure(plot) {
  const traces = [{ type: "contour", x: plot.x, y: plot.y, z: plot.z, name: "level sets of your v", ncontours: 16,
    contours: { coloring: "lines", showlabels: true, labelfont: { size: 9, color: "#5b6675" } }, line: { width: 1.2 },
    colorscale: [[0, "#9fb3c8"], [1, "#2f4b6e"]], showscale: false, hoverinfo: "x+y+z", showlegend: true }];
  const rising = plot.rising || { x: [] };
  if (rising.x.length) {
    traces.push({ type: "scatter", mode: "markers", x: rising.x, y: rising.y, name: "v rises here (v̇ > 0)",
      marker: { symbol: "x", size: 7, color: "#c0392b" } });
  }
  if (plot.equilibrium) {
    traces.push({ type: "scatter", mode: "markers", x: [plot.equilibrium[0]], y: [plot.equilibrium[1]], name: "equilibrium",
      marker: { symbol: "circle", size: 8, color: "#1d2430" } });
  }
  const layout = { margin: { l: 62, r: 10, t: 16, b: 76 }, height: 340,
    xaxis: { title: { text: plot.x_label || "", standoff: 4 }, zeroline: false },
    yaxis: { title: { text: plot.y_label || "" }, zeroline: false },
    legend: { orientation: "h", y: -0.2, yanchor: "top", font: { size: 11 } },
    font: { family: "system-ui, sans-serif", size: 12, color: "#1d2430" }, paper_bgcolor: "#fff", plot_bgcolor: "#fbfcfd" };
  return { traces, layout };
}

/**
 * @param report  a report dict (Report.to_dict(), student view or full)
 * @param opts    {mode: "run"|"submit"|"view"|"instructor", meta?: submission, hidden?: {count, points},
 *                 onLine?: (n) => void}  onLine: show line n in the editor
 * @returns {{node: HTMLElement, drawPlots: () => Promise<void>}}
 */
export function reportView(report, opts = {}) {
  const checks = report.checks || [];
  const full = opts.mode === "instructor";
  const visible = full ? checks : checks.filter((c) => c.visibility !== "hidden");
  const hidden = full ? [] : checks.filter((c) => c.visibility === "hidden");
  const plots = [];
  const node = el("div", { class: "report", "data-score": report.score, "data-max": report.max_score });

  const meta = opts.meta;
  const total = el("p", { class: "score" }, el("strong", {}, `Score ${num(report.score)} / ${num(report.max_score)}`));
  if (opts.mode === "run") total.append(el("span", { class: "muted" }, " (visible checks only; not recorded)"));
  if (meta && meta.late) total.append(el("span", { class: "badge failed" }, `late: penalty ${num(meta.penalty)}`));
  if (meta && meta.score !== undefined && meta.score !== report.score) total.append(el("span", { class: "muted" }, ` – counted score ${num(meta.score)}`));
  if (report.execution_time) total.append(el("span", { class: "muted" }, ` · ${Number(report.execution_time).toFixed(1)} s`));
  node.append(total);
  if (report.load_error) {
    node.append(el("div", { class: "errorbox", role: "alert" }, el("strong", {}, "Why every check failed: "),
      el("pre", { class: "msg" }, report.load_error)));
  }

  const list = el("ol", { class: "checks" });
  visible.forEach((c, i) => {
    const status = c.passed ? "passed" : c.points > 0 ? "partial" : "failed";
    const item = el("li", { class: `check ${status}`, "data-check": c.name },
      el("div", { class: "check-head" },
        el("span", { class: `badge ${status}` }, c.passed ? "passed" : c.points > 0 ? "partly" : "failed"),
        el("strong", { class: "check-name" }, c.name),
        c.visibility !== "visible" ? el("span", { class: "badge" }, c.visibility) : null,
        el("span", { class: "check-points" }, `${num(c.points)} / ${num(c.max_points)} pts`)));
    if (c.message) item.append(el("pre", { class: "msg" }, c.message));
    const line = lineOf(c);
    if (line) {
      item.append(el("p", { class: "err-note" }, `The error is on line ${line} of your code. `,
        opts.onLine ? el("button", { type: "button", class: "small", onclick: () => opts.onLine(line) }, `Show line ${line}`) : null));
    }
    if (c.plot && (c.plot.kind === "plane" ? c.plot.z : c.plot.series && Object.keys(c.plot.series).length)) {
      const id = `plot-${Math.random().toString(36).slice(2)}-${i}`;
      const title = c.plot.title || `${c.name}: your response and the expected one`;
      item.append(el("figure", { class: "check-plot" }, el("div", { id, class: "gd", role: "img", "aria-label": `plot: ${title}` }),
        el("figcaption", { class: "muted small" }, title)));
      plots.push([id, c.plot]);
    }
    list.append(item);
  });
  node.append(list);

  if (hidden.length) {
    const got = hidden.reduce((s, c) => s + Number(c.points || 0), 0);
    const max = hidden.reduce((s, c) => s + Number(c.max_points || 0), 0);
    const passed = hidden.filter((c) => c.passed).length;
    node.append(el("p", { class: "hidden-summary", "data-hidden": hidden.length },
      `Hidden checks: ${passed} of ${hidden.length} passed, ${num(got)} / ${num(max)} points (their details are not shown).`));
  } else if (opts.mode === "run" && opts.hidden && opts.hidden.count) {
    node.append(el("p", { class: "hidden-summary muted" },
      `${opts.hidden.count} hidden check${opts.hidden.count === 1 ? "" : "s"} (${num(opts.hidden.points)} points) run only when you submit.`));
  }

  async function drawPlots() {
    if (!plots.length) return;
    let P;
    try { P = await loadPlotly(); } catch (e) {
      for (const [id] of plots) { const d = document.getElementById(id); if (d) d.textContent = e.message; }
      return;
    }
    for (const [id, plot] of plots) {
      const div = document.getElementById(id);
      if (!div) continue;
      const { traces, layout } = plotFigure(plot);
      div.style.height = `${layout.height}px`;
      await P.newPlot(div, traces, layout, { responsive: true, displaylogo: false, modeBarButtonsToRemove: ["lasso2d", "select2d"] });
    }
  }
  return { node, drawPlots };
}
