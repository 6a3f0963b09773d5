// precritic viewer: plain JavaScript, no build step, works from file:// (data files are scripts that
// call a global callback, so no fetch() is needed) and from `precritic report --serve`.
"use strict";

const MARK = "#ff00ff";
const $ = (sel) => document.querySelector(sel);
const esc = (s) => String(s ?? "").replace(/[&<>"']/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" }[c]));
const pct = (x) => (x == null ? "" : (100 * x).toFixed(1) + "%");

function loadScript(src, onerror) {
  const s = document.createElement("script");
  s.src = src;
  s.onerror = onerror || (() => {});
  document.body.appendChild(s);
}

// --- Marks: the same geometry as harness::viewer::marks::rasterize. ---------------------------
function svgMarks(marks, w, h) {
  const r0 = Math.max(6, Math.min(w, h) * 0.03);
  const stroke = (r) => Math.max(1.5, r / 4);
  const font = Math.max(18, Math.round(Math.min(w, h) / 28));
  let out = "";
  for (const m of marks || []) {
    if (m.shape === "target") {
      const sw = stroke(m.r);
      out += `<circle cx="${m.x}" cy="${m.y}" r="${m.r}" fill="none" stroke="${MARK}" stroke-width="${sw}"/>`;
      out += `<circle cx="${m.x}" cy="${m.y}" r="${sw}" fill="${MARK}"/>`;
    } else if (m.shape === "arrow") {
      const sw = stroke(r0);
      const dx = m.x2 - m.x1, dy = m.y2 - m.y1, len = Math.max(1e-9, Math.hypot(dx, dy));
      const ux = dx / len, uy = dy / len, head = 2 * r0;
      out += `<line x1="${m.x1}" y1="${m.y1}" x2="${m.x2}" y2="${m.y2}" stroke="${MARK}" stroke-width="${sw}" stroke-linecap="round"/>`;
      for (const side of [-1, 1]) {
        const hx = m.x2 - head * ux + side * head * 0.5 * -uy, hy = m.y2 - head * uy + side * head * 0.5 * ux;
        out += `<line x1="${hx}" y1="${hy}" x2="${m.x2}" y2="${m.y2}" stroke="${MARK}" stroke-width="${sw}" stroke-linecap="round"/>`;
      }
    } else if (m.shape === "caption") {
      const tw = Math.min(w * 0.9, font * 0.6 * m.text.length + font);
      out += `<rect x="${m.x - tw / 2}" y="${m.y - font}" width="${tw}" height="${font * 1.5}" rx="${font / 4}" fill="#fff" fill-opacity="0.9" stroke="${MARK}" stroke-width="${Math.max(2, font / 8)}"/>`;
      out += `<text x="${m.x}" y="${m.y + font * 0.1}" font-size="${font}" text-anchor="middle" fill="#000" font-family="sans-serif">${esc(m.text)}</text>`;
    }
  }
  return `<svg viewBox="0 0 ${w} ${h}" preserveAspectRatio="none" xmlns="http://www.w3.org/2000/svg">${out}</svg>`;
}

function shotHtml(src, w, h, marks, rendered) {
  const img = rendered
    ? `<img src="${esc(src)}" width="${w}" height="${h}" alt="screenshot">`
    : `<div class="missing" style="aspect-ratio:${w}/${h}">screenshot not rendered yet: run <code>precritic report RUN_DIR --html</code> (renders them) or <code>--serve</code></div>`;
  return img + svgMarks(marks, w, h);
}

function noteShotRect() {
  // For tests and tools: where the screenshot sits on the page, in CSS pixels.
  const el = $(".shot");
  if (!el) return;
  const r = el.getBoundingClientRect();
  document.body.dataset.shotRect = [r.left + window.scrollX, r.top + window.scrollY, r.width, r.height].map((v) => v.toFixed(1)).join(",");
}

// --- Overview ------------------------------------------------------------------------------------
function overview() {
  const data = window.PRECRITIC_INDEX;
  if (!data) return;
  const critics = [...new Set(data.cells.map((c) => c.critic))];
  $("#f-critic").innerHTML += critics.map((c) => `<option>${esc(c)}</option>`).join("");
  let sel = 0;
  let shown = [];
  function outcome(c) {
    if (c.status === "unscored") return `<span class="unscored">unscored</span>`;
    if (c.status !== "finished") return `<span class="warn">${esc(c.status)}</span>`;
    return c.success ? `<span class="ok">success</span>` : `<span class="bad">failure</span>`;
  }
  function render() {
    const q = $("#f-task").value.toLowerCase(), cr = $("#f-critic").value, oc = $("#f-outcome").value, vd = $("#f-verdict").value;
    shown = data.cells.filter((c) =>
      (!q || c.task.toLowerCase().includes(q) || (c.instruction || "").toLowerCase().includes(q)) &&
      (!cr || c.critic === cr) &&
      (!oc || (oc === "success" && c.status === "finished" && c.success) || (oc === "failure" && c.status === "finished" && !c.success) ||
        (oc === "unscored" && c.status === "unscored") || (oc === "errored" && (c.status === "errored" || c.status === "incomplete")) || (oc === "helped" && c.flip === "helped") || (oc === "hurt" && c.flip === "hurt")) &&
      (!vd || (vd === "rejected" && c.rejected > 0) || (vd === "none" && c.rejected === 0)));
    sel = Math.min(sel, Math.max(0, shown.length - 1));
    $("#count").textContent = `${shown.length} of ${data.cells.length}`;
    $("#cells tbody").innerHTML = shown.map((c, i) => `<tr data-i="${i}" class="${i === sel ? "sel" : ""}">
      <td>${c.n == null ? esc(c.task) : `<a href="episode.html#${c.n}">${esc(c.task)}</a>`}</td><td class="num">${c.seed}</td>
      <td>${esc(c.agent)}</td><td>${esc(c.critic)}</td><td>${outcome(c)}</td><td class="num">${c.score == null ? "" : c.score.toFixed(2)}</td>
      <td class="num">${c.steps}</td><td class="num">${c.attempts}</td><td class="num">${c.rejected}</td>
      <td>${c.flip === "helped" ? '<span class="ok">helped</span>' : c.flip === "hurt" ? '<span class="bad">hurt</span>' : ""}</td></tr>`).join("");
  }
  for (const id of ["#f-task", "#f-critic", "#f-outcome", "#f-verdict"]) $(id).addEventListener("input", render);
  $("#cells tbody").addEventListener("click", (e) => {
    const tr = e.target.closest("tr");
    if (tr && !e.target.closest("a")) open(shown[+tr.dataset.i]);
  });
  function open(c) {
    if (c && c.n != null) location.href = `episode.html#${c.n}`;
  }
  document.addEventListener("keydown", (e) => {
    if (e.target.tagName === "INPUT" || e.target.tagName === "SELECT") return;
    if (e.key === "j") { sel = Math.min(sel + 1, shown.length - 1); render(); }
    else if (e.key === "k") { sel = Math.max(sel - 1, 0); render(); }
    else if (e.key === "Enter") open(shown[sel]);
  });
  render();
}

// --- Episode -------------------------------------------------------------------------------------
let episodeState = null;

window.precriticCell = function (cell) {
  const step = parseInt(location.hash.slice(1).split("/")[1] || "0", 10);
  episodeState = { cell, step: Math.min(Math.max(0, step || 0), cell.steps.length), attempt: null };
  renderEpisode();
};

function renderEpisode() {
  const { cell } = episodeState;
  const st = cell.steps[episodeState.step];
  document.title = `precritic · ${cell.task} · ${cell.critic}`;
  $("#title").textContent = `${cell.task} · seed ${cell.seed}`;
  const out = cell.unscored ? '<span class="unscored">unscored</span>' : cell.success ? '<span class="ok">success</span>' : '<span class="bad">failure</span>';
  $("#meta").innerHTML = `agent <code>${esc(cell.agent)}</code> · critic <code>${esc(cell.critic)}</code> · ${out} (score ${cell.score == null ? "?" : cell.score.toFixed(2)}) · ${esc(cell.stop_reason || "")} · try ${cell.try}`;
  $("#instruction").innerHTML = `<b>Instruction:</b> ${esc(cell.instruction)}`;
  $("#steps").innerHTML = cell.steps.map((s, i) => `<button data-i="${i}" class="${i === episodeState.step ? "cur" : ""} ${s.attempts.some((a) => a.decision === "rejected") ? "rej" : ""}" title="step ${s.step}">${s.step}</button>`).join("") +
    (cell.final ? `<button data-i="final" class="${episodeState.step === cell.steps.length ? "cur" : ""}">end</button>` : "");
  if (!st) {
    // The final screen.
    const f = cell.final;
    $("#shot").innerHTML = shotHtml(f.image, f.width, f.height, [], f.rendered);
    $("#shotinfo").textContent = "the screen after the last step";
    $("#attempts").innerHTML = `<div class="attempt"><b>Episode over:</b> ${esc(cell.stop_reason || "")}, score ${cell.score == null ? "?" : cell.score.toFixed(2)}</div>`;
    noteShotRect();
    return;
  }
  const chosen = episodeState.attempt ?? (st.executed != null ? st.attempts.findIndex((a) => a.attempt === st.executed) : st.attempts.length - 1);
  episodeState.attempt = chosen < 0 ? 0 : chosen;
  const a = st.attempts[episodeState.attempt];
  $("#shot").innerHTML = shotHtml(st.image, st.width, st.height, a ? a.marks : [], st.rendered);
  $("#shotinfo").innerHTML = `step ${st.step} · ${esc(st.outcome)} · showing attempt ${a ? a.attempt : "-"}${a && a.action ? ` · <code>${esc(a.action)}</code>` : ""}`;
  $("#attempts").innerHTML = st.attempts.map((x, i) => {
    const verdict = x.critique ? x.critique.verdict : null;
    const vcls = verdict === "yes" ? "ok" : verdict === "no" ? "bad" : "warn";
    const label = x.label ? (x.label.acceptable ? '<span class="badge ok">label: acceptable</span>' : `<span class="badge bad">label: ${esc(x.label.error || "mistake")}</span>`) : "";
    const executed = st.executed === x.attempt ? '<span class="badge">executed</span>' : "";
    return `<div class="attempt ${i === episodeState.attempt ? "cur" : ""}" data-i="${i}">
      <div class="head"><b>attempt ${x.attempt}</b><span class="badge">${esc(x.decision)}</span>${executed}
      ${verdict ? `<span class="${vcls}">verdict: ${esc(verdict)}</span>` : ""}${x.critique && x.critique.p_yes != null ? `<span class="muted">p(yes) ${x.critique.p_yes.toFixed(3)}</span>` : ""}${label}</div>
      ${x.label && x.label.reason ? `<div class="muted">${esc(x.label.reason)}</div>` : ""}
      ${x.thought ? `<div><b>thought</b><pre>${esc(x.thought)}</pre></div>` : ""}
      <div><b>proposal</b><pre>${esc(x.raw)}</pre></div>
      ${x.parse_error ? `<div class="bad">unparseable: ${esc(x.parse_error)}</div>` : ""}
      ${x.critique ? `<div><b>critique</b><pre>${esc(x.critique.text)}</pre></div>` : ""}
      ${x.error ? `<div class="bad">error: ${esc(x.error.message)}</div>` : ""}
    </div>`;
  }).join("");
  noteShotRect();
}

function episode() {
  const n = parseInt(location.hash.slice(1).split("/")[0] || "0", 10);
  loadScript(`data/cells/${n}.js`, () => { $("#attempts").innerHTML = `<div class="note">no episode ${n} in this run</div>`; });
  $("#steps").addEventListener("click", (e) => {
    const b = e.target.closest("button");
    if (!b || !episodeState) return;
    episodeState.step = b.dataset.i === "final" ? episodeState.cell.steps.length : +b.dataset.i;
    episodeState.attempt = null;
    renderEpisode();
  });
  $("#attempts").addEventListener("click", (e) => {
    const d = e.target.closest(".attempt");
    if (!d || !episodeState || d.dataset.i == null) return;
    episodeState.attempt = +d.dataset.i;
    renderEpisode();
  });
  const numbered = (window.PRECRITIC_INDEX ? window.PRECRITIC_INDEX.cells : []).filter((c) => c.n != null).map((c) => c.n);
  document.addEventListener("keydown", (e) => {
    if (!episodeState) return;
    const last = episodeState.cell.steps.length - (episodeState.cell.final ? 0 : 1);
    const st = episodeState.cell.steps[episodeState.step];
    if (e.key === "ArrowRight") { episodeState.step = Math.min(episodeState.step + 1, last); episodeState.attempt = null; renderEpisode(); }
    else if (e.key === "ArrowLeft") { episodeState.step = Math.max(episodeState.step - 1, 0); episodeState.attempt = null; renderEpisode(); }
    else if (e.key === "ArrowDown" && st) { episodeState.attempt = Math.min((episodeState.attempt ?? 0) + 1, st.attempts.length - 1); renderEpisode(); e.preventDefault(); }
    else if (e.key === "ArrowUp" && st) { episodeState.attempt = Math.max((episodeState.attempt ?? 0) - 1, 0); renderEpisode(); e.preventDefault(); }
    else if (e.key === "n" || e.key === "p") {
      const i = numbered.indexOf(n);
      const next = numbered[i + (e.key === "n" ? 1 : -1)];
      if (next != null) { location.hash = `#${next}`; location.reload(); }
    } else if (e.key === "Escape") location.href = "index.html";
  });
}

// --- Benchmark rows ------------------------------------------------------------------------------
function bench() {
  const data = window.PRECRITIC_BENCH;
  if (!data) return;
  const fill = (id, values) => { $(id).innerHTML += [...new Set(values)].sort().map((v) => `<option>${esc(v)}</option>`).join(""); };
  fill("#f-domain", data.rows.map((r) => r.domain));
  fill("#f-critic", data.rows.map((r) => r.critic));
  fill("#f-error", data.rows.map((r) => r.error_type || (r.gold ? "correct" : "other")));
  let sel = 0, shown = [];
  function render() {
    const d = $("#f-domain").value, c = $("#f-critic").value, er = $("#f-error").value, o = $("#f-outcome").value;
    shown = data.rows.filter((r) => (!d || r.domain === d) && (!c || r.critic === c) &&
      (!er || (r.error_type || (r.gold ? "correct" : "other")) === er) &&
      (!o || (o === "right" && r.correct) || (o === "wrong" && !r.correct) || (o === "invalid" && r.verdict == null)));
    sel = Math.min(sel, Math.max(0, shown.length - 1));
    $("#count").textContent = `${shown.length} of ${data.rows.length}`;
    $("#rows tbody").innerHTML = shown.map((r, i) => `<tr data-i="${i}" class="${i === sel ? "sel" : ""}"><td>${esc(r.source)}</td><td>${esc(r.domain)}</td><td>${esc(r.critic)}</td>
      <td>${r.gold ? '<span class="ok">correct</span>' : `<span class="bad">${esc(r.error_type || "mistake")}</span>`}</td>
      <td>${r.verdict == null ? '<span class="warn">invalid</span>' : esc(r.verdict)}</td><td>${r.correct ? '<span class="ok">right</span>' : '<span class="bad">wrong</span>'}</td></tr>`).join("");
    show(shown[sel]);
  }
  function show(r) {
    if (!r) { $("#shot").innerHTML = ""; $("#detail").innerHTML = ""; return; }
    $("#shot").innerHTML = shotHtml(r.image, r.width, r.height, r.marks, true);
    $("#detail").innerHTML = `<div class="attempt cur"><div class="head"><b>${esc(r.source)}</b><span class="badge">${esc(r.domain)}</span>
      ${r.gold ? '<span class="badge ok">gold: correct</span>' : `<span class="badge bad">gold: ${esc(r.error_type || "mistake")}</span>`}
      <span>${r.verdict == null ? '<span class="warn">verdict unreadable</span>' : `verdict: ${esc(r.verdict)}`}</span></div>
      <p><b>Instruction:</b> ${esc(r.instruction)}</p><div><b>action</b><pre>${esc(r.action)}</pre></div><div><b>critique</b><pre>${esc(r.critique)}</pre></div></div>`;
    noteShotRect();
  }
  for (const id of ["#f-domain", "#f-critic", "#f-error", "#f-outcome"]) $(id).addEventListener("input", render);
  $("#rows tbody").addEventListener("click", (e) => { const tr = e.target.closest("tr"); if (tr) { sel = +tr.dataset.i; render(); } });
  document.addEventListener("keydown", (e) => {
    if (e.target.tagName === "INPUT" || e.target.tagName === "SELECT") return;
    if (e.key === "j") { sel = Math.min(sel + 1, shown.length - 1); render(); }
    else if (e.key === "k") { sel = Math.max(sel - 1, 0); render(); }
  });
  render();
}

const page = document.body.dataset.page;
if (page === "overview") overview();
else if (page === "episode") episode();
else if (page === "bench") bench();
