// The episode player of `master animate`: the recorded episode (JSON in
// the page) drawn on a canvas, box by box, with an orthographic camera
// that orbits the robot. Written for these scenes (boxes, panels, a sun),
// so the page needs nothing from the network.
"use strict";
window.addEventListener("error", (e) => {
  document.body.dataset.status = "error: " + e.message;
});
(function () {
  const data = JSON.parse(document.getElementById("episode").textContent);
  const canvas = document.getElementById("view");
  const ctx = canvas.getContext("2d");
  const slider = document.getElementById("time");
  const play = document.getElementById("play");
  const readout = document.getElementById("readout");
  const steps = data.steps;
  const robotBoxes = steps.length ? steps[0].boxes.length : 0;
  slider.max = String(Math.max(steps.length - 1, 0));
  document.getElementById("about").textContent =
    `${data.environment} environment, ${data.episode_seconds} s, energy cost ${data.energy_cost}; ` +
    `fitness ${data.evaluation.fitness.toFixed(4)} (${data.evaluation.status.status ?? "ok"})`;

  // The camera: looking at `target` from azimuth `az` (from −y toward +x)
  // and elevation `el`; `zoom` scales the fitted view.
  let az = Math.PI / 6, el = Math.PI / 6, zoom = 1;
  const sub = (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
  const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
  const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
  const norm = (a) => { const l = Math.hypot(a[0], a[1], a[2]) || 1; return [a[0] / l, a[1] / l, a[2] / l]; };
  function basis() {
    const eye = [Math.sin(az) * Math.cos(el), -Math.cos(az) * Math.cos(el), Math.sin(el)];
    const forward = [-eye[0], -eye[1], -eye[2]];
    const right = norm(cross(forward, [0, 0, 1]));
    const up = cross(right, forward);
    return { forward, right, up };
  }
  // A point turned by the quaternion (w, x, y, z).
  function rotate(q, v) {
    const [w, x, y, z] = q;
    const t = [2 * (y * v[2] - z * v[1]), 2 * (z * v[0] - x * v[2]), 2 * (x * v[1] - y * v[0])];
    return [v[0] + w * t[0] + (y * t[2] - z * t[1]),
            v[1] + w * t[1] + (z * t[0] - x * t[2]),
            v[2] + w * t[2] + (x * t[1] - y * t[0])];
  }
  // The 6 faces of a box: corner indices, and the local outward normal.
  const FACES = [
    [[1, 3, 7, 5], [1, 0, 0]], [[0, 4, 6, 2], [-1, 0, 0]],
    [[2, 6, 7, 3], [0, 1, 0]], [[0, 1, 5, 4], [0, -1, 0]],
    [[4, 5, 7, 6], [0, 0, 1]], [[0, 2, 3, 1], [0, 0, -1]],
  ];
  function corners(half, placement) {
    const c = placement.slice(0, 3), q = placement.slice(3, 7), out = [];
    for (let i = 0; i < 8; i++) {
      const local = [(i & 1 ? 1 : -1) * half[0], (i & 2 ? 1 : -1) * half[1], (i & 4 ? 1 : -1) * half[2]];
      const r = rotate(q, local);
      out.push([c[0] + r[0], c[1] + r[1], c[2] + r[2]]);
    }
    return out;
  }
  function placements(k) {
    return steps.length ? steps[k].boxes.concat(data.obstacles) : data.obstacles;
  }
  // The floor: a square around everything the episode puts anywhere.
  let reach = 0.15;
  for (let k = 0; k < steps.length; k++) {
    placements(k).forEach((p, i) => {
      for (const c of corners(data.boxes[i].half, p)) reach = Math.max(reach, Math.abs(c[0]), Math.abs(c[1]));
    });
  }
  const floor = { half: [reach + 0.05, reach + 0.05, 0.001], colour: "#e1e1e1", panel: false, ghost: false };
  const floorPlacement = [0, 0, -0.001, 1, 0, 0, 0];

  // The view's fit: every box of every step, at this camera.
  let fit = null;
  function refit() {
    const b = basis();
    let x0 = Infinity, x1 = -Infinity, y0 = Infinity, y1 = -Infinity;
    const take = (p) => { const x = dot(p, b.right), y = dot(p, b.up); x0 = Math.min(x0, x); x1 = Math.max(x1, x); y0 = Math.min(y0, y); y1 = Math.max(y1, y); };
    corners(floor.half, floorPlacement).forEach(take);
    for (let k = 0; k < Math.max(steps.length, 1); k++) {
      placements(k).forEach((p, i) => corners(data.boxes[i].half, p).forEach(take));
    }
    const margin = 40;
    const scale = Math.min((canvas.width - 2 * margin) / (x1 - x0), (canvas.height - 2 * margin) / (y1 - y0));
    fit = { b, scale, cx: (x0 + x1) / 2, cy: (y0 + y1) / 2 };
  }
  function toPx(p) {
    const s = fit.scale * zoom;
    return [canvas.width / 2 + (dot(p, fit.b.right) - fit.cx) * s, canvas.height / 2 - (dot(p, fit.b.up) - fit.cy) * s];
  }
  const LIGHT = norm([0.3, -0.5, 0.8]);
  function shade(hex, n) {
    const k = 0.55 + 0.45 * Math.max(0, dot(n, LIGHT));
    const v = parseInt(hex.slice(1), 16);
    const c = [(v >> 16) & 255, (v >> 8) & 255, v & 255].map((x) => Math.round(x * k));
    return `rgb(${c[0]},${c[1]},${c[2]})`;
  }
  function drawBox(box, placement) {
    const b = fit.b, q = placement.slice(3, 7), cs = corners(box.half, placement);
    for (const [idx, local] of FACES) {
      const n = rotate(q, local);
      if (dot(n, b.forward) >= -1e-9) continue;
      const pts = idx.map((i) => toPx(cs[i]));
      ctx.beginPath();
      ctx.moveTo(pts[0][0], pts[0][1]);
      for (const p of pts.slice(1)) ctx.lineTo(p[0], p[1]);
      ctx.closePath();
      ctx.globalAlpha = box.ghost ? 0.45 : 1;
      ctx.fillStyle = shade(box.colour, n);
      ctx.fill();
      ctx.globalAlpha = 1;
      ctx.strokeStyle = "#2b2b2b";
      ctx.lineWidth = 0.8;
      ctx.stroke();
      if (box.panel && local[2] === 1) {
        // Solar cells, so a panel reads as one at a glance.
        ctx.strokeStyle = "#8fa6c9";
        ctx.lineWidth = 0.7;
        const lerp = (a, c, t) => [a[0] + (c[0] - a[0]) * t, a[1] + (c[1] - a[1]) * t];
        for (const t of [0.25, 0.5, 0.75]) {
          const p = lerp(pts[0], pts[1], t), r = lerp(pts[3], pts[2], t);
          ctx.beginPath(); ctx.moveTo(p[0], p[1]); ctx.lineTo(r[0], r[1]); ctx.stroke();
        }
        for (const t of [1 / 3, 2 / 3]) {
          const p = lerp(pts[0], pts[3], t), r = lerp(pts[1], pts[2], t);
          ctx.beginPath(); ctx.moveTo(p[0], p[1]); ctx.lineTo(r[0], r[1]); ctx.stroke();
        }
      }
    }
  }
  function drawSun(position) {
    let [x, y] = toPx(position);
    const edge = 24;
    x = Math.min(Math.max(x, edge), canvas.width - edge);
    y = Math.min(Math.max(y, edge), canvas.height - edge);
    ctx.fillStyle = "#ffc400";
    ctx.strokeStyle = "#ffc400";
    ctx.lineWidth = 3;
    for (let i = 0; i < 8; i++) {
      const a = (i * Math.PI) / 4;
      ctx.beginPath();
      ctx.moveTo(x + 15 * Math.cos(a), y + 15 * Math.sin(a));
      ctx.lineTo(x + 22 * Math.cos(a), y + 22 * Math.sin(a));
      ctx.stroke();
    }
    ctx.beginPath(); ctx.arc(x, y, 11, 0, 2 * Math.PI); ctx.fill();
  }
  let k = 0;
  function draw() {
    ctx.fillStyle = "#fff";
    ctx.fillRect(0, 0, canvas.width, canvas.height);
    drawBox(floor, floorPlacement);
    const b = fit.b;
    const items = placements(k).map((p, i) => ({ box: data.boxes[i], p, depth: dot(p.slice(0, 3), b.forward) }));
    items.sort((a, c) => c.depth - a.depth);
    for (const it of items) drawBox(it.box, it.p);
    if (steps.length) {
      const s = steps[k];
      drawSun(s.light_position);
      readout.textContent = `t = ${s.t.toFixed(2)} s · light ${s.light.toFixed(3)} · energy ${s.energy.toFixed(3)} rad · fitness so far ${s.fitness.toFixed(3)}`;
    } else {
      readout.textContent = "no steps recorded";
    }
    slider.value = String(k);
  }

  // Playback: real time, looping; the slider seeks and pauses.
  let playing = true, startedAt = performance.now(), startStep = 0;
  const hash = /t=([0-9.]+)/.exec(location.hash);
  if (hash) {
    playing = false;
    k = Math.min(Math.round(parseFloat(hash[1]) / data.control_period), Math.max(steps.length - 1, 0));
  }
  play.textContent = playing ? "Pause" : "Play";
  function tick(now) {
    if (playing && steps.length) {
      const elapsed = (now - startedAt) / 1000;
      k = (startStep + Math.floor(elapsed / data.control_period)) % steps.length;
      draw();
    }
    requestAnimationFrame(tick);
  }
  play.addEventListener("click", () => {
    playing = !playing;
    play.textContent = playing ? "Pause" : "Play";
    startedAt = performance.now();
    startStep = k;
  });
  slider.addEventListener("input", () => {
    playing = false;
    play.textContent = "Play";
    k = parseInt(slider.value, 10);
    draw();
  });
  // Orbit with a drag, zoom with the wheel.
  let drag = null;
  canvas.addEventListener("pointerdown", (e) => { drag = [e.clientX, e.clientY, az, el]; canvas.setPointerCapture(e.pointerId); });
  canvas.addEventListener("pointerup", () => { drag = null; });
  canvas.addEventListener("pointermove", (e) => {
    if (!drag) return;
    az = drag[2] + (e.clientX - drag[0]) * 0.01;
    el = Math.min(Math.max(drag[3] + (e.clientY - drag[1]) * 0.01, -0.2), 1.5);
    refit();
    draw();
  });
  canvas.addEventListener("wheel", (e) => {
    e.preventDefault();
    zoom = Math.min(Math.max(zoom * Math.exp(-e.deltaY * 0.001), 0.2), 8);
    draw();
  }, { passive: false });
  refit();
  draw();
  document.body.dataset.status = "ok";
  requestAnimationFrame(tick);
})();
