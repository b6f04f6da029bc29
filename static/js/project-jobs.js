// The project page's pipeline card: submit a train or predict job through the API and open
// its job page (live progress there).
const card = document.getElementById("pipeline");
const csrf = document.querySelector('meta[name="csrf-token"]')?.content || "";
const error = card.querySelector('[data-testid="pipeline-error"]');

for (const form of card.querySelectorAll("form[data-kind]")) {
  form.addEventListener("submit", async (event) => {
    event.preventDefault();
    const params = {};
    for (const [key, value] of new FormData(form)) {
      params[key] = ["model_id", "video_id", "every"].includes(key) ? Number(value) : value;
    }
    const button = form.querySelector("button");
    button.disabled = true;
    try {
      const r = await fetch(`/api/projects/${card.dataset.projectId}/jobs`, {
        method: "POST", credentials: "same-origin",
        headers: { "Content-Type": "application/json", "X-CSRF-Token": csrf },
        body: JSON.stringify({ kind: form.dataset.kind, params }),
      });
      const body = await r.json();
      if (!r.ok) throw new Error(body.detail || `HTTP ${r.status}`);
      location.href = `/jobs/${body.id}`;
    } catch (e) {
      error.hidden = false;
      error.textContent = e.message;
      button.disabled = false;
    }
  });
}
