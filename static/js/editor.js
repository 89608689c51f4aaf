// The code editor of the exercise page: CodeMirror 6 (bundled offline in /static/vendor/codemirror/,
// see the README there), with Python highlighting, 4-space auto-indent, bracket matching and closing,
// line numbers, a marked error line and a drag handle for its height.
//
// The bundle (~375 kB) is loaded with a dynamic import, so the page shows at once: until it is in,
// the code sits in a plain <textarea> that already works; the editor then takes its text over. If the
// bundle cannot load, the textarea stays and the page still works.
//
// The API the page uses: new CodeEditor(host, opts), .value (get / set), .focus(), .markError(n | null),
// .ready (a promise, resolved once the final editor is in place).

const BUNDLE = "/static/vendor/codemirror/codemirror.min.js";
const HEIGHT_KEY = "lab.editor.height";
const MIN_H = 160; // px: a few lines
const maxH = () => Math.max(MIN_H + 40, Math.round(window.innerHeight * 0.9));
const clampH = (h) => Math.min(maxH(), Math.max(MIN_H, Math.round(h)));

let cmPromise = null;
/** The CodeMirror bundle's module, imported once. */
export function loadCodeMirror() {
  if (!cmPromise) cmPromise = import(BUNDLE).catch((e) => { cmPromise = null; throw e; });
  return cmPromise;
}

/** The extensions of the error-line mark: a state field (line number or null) that draws a line
 * decoration and a gutter class, set by an effect and cleared by any edit of the text. */
function errorLineExtension(cm) {
  const setError = cm.StateEffect.define();
  const lineDeco = cm.Decoration.line({ class: "cm-error-line", attributes: { title: "The error is on this line" } });
  const gutterMark = new (class extends cm.GutterMarker {})();
  gutterMark.elementClass = "cm-error-gutter";
  const field = cm.StateField.define({
    create: () => null,
    update(line, tr) {
      for (const e of tr.effects) if (e.is(setError)) return e.value;
      return tr.docChanged ? null : line;
    },
    provide: (f) => [
      cm.EditorView.decorations.compute([f, "doc"], (s) => {
        const n = s.field(f);
        return n ? cm.Decoration.set([lineDeco.range(s.doc.line(n).from)]) : cm.Decoration.none;
      }),
      cm.gutterLineClass.compute([f, "doc"], (s) => {
        const n = s.field(f);
        return n ? cm.RangeSet.of([gutterMark.range(s.doc.line(n).from)]) : cm.RangeSet.empty;
      }),
    ],
  });
  return { setError, field };
}

/** Colours: the app's own .tok-* classes (app.css), as the editor before CodeMirror used. */
function highlightStyle(cm) {
  const t = cm.tags;
  return cm.HighlightStyle.define([
    { tag: [t.keyword, t.bool, t.null, t.self], class: "tok-kw" },
    { tag: [t.string, t.special(t.string), t.escape], class: "tok-str" },
    { tag: t.comment, class: "tok-com" },
    { tag: t.number, class: "tok-num" },
    { tag: [t.function(t.definition(t.variableName)), t.definition(t.className)], class: "tok-fn" },
    { tag: [t.function(t.variableName), t.function(t.propertyName)], class: "tok-call" },
    { tag: t.meta, class: "tok-dec" },
    { tag: t.invalid, class: "tok-err" },
  ]);
}

export class CodeEditor {
  /**
   * @param {HTMLElement} host  an empty element; the editor fills it
   * @param {{id?: string, label: string, describedBy?: string, value?: string,
   *          onChange?: (text: string) => void}} opts
   *   onChange: called after each edit by the user (not after setting .value)
   */
  constructor(host, opts) {
    this.opts = opts;
    this.onChange = opts.onChange || (() => {});
    this.host = host;
    this.view = null;
    this.errorLine = null;
    this.silent = false;
    host.classList.add("editor");
    const saved = Number(localStorage.getItem(HEIGHT_KEY));
    if (saved > 0) host.style.height = `${clampH(saved)}px`;
    // until CodeMirror is in: a plain textarea, already editable
    this.ta = document.createElement("textarea");
    Object.assign(this.ta, { spellcheck: false, wrap: "off", id: opts.id || "code", className: "editor-plain" });
    this.ta.value = opts.value || "";
    this.ta.setAttribute("autocapitalize", "off");
    this.ta.setAttribute("autocomplete", "off");
    this.ta.setAttribute("aria-label", opts.label);
    if (opts.describedBy) this.ta.setAttribute("aria-describedby", opts.describedBy);
    this.ta.addEventListener("input", () => this.onChange(this.ta.value));
    this.handle = this.makeHandle();
    host.replaceChildren(this.ta, this.handle);
    this.ready = loadCodeMirror().then((cm) => { this.mount(cm); return true; }, (err) => {
      console.warn(`The code editor could not load (${err.message}); using a plain text box.`);
      host.classList.add("plain");
      return false;
    });
  }

  mount(cm) {
    const opts = this.opts;
    const hadFocus = document.activeElement === this.ta;
    const { setError, field } = errorLineExtension(cm);
    this.cm = cm;
    this.setError = setError;
    const attrs = { id: opts.id || "code", "aria-label": opts.label, autocapitalize: "off", autocorrect: "off", spellcheck: "false" };
    if (opts.describedBy) attrs["aria-describedby"] = opts.describedBy;
    const state = cm.EditorState.create({
      doc: this.ta.value,
      extensions: [
        cm.lineNumbers(), cm.highlightActiveLineGutter(), cm.highlightSpecialChars(), cm.history(), cm.drawSelection(),
        cm.indentUnit.of("    "), cm.EditorState.tabSize.of(4), cm.indentOnInput(), cm.bracketMatching(), cm.closeBrackets(),
        cm.highlightActiveLine(), cm.python(), cm.syntaxHighlighting(highlightStyle(cm)), field,
        // Tab indents, Shift+Tab dedents; Escape then Tab (or Ctrl+M, which toggles it) moves the focus on
        cm.keymap.of([...cm.closeBracketsKeymap, ...cm.defaultKeymap, ...cm.historyKeymap, cm.indentWithTab]),
        cm.EditorView.contentAttributes.of(attrs),
        cm.EditorView.updateListener.of((u) => {
          if (u.docChanged && !this.silent) this.onChange(u.state.doc.toString());
        }),
      ],
    });
    this.view = new cm.EditorView({ state });
    this.ta.replaceWith(this.view.dom);
    if (this.errorLine) this.markError(this.errorLine);
    if (hadFocus) this.view.focus();
  }

  get value() { return this.view ? this.view.state.doc.toString() : this.ta.value; }

  set value(text) {
    text = String(text ?? "");
    if (!this.view) { this.ta.value = text; return; }
    this.silent = true;
    try {
      this.view.dispatch({ changes: { from: 0, to: this.view.state.doc.length, insert: text }, selection: { anchor: 0 },
                           scrollIntoView: true });
    } finally { this.silent = false; }
  }

  focus() { (this.view || this.ta).focus(); }

  /** Mark line n (1-based) of the text as the error line and scroll it into view, or clear the mark
   * with null. The mark goes away by itself at the next edit. */
  markError(n) {
    this.errorLine = Number.isInteger(n) && n >= 1 ? n : null;
    if (!this.view) return;
    const doc = this.view.state.doc;
    const line = this.errorLine && this.errorLine <= doc.lines ? this.errorLine : null;
    const effects = [this.setError.of(line)];
    if (line) effects.push(this.cm.EditorView.scrollIntoView(doc.line(line).from, { y: "center" }));
    this.view.dispatch({ effects });
  }

  /** The bar under the editor that drags its height (pointer or touch); the height is remembered. */
  makeHandle() {
    const bar = document.createElement("div");
    bar.className = "editor-resize";
    bar.title = "Drag to make the editor taller or shorter";
    bar.setAttribute("aria-hidden", "true");
    bar.addEventListener("pointerdown", (e) => {
      if (e.button !== 0) return;
      e.preventDefault();
      const y0 = e.clientY, h0 = this.host.getBoundingClientRect().height;
      bar.setPointerCapture(e.pointerId);
      bar.classList.add("dragging");
      const move = (ev) => { this.host.style.height = `${clampH(h0 + ev.clientY - y0)}px`; };
      const up = () => {
        bar.classList.remove("dragging");
        bar.removeEventListener("pointermove", move);
        bar.removeEventListener("pointerup", up);
        bar.removeEventListener("pointercancel", up);
        try { localStorage.setItem(HEIGHT_KEY, String(Math.round(this.host.getBoundingClientRect().height))); } catch { /* no storage */ }
        if (this.view) this.view.requestMeasure();
      };
      bar.addEventListener("pointermove", move);
      bar.addEventListener("pointerup", up);
      bar.addEventListener("pointercancel", up);
    });
    // a double click gives the default height back
    bar.addEventListener("dblclick", () => {
      this.host.style.height = "";
      try { localStorage.removeItem(HEIGHT_KEY); } catch { /* no storage */ }
    });
    return bar;
  }
}
