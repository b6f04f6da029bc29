// The frame viewer's controls and shortcuts (frame-viewer.js): buttons, slider, key bindings.

function el(tag, cls, attrs = {}) {
  const e = document.createElement(tag);
  if (cls) e.className = cls;
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  return e;
}

/**
 * Zoom buttons, the zoom level, the opacity slider and the overlay toggle of `viewer`, into
 * `container`.  Returns `{level, opacity, toggle}` for the viewer to keep current.
 */
export function renderControls(viewer, container) {
  const button = (testid, text, title, fn) => {
    const b = el("button", "fv-btn", { type: "button", "data-testid": testid, title });
    b.textContent = text;
    b.addEventListener("click", fn);
    return b;
  };
  const level = el("span", "fv-level", { "data-testid": "zoom-level", title: "screen pixels per frame pixel" });
  const opacity = el("input", "fv-opacity", { type: "range", min: "0", max: "100", step: "5", "data-testid": "opacity", "aria-label": "Overlay opacity", title: "Overlay opacity ([ and ])" });
  opacity.addEventListener("input", () => {
    viewer.opacity = Number(opacity.value) / 100;
  });
  const opLabel = el("label", "fv-opacity-label");
  opLabel.append("Opacity ", opacity);
  const toggle = button("overlay-toggle", "Hide overlay", "Hide or show the overlay (hold H to peek)", () => {
    viewer.hidden = !viewer.hidden;
  });
  container.classList.add("fv-controls");
  container.replaceChildren(
    button("zoom-out", "−", "Zoom out (-)", () => viewer.zoomOut()),
    level,
    button("zoom-in", "+", "Zoom in (+)", () => viewer.zoomIn()),
    button("zoom-fit", "Fit", "Fit the frame to the window (F)", () => viewer.fit()),
    opLabel,
    toggle,
  );
  return { level, opacity, toggle };
}

/** Show the viewer's state on its controls. */
export function syncControls(controls, viewer) {
  controls.level.textContent = `${Math.round(viewer.scale * 100)}%`;
  controls.opacity.value = String(Math.round(viewer.opacity * 100));
  controls.toggle.setAttribute("aria-pressed", String(viewer.hidden));
  controls.toggle.textContent = viewer.hidden ? "Show overlay" : "Hide overlay";
}

/** The viewer's shortcuts, as bindings for keys.js's Keymap (they list themselves in help). */
export function viewerKeyBindings(viewer) {
  const group = "View";
  let hiddenBefore = false;
  return [
    { keys: ["+", "="], show: "+", label: "Zoom in", group, down: () => viewer.zoomIn() },
    { keys: ["-", "_"], show: "−", label: "Zoom out", group, down: () => viewer.zoomOut() },
    { keys: ["f"], show: "F", label: "Fit the frame to the window", group, repeat: false, down: () => viewer.fit() },
    { keys: ["["], show: "[", label: "Overlay more transparent", group, down: () => { viewer.opacity -= 0.1; } },
    { keys: ["]"], show: "]", label: "Overlay more opaque", group, down: () => { viewer.opacity += 0.1; } },
    {
      keys: ["h"],
      show: "H (hold)",
      label: "Hide the overlay while held",
      group,
      repeat: false,
      down: () => {
        hiddenBefore = viewer.hidden;
        viewer.hidden = true;
      },
      up: () => {
        viewer.hidden = hiddenBefore;
      },
    },
    {
      keys: [" "],
      show: "Space (hold) + drag",
      label: "Pan (or drag with the middle button)",
      group,
      repeat: false,
      down: () => viewer.setSpaceHeld(true),
      up: () => viewer.setSpaceHeld(false),
    },
  ];
}
