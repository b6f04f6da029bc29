// The `?` overlay: every shortcut of the page, from the same table that handles the keys.
//
// `new HelpOverlay(element, sections)` with `sections` = `[{group, items: [{show, label}]}]`
// (keys.js `Keymap.help()`, plus the mouse actions the page adds).  The element gets
// `data-open`; a click outside the panel or the close button closes it.

export class HelpOverlay {
  constructor(element, sections) {
    this.el = element;
    this.el.hidden = true;
    this.el.addEventListener("click", (e) => {
      if (e.target === this.el || e.target.closest('[data-testid="help-close"]')) this.close();
    });
    this.render(sections);
  }

  render(sections) {
    const panel = document.createElement("div");
    panel.className = "help-panel";
    const head = document.createElement("div");
    head.className = "help-head";
    const h = document.createElement("h2");
    h.textContent = "Keyboard and mouse";
    const close = document.createElement("button");
    close.type = "button";
    close.dataset.testid = "help-close";
    close.textContent = "Close";
    close.title = "Close (Esc or ?)";
    head.append(h, close);
    panel.append(head);
    const cols = document.createElement("div");
    cols.className = "help-groups";
    for (const { group, items } of sections) {
      const sec = document.createElement("section");
      const title = document.createElement("h3");
      title.textContent = group;
      const table = document.createElement("table");
      for (const { show, label } of items) {
        const tr = table.insertRow();
        tr.dataset.testid = "help-entry";
        const k = tr.insertCell();
        const kbd = document.createElement("kbd");
        kbd.textContent = show;
        k.append(kbd);
        tr.insertCell().textContent = label;
      }
      sec.append(title, table);
      cols.append(sec);
    }
    panel.append(cols);
    this.el.replaceChildren(panel);
  }

  get isOpen() {
    return !this.el.hidden;
  }

  open() {
    this.el.hidden = false;
    this.el.dataset.open = "true";
  }

  close() {
    this.el.hidden = true;
    this.el.dataset.open = "false";
  }

  toggle() {
    if (this.isOpen) this.close();
    else this.open();
  }
}
