// A small, accessible code editor: a <textarea> (the real, editable text) over a highlighted <pre>
// (what the eye sees), with a line-number gutter, Tab / Shift+Tab indentation and a marked error line.
// No library: the text stays in a native textarea, so the browser's undo, selection, screen readers,
// copy and paste all keep working.

const KEYWORDS = new Set(("False None True and as assert async await break class continue def del elif else except finally " +
  "for from global if import in is lambda nonlocal not or pass raise return try while with yield match case").split(" "));
const BUILTINS = new Set(("abs all any bool dict enumerate float int len list max min print range round sum tuple zip " +
  "isinstance ValueError TypeError NotImplementedError Exception self math np numpy").split(" "));

// One regular expression, one alternative per token class (order matters: strings and comments first).
const TOKEN = /("""[\s\S]*?(?:"""|$)|'''[\s\S]*?(?:'''|$)|"(?:[^"\\\n]|\\.)*"?|'(?:[^'\\\n]|\\.)*'?)|(#[^\n]*)|(\b\d[\d_]*(?:\.\d*)?(?:[eE][+-]?\d+)?j?\b|\.\d+(?:[eE][+-]?\d+)?)|(@[\w.]+)|([A-Za-z_]\w*)/g;

const esc = (s) => s.replace(/&/g, "&amp;").replace(/</g, "&lt;").replace(/>/g, "&gt;");

/** Python source -> HTML with <span class="tok-..."> around keywords, strings, comments, numbers, names. */
export function highlightPython(src) {
  let out = "", last = 0, prev = "";
  for (const m of src.matchAll(TOKEN)) {
    out += esc(src.slice(last, m.index));
    const [text, str, comment, num, deco, name] = m;
    let cls = null;
    if (str) cls = "str";
    else if (comment) cls = "com";
    else if (num) cls = "num";
    else if (deco) cls = "dec";
    else if (name) cls = KEYWORDS.has(name) ? "kw" : prev === "def" || prev === "class" ? "fn" : BUILTINS.has(name) ? "bi" : null;
    out += cls ? `<span class="tok-${cls}">${esc(text)}</span>` : esc(text);
    if (name) prev = name;
    last = m.index + text.length;
  }
  return out + esc(src.slice(last));
}

const INDENT = "    ";

export class CodeEditor {
  /**
   * @param {HTMLElement} host  an empty element; the editor fills it
   * @param {{label: string, value?: string, onChange?: (text: string) => void, rows?: number}} opts
   */
  constructor(host, opts) {
    this.onChange = opts.onChange || (() => {});
    this.errorLine = null;
    host.classList.add("editor");
    this.gutter = document.createElement("div");
    this.gutter.className = "gutter";
    this.gutter.setAttribute("aria-hidden", "true");
    const area = document.createElement("div");
    area.className = "code-area";
    this.pre = document.createElement("pre");
    this.pre.className = "hl";
    this.pre.setAttribute("aria-hidden", "true");
    this.code = document.createElement("code");
    this.pre.append(this.code);
    this.ta = document.createElement("textarea");
    Object.assign(this.ta, { spellcheck: false, wrap: "off", id: opts.id || "code" });
    this.ta.setAttribute("autocapitalize", "off");
    this.ta.setAttribute("autocomplete", "off");
    this.ta.setAttribute("aria-label", opts.label);
    if (opts.describedBy) this.ta.setAttribute("aria-describedby", opts.describedBy);
    // the error line's band: positioned in sync(), behind the transparent textarea
    this.band = document.createElement("div");
    this.band.className = "err-band";
    this.band.hidden = true;
    area.append(this.band, this.pre, this.ta);
    host.replaceChildren(this.gutter, area);
    if (opts.rows) host.style.setProperty("--rows", String(opts.rows));
    // Tab indents; Escape then Tab moves focus on (so the editor never traps the keyboard)
    this.tabMoves = false;
    this.ta.addEventListener("keydown", (e) => this.keydown(e));
    this.ta.addEventListener("input", () => { this.render(); this.onChange(this.value); });
    this.ta.addEventListener("scroll", () => this.sync());
    this.ta.addEventListener("blur", () => { this.tabMoves = false; });
    this.value = opts.value || "";
  }

  get value() { return this.ta.value; }

  set value(text) {
    this.ta.value = text;
    this.render();
  }

  focus() { this.ta.focus(); }

  /** Mark line n (1-based) as the error line, or clear the mark with null; scrolls it into view. */
  markError(n) {
    this.errorLine = n && n >= 1 ? n : null;
    this.render();
    if (this.errorLine) {
      const lh = parseFloat(getComputedStyle(this.ta).lineHeight) || 20;
      const top = (this.errorLine - 1) * lh;
      if (top < this.ta.scrollTop || top > this.ta.scrollTop + this.ta.clientHeight - 2 * lh) this.ta.scrollTop = Math.max(0, top - 3 * lh);
      this.sync();
    }
  }

  render() {
    const text = this.ta.value;
    const lines = text.split("\n");
    const html = highlightPython(text);
    // the trailing newline keeps the <pre> as tall as the textarea's content when the text ends with "\n"
    this.code.innerHTML = html + "\n ";
    const nums = [];
    for (let i = 1; i <= lines.length; i++) {
      nums.push(i === this.errorLine ? `<span class="err" title="error on this line">${i}</span>` : String(i));
    }
    this.gutter.innerHTML = nums.join("\n") + "\n ";
    this.sync();
  }

  sync() {
    this.pre.scrollTop = this.ta.scrollTop;
    this.pre.scrollLeft = this.ta.scrollLeft;
    this.gutter.scrollTop = this.ta.scrollTop;
    this.band.hidden = !this.errorLine;
    if (this.errorLine) {
      const cs = getComputedStyle(this.ta);
      const lh = parseFloat(cs.lineHeight) || 20;
      this.band.style.top = `${parseFloat(cs.paddingTop) + (this.errorLine - 1) * lh - this.ta.scrollTop}px`;
      this.band.style.height = `${lh}px`;
    }
  }

  /** Replace the selected range [s, e) with text and select [s + a, s + b) after. */
  replace(s, e, text, a, b) {
    this.ta.setSelectionRange(s, e);
    // execCommand keeps the browser's undo history; fall back to setRangeText where unavailable
    if (!document.execCommand || !document.execCommand("insertText", false, text)) {
      this.ta.setRangeText(text, s, e, "end");
      this.render();
      this.onChange(this.value);
    }
    this.ta.setSelectionRange(s + a, s + b);
  }

  keydown(e) {
    const ta = this.ta;
    if (e.isComposing) return;
    if (e.key === "Escape") { this.tabMoves = true; return; }
    if (e.key !== "Tab" && e.key !== "Shift") this.tabMoves = false;
    if (e.key !== "Tab" || this.tabMoves || e.ctrlKey || e.altKey || e.metaKey) {
      if (e.key === "Enter" && !e.shiftKey && !e.ctrlKey) this.newline(e);
      return;
    }
    e.preventDefault();
    const v = ta.value, s = ta.selectionStart, en = ta.selectionEnd;
    const lineStart = v.lastIndexOf("\n", s - 1) + 1;
    if (s === en && !e.shiftKey) {
      const col = s - lineStart;
      const pad = INDENT.slice(col % INDENT.length);
      this.replace(s, en, pad, pad.length, pad.length);
      return;
    }
    // indent / dedent every line touched by the selection
    const endIdx = en > s && v[en - 1] === "\n" ? en - 1 : en;
    let blockEnd = v.indexOf("\n", endIdx);
    if (blockEnd < 0) blockEnd = v.length;
    const block = v.slice(lineStart, blockEnd).split("\n");
    const out = e.shiftKey ? block.map((l) => l.replace(new RegExp(`^ {1,${INDENT.length}}|^\\t`), "")) : block.map((l) => INDENT + l);
    const text = out.join("\n");
    const firstShift = e.shiftKey ? out[0].length - block[0].length : INDENT.length;
    const selStart = Math.max(lineStart, s + firstShift) - lineStart;
    this.replace(lineStart, blockEnd, text, s === en ? selStart : selStart, s === en ? selStart : text.length);
  }

  /** Enter keeps the current line's indentation, one level more after a line ending in ':'. */
  newline(e) {
    const v = this.ta.value, s = this.ta.selectionStart, en = this.ta.selectionEnd;
    const lineStart = v.lastIndexOf("\n", s - 1) + 1;
    const line = v.slice(lineStart, s);
    let indent = line.match(/^[ \t]*/)[0];
    if (/:\s*(#.*)?$/.test(line)) indent += INDENT;
    e.preventDefault();
    const text = "\n" + indent;
    this.replace(s, en, text, text.length, text.length);
  }
}
