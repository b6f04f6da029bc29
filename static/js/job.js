// The job page: live progress from the job's server-sent events (EventSource), with a
// fallback to polling the job's JSON when the stream breaks; a cancel button.
const card = document.getElementById("job");
const jobId = card.dataset.jobId;
const csrf = document.querySelector('meta[name="csrf-token"]')?.content || "";
const $ = (sel) => card.querySelector(sel);
const FINAL = ["done", "failed", "cancelled"];

function show(job) {
  const pct = job.total ? (100 * job.done) / job.total : job.status === "done" ? 100 : 0;
  $(".jobbar-fill").style.width = `${pct.toFixed(1)}%`;
  const bar = $('[data-testid="job-progress"]');
  bar.setAttribute("aria-valuenow", job.done);
  bar.setAttribute("aria-valuemax", job.total);
  $('[data-field="done"]').textContent = job.done;
  $('[data-field="total"]').textContent = job.total;
  $('[data-field="rate"]').textContent = job.rate ? job.rate.toFixed(1) : "–";
  $('[data-field="eta"]').textContent = job.eta_seconds ? `${Math.round(job.eta_seconds)} s` : "–";
  const status = document.querySelector('[data-testid="job-status"]');
  status.textContent = job.status;
  status.className = `job-status status-${job.status}`;
  $('[data-testid="job-log"]').textContent = job.log.join("\n");
  const err = $('[data-testid="job-error"]');
  err.hidden = !job.error;
  err.textContent = job.error || "";
  $('[data-testid="job-cancel"]').hidden = FINAL.includes(job.status);
  if (job.status === "done") $('[data-testid="job-result"]').hidden = false;
}

async function poll() {
  const r = await fetch(`/api/jobs/${jobId}`, { credentials: "same-origin" });
  if (!r.ok) return;
  const job = await r.json();
  show(job);
  if (!FINAL.includes(job.status)) setTimeout(poll, 1000);
  else if (job.status === "done") location.reload();
}

function listen() {
  const source = new EventSource(`/api/jobs/${jobId}/events`);
  source.addEventListener("progress", (e) => show(JSON.parse(e.data)));
  for (const name of FINAL) {
    source.addEventListener(name, (e) => {
      source.close();
      show(JSON.parse(e.data));
      if (name === "done") location.reload(); // result links
    });
  }
  source.onerror = () => { source.close(); setTimeout(poll, 1000); };
}

$('[data-testid="job-cancel"]').addEventListener("click", async () => {
  await fetch(`/api/jobs/${jobId}/cancel`, {
    method: "POST", credentials: "same-origin", headers: { "X-CSRF-Token": csrf },
  });
});

const initial = document.querySelector('[data-testid="job-status"]').textContent.trim();
if (!FINAL.includes(initial)) listen();
