// The project page's upload form: a progress bar and a disabled button while the file is
// sent, then the page the server redirects to (post/redirect/get: the outcome is a flash
// message there).  Without JavaScript the form posts as usual and gets the same redirect.
const form = document.querySelector('[data-testid="upload-form"]');

if (form) {
  const button = form.querySelector('[data-testid="upload-submit"]');
  const bar = form.querySelector('[data-testid="upload-progress"]');
  const status = form.querySelector('[data-testid="upload-status"]');

  const show = (text) => { status.hidden = false; status.textContent = text; };
  const done = () => { button.disabled = false; button.textContent = "Upload"; };

  form.addEventListener("submit", (event) => {
    event.preventDefault();
    if (button.disabled) return;
    const file = form.querySelector('input[type="file"]').files[0];
    const xhr = new XMLHttpRequest();
    xhr.open("POST", form.action);
    xhr.setRequestHeader("X-Upload-Form", "1");
    xhr.responseType = "json";
    xhr.upload.addEventListener("progress", (e) => {
      if (!e.lengthComputable) return;
      const pct = Math.floor((100 * e.loaded) / e.total);
      bar.value = pct;
      show(pct < 100 ? `Sending ${file ? file.name : "the file"}: ${pct} %`
                     : "Sent; the server is decoding the video and sampling its frames…");
    });
    xhr.addEventListener("load", () => {
      const body = xhr.response;
      if (xhr.status === 200 && body && body.location) {
        window.location.assign(body.location);  // a GET: the outcome is shown there
      } else {
        show(`Upload failed (HTTP ${xhr.status}); reload the page to see why.`);
        done();
      }
    });
    xhr.addEventListener("error", () => {
      // the server may close the connection early, e.g. on a file over the size limit
      show("Upload failed: the connection was closed (is the file over the size limit?).");
      done();
    });
    button.disabled = true;
    button.textContent = "Uploading…";
    bar.hidden = false;
    bar.value = 0;
    show("Starting the upload…");
    xhr.send(new FormData(form));
  });
}
