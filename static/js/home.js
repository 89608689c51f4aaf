// Home page: the chapter map (GET /api/chapter) with each exercise's status for the signed-in student (GET /api/exercises).
import { el, getJSON, showIdentity, whoami } from "./api.js";

const LABEL = { not_tried: "not tried", passed: "full marks", failed: "0 points", partial: "attempted" };

/** The status of one exercise for the signed-in student, from GET /api/exercises (null: not tried). */
export function exerciseStatus(item) {
  const st = item.status;
  if (!st || typeof st !== "object" || !st.attempts) return { key: "not_tried", text: "not tried" };
  const max = item.max_score;
  const best = Number(st.best_score);
  const key = max && best >= max - 1e-9 ? "passed" : best > 0 ? "partial" : "failed";
  const score = max ? `${+best.toFixed(2)} / ${+Number(max).toFixed(2)}` : `${+best.toFixed(2)}`;
  return { key, text: `${score} · ${st.attempts} attempt${st.attempts === 1 ? "" : "s"}` };
}

function label(ex) {
  if (ex.kind === "example") return `Example ${ex.number}: ${ex.title}`;
  return `${/^\d/.test(ex.number) ? "Exercise " : ""}${ex.number}: ${ex.title}`;
}

function exerciseItem(ex) {
  const st = exerciseStatus(ex);
  const link = el("a", { href: `/exercises/${encodeURIComponent(ex.id)}` }, label(ex));
  return el("li", { "data-exercise": ex.id }, link,
    el("span", { class: `badge ${st.key}`, title: `status: ${LABEL[st.key]}` }, st.text));
}

function sectionCard(s, items) {
  const card = el("section", { class: "section", "aria-labelledby": `sec-${s.number}`, "data-section": s.number },
    el("h2", { id: `sec-${s.number}` }, el("span", { class: "num" }, s.number), s.title),
    el("p", {}, s.summary));
  const examples = items.filter((x) => x.kind === "example");
  const exercises = items.filter((x) => x.kind !== "example");
  if (examples.length) {
    card.append(el("h3", {}, "Examples"), el("ul", {}, ...examples.map((x) => el("li", { "data-example": x.id },
      el("a", { href: `/exercises/${encodeURIComponent(x.id)}` }, label(x)), el("span", { class: "badge" }, "guided demo")))));
  } else if (s.examples.length) {
    card.append(el("h3", {}, "Examples"), el("ul", {}, ...s.examples.map((x) => el("li", {},
      x.preset ? el("a", { href: `/playground#preset=${encodeURIComponent(x.preset)}` }, `Example ${x.number}: ${x.title}`)
               : el("span", {}, `Example ${x.number}: ${x.title}`),
      el("span", { class: "badge" }, "example")))));
  }
  if (exercises.length) card.append(el("h3", {}, "Exercises"), el("ul", {}, ...exercises.map(exerciseItem)));
  if (s.playground && s.playground.length) {
    card.append(el("h3", {}, "Try in the playground"), el("ul", {}, ...s.playground.map((x) => el("li", { "data-preset": x.preset },
      el("a", { href: `/playground#preset=${encodeURIComponent(x.preset)}` }, x.title), el("span", { class: "badge" }, "ready run")))));
  }
  return card;
}

async function main() {
  const box = document.getElementById("sections");
  try {
    const [sections, catalogue, me] = await Promise.all([getJSON("/api/chapter"),
      getJSON("/api/exercises").catch(() => null), whoami()]);
    showIdentity(me);
    // items by section: the exercises API (with the student's status) when it answers, else the chapter map's list
    const bySection = new Map();
    if (catalogue && Array.isArray(catalogue.sections)) {
      for (const sec of catalogue.sections) for (const it of sec.items || []) {
        const key = sec.number || it.section || "";
        if (!bySection.has(key)) bySection.set(key, []);
        bySection.get(key).push(it);
      }
    } else {
      for (const s of sections) bySection.set(s.number, s.exercises.map((x) => ({ ...x, status: null })));
    }
    const known = new Set(sections.map((s) => s.number));
    const cards = sections.filter((s) => s.number).map((s) => sectionCard(s, bySection.get(s.number) || []));
    const other = [...bySection].filter(([k]) => !known.has(k) || !k).flatMap(([, v]) => v);
    if (other.length) cards.push(sectionCard({ number: "", title: "Other exercises", summary: "", examples: [] }, other));
    box.replaceChildren(...cards);
    const note = document.getElementById("status-note");
    if (note) note.textContent = me.role === "student" ? `Scores shown are your best submissions, ${me.name || me.student_id}.`
      : me.role === "anonymous" ? "Sign in to see your scores and to submit." : "";
    document.body.dataset.readyMs = String(Math.round(performance.now())); // from navigation start
    document.body.dataset.ready = "1";
  } catch (err) {
    box.replaceChildren(el("p", { class: "errorbox", role: "alert" }, `Could not load the chapter: ${err.message}`));
  }
}
main();
