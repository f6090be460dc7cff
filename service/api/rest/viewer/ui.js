// Small page helpers: the status line, the problem box (RFC 9457 detail and its field
// errors), the hover read-out text, busy state and file downloads.

const $ = (id) => document.getElementById(id);

/** Show a one-line status message. */
export function status(text) {
  $("status").textContent = text;
}

/** Show an ApiError as its title, detail and field list; null hides the box. */
export function problemBox(err) {
  const box = $("problem");
  box.hidden = !err;
  if (!err) return;
  $("problem-title").textContent = err.status ? `${err.title} (${err.status})` : err.title;
  $("problem-detail").textContent = err.detail;
  const list = $("problem-errors");
  list.replaceChildren();
  for (const e of err.errors || []) {
    const li = document.createElement("li");
    const field = document.createElement("code");
    field.textContent = e.field + (e.index !== null && e.index !== undefined ? `[${e.index}]` : "");
    li.append(field, `: ${e.reason}`);
    list.append(li);
  }
  $("problem-rid").textContent = err.requestId ? `request id ${err.requestId}` : "";
  box.dataset.status = String(err.status);
}

const um = (v) => `${v.toFixed(3)} µm`;

/** "x 12, y 34 px · height 1.234 µm · …" of the values under the cursor. */
export function readoutText({ x, y, height, uncertainty, truth }) {
  const parts = [`x ${x}, y ${y} px`];
  if (height !== undefined) parts.push(`height ${um(height)}`);
  if (uncertainty !== undefined) parts.push(`uncertainty ± ${um(uncertainty)}`);
  if (truth !== undefined) {
    parts.push(`true ${um(truth)}`);
    if (height !== undefined) parts.push(`|error| ${um(Math.abs(height - truth))}`);
  }
  return parts.join(" · ");
}

/** How an answer checked itself: its held-out MAE with the 95 % interval and, for
 * method=auto, the candidates it compared; or why it has none. */
export function selfCheckText(body) {
  const c = body.self_check || { status: "off" };
  if (body.heldout_mae_um !== null && body.heldout_mae_um !== undefined) {
    const [lo, hi] = body.heldout_mae_ci_um || [NaN, NaN];
    let text = `held-out MAE ${um(body.heldout_mae_um)} (95 % ${lo.toFixed(3)}–${hi.toFixed(3)})` +
      ` on ${c.contacts_scored} contacts in ${c.folds} folds`;
    if (c.chosen_by === "auto") {
      const all = Object.entries(c.candidates || {}).map(([m, v]) => `${m} ${v.toFixed(3)}`);
      text += ` · auto chose ${body.method} (${all.join(", ")} µm)`;
    }
    return text;
  }
  if (c.status === "withheld") return `held-out MAE withheld: ${c.reason} doubts the input`;
  if (c.status === "skipped") return "no self-check: too few contacts";
  return "no self-check (folds=0)";
}

/** Disable the request buttons while a request runs (and mark the page busy). */
export function setBusy(busy) {
  document.body.dataset.state = busy ? "busy" : document.body.dataset.state;
  for (const id of ["complete", "run-example", "plan"]) $(id).disabled = busy;
  document.querySelector("main").setAttribute("aria-busy", String(busy));
}

/** Offer a Blob as a download named `name`. */
export function saveBlob(blob, name) {
  const url = URL.createObjectURL(blob);
  const a = document.createElement("a");
  a.href = url;
  a.download = name;
  document.body.append(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(url), 10000);
}

/** CSV (x,y,region; pixels) of the planned targets. */
export function targetsCsv(targets) {
  const rows = ["x,y,region", ...targets.map((t) => `${t.x},${t.y},${t.region}`)];
  return new Blob([`${rows.join("\n")}\n`], { type: "text/csv" });
}
