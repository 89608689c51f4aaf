// Forms generated from the parameter JSON schemas of /api/models, /api/controllers, /api/trajectories.
import { el } from "./api.js";

/** Resolve $ref and drop the null branch of an Optional; returns {schema, nullable}. */
function resolve(schema, defs) {
  let s = schema || {};
  if (s.$ref) s = { ...(defs[s.$ref.split("/").pop()] || {}), ...s, $ref: undefined };
  if (s.allOf && s.allOf.length === 1) s = { ...resolve(s.allOf[0], defs).schema, ...s, allOf: undefined };
  let nullable = false;
  if (s.anyOf) {
    const alts = s.anyOf.map((a) => resolve(a, defs).schema).filter((a) => { if (a.type === "null") { nullable = true; return false; } return true; });
    s = alts.length === 1 ? { ...alts[0], ...s, anyOf: undefined } : { ...s, anyOf: alts };
  }
  return { schema: s, nullable };
}

/** What kind of input a schema gets: number, numlist, list (number or list), bool, enum, text, json. */
export function kindOf(s) {
  if (s.enum) return "enum";
  if (s.const !== undefined) return "const";
  if (s.anyOf) {
    const types = s.anyOf.map((a) => a.type);
    const numericList = (a) => a.type === "array" && a.items && ["number", "integer"].includes(a.items.type);
    if (types.every((t) => t === "number" || t === "integer") ) return "number";
    if (s.anyOf.every((a) => ["number", "integer"].includes(a.type) || numericList(a))) return "list";
    return "json";
  }
  if (s.type === "number" || s.type === "integer") return "number";
  if (s.type === "boolean") return "bool";
  if (s.type === "string") return "text";
  if (s.type === "array" && s.items && ["number", "integer"].includes(s.items.type)) return "numlist";
  return "json";
}

/** "position gain [1/s^2], > 0" -> "1/s^2" */
export function unitOf(description) {
  const m = /\[([^\]]{1,40})\]/.exec(description || "");
  return m ? m[1] : "";
}

export function formatValue(kind, v) {
  if (v === null || v === undefined) return "";
  if (kind === "json") return JSON.stringify(v);
  if (Array.isArray(v)) return v.join(", ");
  return String(v);
}

let uid = 0;

/**
 * One labelled input for a schema property. The input carries data-path (its
 * place in the scenario), data-kind and data-default (JSON) for reading back.
 */
export function fieldFor(path, name, rawSchema, defs = {}, value) {
  const { schema: s, nullable } = resolve(rawSchema, defs);
  const kind = kindOf(s);
  if (kind === "const") return null;
  const id = `f${++uid}-${path.replace(/[^a-zA-Z0-9_-]/g, "-")}`;
  const desc = s.description || rawSchema.description || "";
  const unit = unitOf(desc);
  const label = el("label", { for: id }, s.title || name, unit ? el("span", { class: "unit" }, ` [${unit}]`) : null);
  const dflt = s.default !== undefined ? s.default : rawSchema.default;
  const common = { id, "data-path": path, "data-kind": kind, "data-default": JSON.stringify(dflt === undefined ? null : dflt),
                   "aria-describedby": `${id}-help ${id}-err` };
  let input;
  const v = value !== undefined ? value : dflt;
  if (kind === "bool") {
    input = el("input", { ...common, type: "checkbox" });
    input.checked = Boolean(v);
  } else if (kind === "enum") {
    // a choice that may be left out (null: the model picks, e.g. a chain's task) gets a blank first option
    const blank = nullable ? [el("option", { value: "" }, "(default)")] : [];
    input = el("select", common, ...blank, ...s.enum.map((o) => el("option", { value: o }, o)));
    if (v !== undefined && v !== null) input.value = v;
    else if (nullable) input.value = "";
  } else if (kind === "json") {
    input = el("textarea", { ...common, rows: 2, spellcheck: "false" });
    input.value = formatValue(kind, v);
  } else {
    input = el("input", { ...common, type: "text", inputmode: kind === "text" ? "text" : "decimal", autocomplete: "off",
      placeholder: dflt === null || dflt === undefined ? (kind === "list" || kind === "numlist" ? "e.g. 1, 2, 3" : "default") : "" });
    input.value = formatValue(kind, v);
  }
  const perJoint = kind === "list" && !/one (number )?for all joints/i.test(desc);  // (some descriptions say it already)
  const help = el("span", { class: "help", id: `${id}-help` }, perJoint ? `${desc} (one number for all joints, or one per joint)` : desc);
  const err = el("span", { class: "error", id: `${id}-err`, role: "alert" });
  const wrap = el("div", { class: kind === "bool" ? "field check" : "field", "data-field": path });
  if (kind === "bool") wrap.append(input, label, help, err); else wrap.append(label, input, help, err);
  help.style.gridColumn = err.style.gridColumn = "1 / -1";
  if (isGain(path, desc) && (kind === "number" || kind === "list")) wrap.insertBefore(sliderFor(input, label.textContent, desc, v), help);
  return wrap;
}

/** A controller gain (Kp, Kv, k_CL, an adaptation rate ...): it gets a slider beside its number field. */
function isGain(path, desc) {
  return path.startsWith("controller.params.") && /\bgain|stiffness|k_CL|adaptation/i.test(desc);
}

/** The reference size of a gain for its slider: the value shown, else the default its description names. */
function gainScale(value, desc) {
  const x = Array.isArray(value) ? value[0] : value;
  if (Number.isFinite(x) && x > 0) return x;
  const m = /default (?:is )?([0-9.]+(?:e[-+]?[0-9]+)?)/i.exec(desc || "");
  return m && Number(m[1]) > 0 ? Number(m[1]) : 1;
}

/**
 * A range input mirroring a one-number field, from 0 to 4x the gain's scale: dragging it writes the number
 * into the field (an "input" event, so live tuning re-runs); typing in the field moves it. A field holding
 * one number per joint has its slider disabled (a slider sets all joints at once, by typing one number).
 */
export function sliderFor(input, name, desc, value) {
  const top = 4 * gainScale(value, desc);
  const slider = el("input", { type: "range", class: "gain-slider", min: "0", max: String(top), step: String(top / 400),
                                "aria-label": `${name} slider`, "data-slider-for": input.id });
  const sync = () => {
    const v = readInput(input);
    const one = typeof v === "number" && Number.isFinite(v);
    slider.disabled = !one && input.value.trim() !== "";
    if (one) {
      if (v > Number(slider.max)) { slider.max = String(2 * v); slider.step = String(2 * v / 400); }
      slider.value = String(v);
    } else if (input.value.trim() === "") slider.value = String(gainScale(null, desc));
  };
  slider.addEventListener("input", () => {
    const x = Number(slider.value);
    input.value = String(Number(x.toPrecision(4)));
    input.dispatchEvent(new Event("input", { bubbles: true }));
  });
  slider.addEventListener("change", () => input.dispatchEvent(new Event("change", { bubbles: true })));
  input.addEventListener("input", sync);
  input.addEventListener("change", sync);
  sync();
  return slider;
}

/** Fields for every property of an object schema, under path prefix. */
export function fieldsFor(prefix, schema, values = {}, skip = []) {
  const defs = schema.$defs || {};
  const out = [];
  for (const [name, prop] of Object.entries(schema.properties || {})) {
    if (skip.includes(name)) continue;
    const f = fieldFor(prefix ? `${prefix}.${name}` : name, name, prop, defs, values[name]);
    if (f) out.push(f);
  }
  return out;
}

/** Parse one input back into JSON; returns undefined for "leave it to the default". */
export function readInput(input) {
  const kind = input.dataset.kind;
  if (kind === "bool") return input.checked;
  const raw = input.value.trim();
  if (raw === "") return undefined;
  if (kind === "number") { const x = Number(raw); return Number.isFinite(x) ? x : raw; }
  if (kind === "list" || kind === "numlist") {
    const parts = raw.replace(/^\[|\]$/g, "").split(/[\s,;]+/).filter(Boolean);
    const nums = parts.map(Number);
    if (nums.some((x) => !Number.isFinite(x))) return raw; // let the server name the field
    return kind === "list" && nums.length === 1 ? nums[0] : nums;
  }
  if (kind === "json") { try { return JSON.parse(raw); } catch { return raw; } }
  return raw;
}

/** Set a nested value: setPath(obj, "a.b.c", 1). */
export function setPath(obj, path, value) {
  const keys = path.split(".");
  let o = obj;
  for (const k of keys.slice(0, -1)) o = o[k] = o[k] && typeof o[k] === "object" ? o[k] : {};
  o[keys[keys.length - 1]] = value;
}

export function getPath(obj, path) {
  return path.split(".").reduce((o, k) => (o && typeof o === "object" ? o[k] : undefined), obj);
}

/** Values of the inputs under root, keyed by path relative to prefix; only those differing from the default. */
export function readFields(root, prefix = "") {
  const out = {};
  for (const input of root.querySelectorAll("[data-path][data-kind]")) {
    const v = readInput(input);
    if (v === undefined) continue;
    const dflt = JSON.parse(input.dataset.default || "null");
    const same = JSON.stringify(v) === JSON.stringify(dflt) || (Array.isArray(dflt) && dflt.length && dflt.every((x) => x === v));
    if (input.dataset.always !== "1" && same) continue;
    const path = prefix && input.dataset.path.startsWith(prefix + ".") ? input.dataset.path.slice(prefix.length + 1) : input.dataset.path;
    setPath(out, path, v);
  }
  return out;
}
