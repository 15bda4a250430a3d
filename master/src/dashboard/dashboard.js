// The pulvinus dashboard: polls the master every second and draws what it
// says. Written for this page (a table, an SVG chart, an iframe): no
// library. The body's data-status is "ok" once a poll has been drawn, or
// "error: …" with the reason (the browser tests read it).
"use strict";

const POLL_MS = 1000;
// The robot's animation is simulated anew for each new best: reload it at
// most this often while a run goes.
const ROBOT_EVERY_MS = 5000;
const SVG = "http://www.w3.org/2000/svg";

const state = {
  selected: null, // the run shown, by name
  curves: {}, // name -> {budget, points: [[evaluations, best, mean]]}
  robot: { name: null, evaluation: null, at: 0 },
};

function $(id) {
  return document.getElementById(id);
}

function fail(message) {
  document.body.dataset.status = "error: " + message;
  const banner = $("banner");
  banner.textContent = message;
  banner.style.display = "block";
}

window.addEventListener("error", (e) => fail(e.message));
window.addEventListener("unhandledrejection", (e) => fail(String(e.reason)));

// A token given in the address was kept in a cookie by the server: take it
// out of the address bar.
if (new URLSearchParams(location.search).has("token")) {
  history.replaceState(null, "", location.pathname);
}

async function getJSON(url) {
  const response = await fetch(url, { cache: "no-store" });
  if (!response.ok) {
    throw new Error(url + ": " + response.status + " " + (await response.text()).trim());
  }
  return response.json();
}

function el(tag, text, attrs) {
  const e = document.createElement(tag);
  if (text !== undefined && text !== null) e.textContent = text;
  for (const [k, v] of Object.entries(attrs || {})) e.setAttribute(k, v);
  return e;
}

function fixed(x, digits) {
  return x === null || x === undefined || !Number.isFinite(x) ? "–" : x.toFixed(digits);
}

function clock(seconds) {
  if (seconds === null || seconds === undefined || !Number.isFinite(seconds)) return "–";
  const s = Math.max(0, Math.round(seconds));
  const two = (n) => String(n).padStart(2, "0");
  return Math.floor(s / 3600) + ":" + two(Math.floor(s / 60) % 60) + ":" + two(s % 60);
}

// The run to show: the one chosen, else the first running, else the first.
function pick(runs) {
  if (runs.some((r) => r.name === state.selected)) return state.selected;
  const running = runs.find((r) => r.status === "running");
  return (running || runs[0] || {}).name || null;
}

function renderRuns(runs) {
  const body = $("runs").tBodies[0];
  body.replaceChildren();
  for (const r of runs) {
    const row = el("tr", null, { class: "run" + (r.name === state.selected ? " selected" : "") });
    row.addEventListener("click", () => {
      state.selected = r.name;
      poll();
    });
    const share = r.budget > 0 ? Math.min(1, r.evaluations / r.budget) : 0;
    const progress = el("td");
    const bar = el("span", null, { class: "bar" });
    bar.appendChild(el("i", null, { style: "width:" + (100 * share).toFixed(1) + "%" }));
    progress.append(bar, r.evaluations + " / " + r.budget);
    row.append(
      el("td", r.name),
      el("td", r.error ? "unreadable: " + r.error : r.status),
      progress,
      el("td", fixed(r.best_fitness, 4)),
      el("td", r.status === "running" ? fixed(r.evaluations_per_second, 1) : "–"),
      el("td", clock(r.eta_seconds)),
      el("td", r.environment),
      el("td", r.status === "starting" ? "–" : String(r.energy_cost)),
      el("td", r.evaluators)
    );
    body.appendChild(row);
  }
  if (runs.length === 0) {
    const row = el("tr");
    row.appendChild(el("td", "no run yet", { colspan: "9", class: "muted" }));
    body.appendChild(row);
  }
}

function renderWorkers(status) {
  const table = $("workers");
  const head = table.tHead;
  const body = table.tBodies[0];
  head.replaceChildren();
  body.replaceChildren();
  const header = (names) => {
    const row = el("tr");
    for (const n of names) row.appendChild(el("th", n));
    head.appendChild(row);
  };
  if (status.workers) {
    header(["worker", "kind", "slots", "holding", "tasks done", "last heard", "failures", "state"]);
    for (const w of status.workers) {
      const row = el("tr");
      row.append(
        el("td", w.name),
        el("td", w.kind),
        el("td", String(w.slots)),
        el("td", String(w.holding)),
        el("td", String(w.done)),
        el("td", fixed(w.seconds_since_heard, 1) + " s ago"),
        el("td", String(w.failures)),
        el("td", w.left ? "left: " + w.left : "connected")
      );
      body.appendChild(row);
    }
    $("workers-note").textContent = status.workers.length
      ? "Live, from this master's scheduler."
      : "No worker has joined yet.";
  } else {
    header(["worker", "evaluations stored"]);
    for (const w of status.stored_workers) {
      const row = el("tr");
      row.append(el("td", w.name), el("td", String(w.evaluations)));
      body.appendChild(row);
    }
    $("workers-note").textContent =
      "From the run stores: who made the evaluations (this master has no workers of its own to show).";
  }
}

async function updateCurve(run) {
  const curve = state.curves[run.name] || (state.curves[run.name] = { budget: run.budget, points: [] });
  const last = curve.points.length ? curve.points[curve.points.length - 1][0] : 0;
  const url = "api/curve?run=" + encodeURIComponent(run.name) + "&after=" + last;
  const more = await getJSON(url);
  curve.budget = more.budget;
  curve.points.push(...more.points);
  return curve;
}

// Ticks at round numbers over [lo, hi].
function ticks(lo, hi, n) {
  const span = hi - lo || 1;
  const step0 = Math.pow(10, Math.floor(Math.log10(span / n)));
  const step = [1, 2, 5, 10].map((m) => m * step0).find((s) => span / s <= n) || step0 * 10;
  const out = [];
  for (let t = Math.ceil(lo / step) * step; t <= hi + step * 1e-9; t += step) out.push(+t.toPrecision(12));
  return out;
}

function drawChart(curve) {
  const svg = $("chart");
  svg.replaceChildren();
  const [W, H, left, right, top, bottom] = [640, 320, 58, 14, 12, 40];
  const pts = curve.points;
  const xmax = Math.max(curve.budget, 1);
  let ylo = 0;
  let yhi = 0;
  for (const [, best, mean] of pts) {
    yhi = Math.max(yhi, best, mean);
    ylo = Math.min(ylo, best, mean);
  }
  if (yhi - ylo < 1e-9) yhi = ylo + 1;
  yhi += (yhi - ylo) * 0.05;
  const x = (e) => left + ((W - left - right) * e) / xmax;
  const y = (f) => top + ((H - top - bottom) * (yhi - f)) / (yhi - ylo);
  const add = (tag, attrs, text) => {
    const e = document.createElementNS(SVG, tag);
    for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
    if (text !== undefined) e.textContent = text;
    svg.appendChild(e);
    return e;
  };
  for (const t of ticks(ylo, yhi, 5)) {
    add("line", { x1: left, x2: W - right, y1: y(t), y2: y(t), stroke: "#e4e4e4" });
    add("text", { x: left - 6, y: y(t) + 4, "text-anchor": "end", "font-size": 11, fill: "#555" }, String(t));
  }
  for (const t of ticks(0, xmax, 6)) {
    add("line", { x1: x(t), x2: x(t), y1: H - bottom, y2: H - bottom + 4, stroke: "#888" });
    add("text", { x: x(t), y: H - bottom + 16, "text-anchor": "middle", "font-size": 11, fill: "#555" }, String(t));
  }
  add("line", { x1: left, x2: W - right, y1: H - bottom, y2: H - bottom, stroke: "#888" });
  add("line", { x1: left, x2: left, y1: top, y2: H - bottom, stroke: "#888" });
  add("text", { x: (left + W - right) / 2, y: H - 6, "text-anchor": "middle", "font-size": 12 }, "evaluations");
  add("text", { x: 14, y: (top + H - bottom) / 2, "text-anchor": "middle", "font-size": 12, transform: "rotate(-90 14 " + (top + H - bottom) / 2 + ")" }, "fitness");
  const line = (k, colour, id) =>
    add("polyline", {
      id,
      points: pts.map((p) => x(p[0]).toFixed(1) + "," + y(p[k]).toFixed(1)).join(" "),
      fill: "none",
      stroke: colour,
      "stroke-width": 2,
    });
  line(2, "#d08c1f", "mean-line");
  line(1, "#2f6f45", "best-line");
  svg.dataset.points = String(pts.length);
  const box = svg.getBoundingClientRect();
  document.body.dataset.chartBox = [box.left, box.top, box.width, box.height].map(Math.round).join(",");
}

function renderSelected(run, curve) {
  $("selected-title").textContent = "Fitness: " + run.name;
  const last = curve.points[curve.points.length - 1];
  const facts = [
    ["status", run.status],
    ["evaluations", run.evaluations + " of " + run.budget],
    ["rounds", String(run.rounds)],
    ["best", fixed(run.best_fitness, 4) + (run.best_evaluation !== null ? " (evaluation " + run.best_evaluation + ")" : "")],
    ["mean now", last ? fixed(last[2], 4) : "–"],
    ["evaluations/s", run.status === "running" ? fixed(run.evaluations_per_second, 1) : "–"],
    ["time left", clock(run.eta_seconds)],
  ];
  const box = $("facts");
  box.replaceChildren();
  for (const [k, v] of facts) {
    const span = el("span");
    span.append(el("b", k + ": "), v);
    box.appendChild(span);
  }
}

function updateRobot(run) {
  if (run.best_evaluation === null || run.evaluations === 0) return;
  const r = state.robot;
  const changed = r.name !== run.name || r.evaluation !== run.best_evaluation;
  const due = r.name !== run.name || run.status !== "running" || Date.now() - r.at >= ROBOT_EVERY_MS;
  if (!changed || !due) return;
  state.robot = { name: run.name, evaluation: run.best_evaluation, at: Date.now() };
  const frame = $("robot");
  // As tall as the animation's page (same origin: its size can be read).
  frame.onload = () => {
    const page = frame.contentDocument;
    if (page && page.body) frame.style.height = page.documentElement.scrollHeight + "px";
  };
  frame.src = "robot?run=" + encodeURIComponent(run.name) + "&evaluation=" + run.best_evaluation;
  $("robot-note").textContent = "Evaluation " + run.best_evaluation + ", simulated again here: drag to orbit, scroll to zoom.";
}

let timer = null;

async function poll() {
  if (timer !== null) clearTimeout(timer);
  try {
    const status = await getJSON("api/status");
    state.selected = pick(status.runs);
    renderRuns(status.runs);
    renderWorkers(status);
    const run = status.runs.find((r) => r.name === state.selected);
    if (run) {
      const curve = await updateCurve(run);
      drawChart(curve);
      renderSelected(run, curve);
      updateRobot(run);
    }
    $("banner").style.display = "none";
    document.body.dataset.status = "ok";
  } catch (e) {
    fail("cannot read the runs: " + e.message);
  }
  timer = setTimeout(poll, POLL_MS);
}

poll();
