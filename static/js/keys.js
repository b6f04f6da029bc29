// Keyboard shortcuts: one table of bindings that both handles the keys and lists them in help.
//
// A binding is
//   {keys: ["z"], ctrl: false, shift: undefined, show: "Z", label: "Undo", group: "Edit",
//    down(event), up(event), repeat: false}
// `keys` are normalised key names: one character lower-cased ("z", "?", "+"), or a `KeyboardEvent.key`
// name ("ArrowLeft", "Escape", " " for Space).  Digits are also matched by position
// (Digit1/Numpad1), for layouts where they need Shift (AZERTY).  `ctrl: true` bindings match only
// with Ctrl held, the others only without it; `shift` true/false restricts, undefined ignores it.
// `down` runs on keydown (on auto-repeat too unless `repeat: false`; the default action is
// prevented either way), `up` on keyup or when the window loses focus (for hold-to-X keys).
// Keys typed into text fields, and arrow/paging keys on a focused slider, are left alone; Alt and
// Meta combinations are the browser's.

const SLIDER_KEYS = new Set(["ArrowLeft", "ArrowRight", "ArrowUp", "ArrowDown", "Home", "End", "PageUp", "PageDown"]);

/** The binding name of a keyboard event's key. */
export function normalKey(e) {
  let key = e.key.length === 1 ? e.key.toLowerCase() : e.key;
  const digit = /^(?:Digit|Numpad)(\d)$/.exec(e.code || "");
  if (digit && !/^\d$/.test(key)) key = digit[1];
  return key;
}

function ignored(e, key) {
  const t = e.target;
  if (!t || !t.tagName) return false;
  if (t.isContentEditable || /^(TEXTAREA|SELECT)$/.test(t.tagName)) return true;
  if (t.tagName === "INPUT") {
    if (t.type === "range") return SLIDER_KEYS.has(key);
    return !/^(checkbox|radio|button|submit|reset)$/.test(t.type);
  }
  return false;
}

export class Keymap {
  constructor(target = document) {
    this.bindings = [];
    this.held = new Map(); // key -> binding whose `up` is due
    this.onDown = (e) => this.keydown(e);
    this.onUp = (e) => this.keyup(e);
    this.onBlur = () => this.releaseAll();
    this.target = target;
    target.addEventListener("keydown", this.onDown);
    target.addEventListener("keyup", this.onUp);
    window.addEventListener("blur", this.onBlur);
  }

  add(...bindings) {
    this.bindings.push(...bindings.flat());
    return this;
  }

  match(e, key) {
    return this.bindings.find(
      (b) =>
        b.keys.includes(key) &&
        Boolean(b.ctrl) === e.ctrlKey &&
        (b.shift === undefined || b.shift === e.shiftKey),
    );
  }

  keydown(e) {
    if (e.altKey || e.metaKey) return;
    const key = normalKey(e);
    if (ignored(e, key)) return;
    const b = this.match(e, key);
    if (!b) return;
    e.preventDefault();
    if (e.repeat && b.repeat === false) return;
    if (b.up) this.held.set(key, b);
    if (b.down) b.down(e);
  }

  keyup(e) {
    const key = normalKey(e);
    const b = this.held.get(key);
    if (!b) return;
    e.preventDefault(); // Space on a focused button would click it
    this.held.delete(key);
    b.up(e);
  }

  releaseAll() {
    const held = [...this.held.values()];
    this.held.clear();
    held.forEach((b) => b.up(null));
  }

  /** The bindings that have a label, grouped: `[{group, items: [{show, label}]}]` in order. */
  help() {
    const groups = new Map();
    for (const b of this.bindings) {
      if (!b.label) continue;
      const group = b.group || "Other";
      if (!groups.has(group)) groups.set(group, []);
      groups.get(group).push({ show: b.show || b.keys.join(" / "), label: b.label });
    }
    return [...groups].map(([group, items]) => ({ group, items }));
  }

  destroy() {
    this.target.removeEventListener("keydown", this.onDown);
    this.target.removeEventListener("keyup", this.onUp);
    window.removeEventListener("blur", this.onBlur);
  }
}
