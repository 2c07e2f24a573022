// The replay page of hppo-uav (hppo_uav/viz/replay.py inlines this file): plays recorded flights on a
// canvas. Plain JavaScript, no libraries; everything it draws comes from the JSON in #replay-data.
// window.replay exposes the state for tests: step, playing, visible, focus, drawn (what the map shows now).
"use strict";
(function () {
  const D = JSON.parse(document.getElementById("replay-data").textContent);
  const F = D.flights;
  const MAX = D.max_steps;
  const TERM_COLORS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd"];
  const EVENT_WORDS = { arrival: "arrival", collision: "collision", out_of_bounds: "out of bounds",
                        timeout: "timeout", none: "in flight" };
  const $ = (id) => document.getElementById(id);

  const state = {
    step: 0, playing: false, speed: 20, ended: false, focus: 0,
    visible: F.map(() => true),
    show: { rays: true, subgoal: true, plan: true, tracks: true },
    drawn: [], history: [], ready: false,
  };

  // -- geometry of the map ----------------------------------------------------------------------
  const L = D.arena_m[0], W = D.arena_m[1];
  const PAD = 0.02 * Math.max(L, W);
  const M = { left: 50, right: 12, top: 18, bottom: 34 };  // margins for the axes, CSS px
  let mapW = 700, mapH = 500, scale = 1, dpr = 1;

  function layout() {
    dpr = window.devicePixelRatio || 1;
    const avail = Math.max(440, Math.min(920, window.innerWidth - 400));
    scale = (avail - M.left - M.right) / (L + 2 * PAD);
    mapW = Math.round(avail);
    mapH = Math.round((W + 2 * PAD) * scale + M.top + M.bottom);
    for (const [c, w, h] of [[$("map"), mapW, mapH], [$("plots"), mapW, PLOT_H * PLOTS.length + 20]]) {
      c.style.width = w + "px"; c.style.height = h + "px";
      c.width = Math.round(w * dpr); c.height = Math.round(h * dpr);
    }
    plotCache = null;
  }
  const px = (x) => M.left + (x + PAD) * scale;
  const py = (y) => M.top + (W + PAD - y) * scale;

  const at = (f, t) => Math.min(t, f.steps);  // a flight rests at its last state once it has ended

  function threatXY(k, t) {  // k-th threat: static from start_xy, moving from its track
    const th = D.threats;
    if (!th.moving[k]) return th.start_xy[k];
    const track = th.tracks[movingIndex[k]];
    const n = track.length / 2 - 1;
    const s = Math.min(t, n);
    return [track[2 * s], track[2 * s + 1]];
  }
  const movingIndex = {};
  D.threats.moving.forEach((m, k) => { if (m) movingIndex[k] = Object.keys(movingIndex).length; });

  // -- drawing helpers --------------------------------------------------------------------------
  function star(ctx, x, y, r) {
    ctx.beginPath();
    for (let j = 0; j < 10; j++) {
      const a = -Math.PI / 2 + j * Math.PI / 5, rr = j % 2 ? r * 0.45 : r;
      ctx.lineTo(x + rr * Math.cos(a), y + rr * Math.sin(a));
    }
    ctx.closePath();
  }
  function arrow(ctx, x, y, heading, size) {  // heading in world radians (y up), canvas y down
    const c = Math.cos(heading), s = -Math.sin(heading);
    const pts = [[0.9, 0], [-0.7, 0.55], [-0.35, 0], [-0.7, -0.55]];
    ctx.beginPath();
    pts.forEach(([u, v], j) => {
      const X = x + size * (u * c - v * s), Y = y + size * (u * s + v * c);
      j ? ctx.lineTo(X, Y) : ctx.moveTo(X, Y);
    });
    ctx.closePath();
  }
  function niceStep(span, n) {
    const raw = span / Math.max(1, n), p = Math.pow(10, Math.floor(Math.log10(raw)));
    const m = raw / p;
    return (m < 1.5 ? 1 : m < 3.5 ? 2 : m < 7.5 ? 5 : 10) * p;
  }

  // -- the map ----------------------------------------------------------------------------------
  function drawMap(t) {
    const c = $("map"), ctx = c.getContext("2d");
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.clearRect(0, 0, mapW, mapH);
    ctx.fillStyle = "#fff"; ctx.fillRect(0, 0, mapW, mapH);
    const x0 = px(0), y0 = py(W), aw = L * scale, ah = W * scale;
    ctx.fillStyle = "#fbfbfc"; ctx.fillRect(x0, y0, aw, ah);
    // axes and grid
    ctx.font = "11px system-ui, sans-serif"; ctx.fillStyle = "#555"; ctx.strokeStyle = "#ececec"; ctx.lineWidth = 1;
    const step = niceStep(Math.max(L, W), 8);
    ctx.textAlign = "center"; ctx.textBaseline = "top";
    for (let x = 0; x <= L + 1e-9; x += step) {
      ctx.beginPath(); ctx.moveTo(px(x), y0); ctx.lineTo(px(x), y0 + ah); ctx.stroke();
      ctx.fillText(String(Math.round(x)), px(x), py(-PAD) + 3);
    }
    ctx.textAlign = "right"; ctx.textBaseline = "middle";
    for (let y = 0; y <= W + 1e-9; y += step) {
      ctx.beginPath(); ctx.moveTo(x0, py(y)); ctx.lineTo(x0 + aw, py(y)); ctx.stroke();
      ctx.fillText(String(Math.round(y)), px(-PAD) - 4, py(y));
    }
    ctx.textAlign = "center"; ctx.textBaseline = "alphabetic";
    ctx.fillText("x (m)", px(L / 2), mapH - 4);
    ctx.save(); ctx.translate(12, py(W / 2)); ctx.rotate(-Math.PI / 2); ctx.fillText("y (m)", 0, 0); ctx.restore();

    ctx.save();
    ctx.beginPath(); ctx.rect(x0, y0, aw, ah); ctx.clip();  // threats outside the arena play no role
    const th = D.threats, C = D.colors;
    th.radius_m.forEach((r, k) => {
      if (th.moving[k]) return;
      const [x, y] = th.start_xy[k];
      ctx.beginPath(); ctx.arc(px(x), py(y), r * scale, 0, 2 * Math.PI);
      ctx.globalAlpha = 0.9; ctx.fillStyle = C.static; ctx.fill(); ctx.globalAlpha = 1;
      ctx.strokeStyle = C.static_edge; ctx.lineWidth = 1; ctx.stroke();
    });
    th.radius_m.forEach((r, k) => {
      if (!th.moving[k]) return;
      const [sx, sy] = th.start_xy[k];
      ctx.setLineDash([4, 4]); ctx.strokeStyle = C.moving_edge; ctx.globalAlpha = 0.6; ctx.lineWidth = 1;
      ctx.beginPath(); ctx.arc(px(sx), py(sy), r * scale, 0, 2 * Math.PI); ctx.stroke();
      ctx.setLineDash([]); ctx.globalAlpha = 1;
      if (state.show.tracks) {
        const track = th.tracks[movingIndex[k]], n = Math.min(t, track.length / 2 - 1);
        ctx.beginPath();
        for (let s = 0; s <= n; s++) {
          const X = px(track[2 * s]), Y = py(track[2 * s + 1]);
          s ? ctx.lineTo(X, Y) : ctx.moveTo(X, Y);
        }
        ctx.strokeStyle = C.moving; ctx.lineWidth = 1.2; ctx.stroke();
      }
      const [x, y] = threatXY(k, t);
      ctx.beginPath(); ctx.arc(px(x), py(y), r * scale, 0, 2 * Math.PI);
      ctx.globalAlpha = 0.85; ctx.fillStyle = C.moving; ctx.fill(); ctx.globalAlpha = 1;
      ctx.strokeStyle = C.moving_edge; ctx.lineWidth = 1; ctx.stroke();
    });
    ctx.restore();
    ctx.strokeStyle = "#000"; ctx.lineWidth = 1.4; ctx.strokeRect(x0, y0, aw, ah);

    // target and start
    const [tx, ty] = D.target_xy;
    ctx.setLineDash([5, 4]); ctx.strokeStyle = C.target; ctx.lineWidth = 1.2;
    ctx.beginPath(); ctx.arc(px(tx), py(ty), D.arrival_radius_m * scale, 0, 2 * Math.PI); ctx.stroke();
    ctx.setLineDash([]);
    star(ctx, px(tx), py(ty), 9); ctx.fillStyle = C.target; ctx.fill(); ctx.strokeStyle = "#fff"; ctx.stroke();
    const [s0x, s0y] = D.start_xy;
    ctx.beginPath(); ctx.moveTo(px(s0x), py(s0y) - 8); ctx.lineTo(px(s0x) - 7, py(s0y) + 5);
    ctx.lineTo(px(s0x) + 7, py(s0y) + 5); ctx.closePath();
    ctx.fillStyle = C.start; ctx.fill(); ctx.strokeStyle = "#000"; ctx.lineWidth = 0.8; ctx.stroke();

    const order = F.map((_, i) => i).filter((i) => state.visible[i] && i !== state.focus);
    if (state.visible[state.focus]) order.push(state.focus);  // the focused flight on top
    // plans (the planner's whole planned path, dashed, ahead of the UAV)
    for (const i of order) {
      const f = F[i];
      if (!state.show.plan || !f.plan || !f.plan.found) continue;
      const s = at(f, t);
      ctx.beginPath();
      for (let j = s; j <= f.steps; j++) j === s ? ctx.moveTo(px(f.x[j]), py(f.y[j])) : ctx.lineTo(px(f.x[j]), py(f.y[j]));
      ctx.setLineDash([2, 4]); ctx.strokeStyle = f.color; ctx.globalAlpha = 0.7; ctx.lineWidth = 1.6; ctx.stroke();
      ctx.setLineDash([]); ctx.globalAlpha = 1;
    }
    // paths so far
    for (const i of order) {
      const f = F[i], s = at(f, t);
      ctx.beginPath();
      for (let j = 0; j <= s; j++) j ? ctx.lineTo(px(f.x[j]), py(f.y[j])) : ctx.moveTo(px(f.x[j]), py(f.y[j]));
      ctx.strokeStyle = f.color; ctx.lineWidth = i === state.focus ? 2.4 : 1.6; ctx.lineJoin = "round";
      ctx.globalAlpha = i === state.focus ? 1 : 0.8; ctx.stroke(); ctx.globalAlpha = 1;
    }
    // the focused flight's rays and sub-goal
    const fi = state.focus, ff = F[fi];
    if (state.visible[fi]) {
      const s = at(ff, t), ux = ff.x[s], uy = ff.y[s], b = ff.heading[s];
      if (state.show.rays && ff.rays) {
        const R = ff.rays.range_m, fr = ff.rays.fractions[s];
        ctx.font = "10px system-ui, sans-serif"; ctx.textAlign = "center"; ctx.textBaseline = "middle";
        ff.rays.offsets_rad.forEach((off, r) => {
          const a = b + off, hit = fr[r] < 0.999, d = fr[r] * R;
          const ex = ux + d * Math.cos(a), ey = uy + d * Math.sin(a);
          ctx.beginPath(); ctx.moveTo(px(ux), py(uy)); ctx.lineTo(px(ex), py(ey));
          ctx.strokeStyle = hit ? "rgba(200,30,30,0.85)" : "rgba(90,90,90,0.35)"; ctx.lineWidth = hit ? 1.3 : 1;
          if (!hit) ctx.setLineDash([3, 3]);
          ctx.stroke(); ctx.setLineDash([]);
          if (hit) {
            ctx.beginPath(); ctx.arc(px(ex), py(ey), 2.8, 0, 2 * Math.PI); ctx.fillStyle = "#c81e1e"; ctx.fill();
            const lx = px(ux + (d + 14 / scale) * Math.cos(a)), ly = py(uy + (d + 14 / scale) * Math.sin(a));
            ctx.fillStyle = "rgba(255,255,255,0.8)"; ctx.fillRect(lx - 14, ly - 6, 28, 12);
            ctx.fillStyle = "#8b0000"; ctx.fillText(Math.round(d) + " m", lx, ly);
          }
        });
      }
      if (state.show.subgoal && ff.subgoal && ff.steps > 0) {
        const j = Math.min(s, ff.steps - 1), gx = ff.subgoal.x[j], gy = ff.subgoal.y[j];
        ctx.beginPath(); ctx.moveTo(px(ux), py(uy)); ctx.lineTo(px(gx), py(gy));
        ctx.setLineDash([6, 3]); ctx.strokeStyle = ff.color; ctx.lineWidth = 1.2; ctx.stroke(); ctx.setLineDash([]);
        const G = px(gx), H = py(gy);
        ctx.beginPath(); ctx.moveTo(G, H - 7); ctx.lineTo(G + 7, H); ctx.lineTo(G, H + 7); ctx.lineTo(G - 7, H);
        ctx.closePath(); ctx.fillStyle = "#fff"; ctx.fill(); ctx.strokeStyle = ff.color; ctx.lineWidth = 2; ctx.stroke();
        ctx.font = "11px system-ui, sans-serif"; ctx.fillStyle = ff.color; ctx.textBaseline = "middle";
        const word = "sub-goal " + (ff.subgoal.step[j] + 1) + "/" + ff.subgoal.interval;
        const right = G + 10 + ctx.measureText(word).width < mapW - 2;  // keep the label on the canvas
        ctx.textAlign = right ? "left" : "right";
        ctx.fillText(word, right ? G + 10 : G - 10, H);
      }
    }
    // the UAVs, and how each flight ended
    state.drawn = F.map((f, i) => {
      const s = at(f, t);
      return { label: f.label, step: s, x_m: f.x[s], y_m: f.y[s], px: px(f.x[s]), py: py(f.y[s]),
               visible: state.visible[i], ended: t >= f.steps };
    });
    for (const i of order) {
      const f = F[i], d = state.drawn[i];
      if (d.ended && f.event !== "none" && f.event !== "arrival") {  // a ring where it went wrong
        ctx.beginPath(); ctx.arc(d.px, d.py, 11, 0, 2 * Math.PI);
        ctx.strokeStyle = "#b00000"; ctx.lineWidth = 1.5; ctx.stroke();
      }
      arrow(ctx, d.px, d.py, f.heading[d.step], i === state.focus ? 11 : 9);
      ctx.fillStyle = f.color; ctx.fill(); ctx.strokeStyle = "#000"; ctx.lineWidth = 0.8; ctx.stroke();
    }
    const placed = [];  // the ending labels drawn so far: [x, baseline y, width]
    for (const i of order) {
      const f = F[i], d = state.drawn[i];
      if (!d.ended || f.event === "none") continue;
      ctx.font = "bold 11px system-ui, sans-serif"; ctx.textAlign = "left"; ctx.textBaseline = "bottom";
      const word = EVENT_WORDS[f.event] || f.event, w = ctx.measureText(word).width;
      let lx = d.px + 11, ly = d.py - 8;
      if (lx + w > mapW - 4) lx = d.px - 11 - w;
      if (ly < 14) ly = d.py + 22;
      // Flights that ended in the same place (all arrivals do): stack their labels.
      while (placed.some(([x, y, pw]) => lx < x + pw && x < lx + w && Math.abs(ly - y) < 14)) ly += 14;
      placed.push([lx, ly, w]);
      ctx.fillStyle = "rgba(255,255,255,0.85)"; ctx.fillRect(lx - 2, ly - 13, w + 4, 14);
      ctx.fillStyle = f.color; ctx.fillRect(lx - 2, ly - 13, 3, 14);  // whose ending it is
      ctx.fillStyle = f.event === "arrival" ? "#1b7a1b" : "#b00000"; ctx.fillText(word, lx + 3, ly);
    }
  }

  // -- the plots under the map ------------------------------------------------------------------
  const PLOT_H = 128;
  const PLOTS = [
    { key: "speed", label: "speed (m/s)", per: "state" },
    { key: "turn_deg_s", label: "turn rate (deg/s)", per: "step" },
    { key: "terms", label: "reward terms, weighted, of the focused flight (symmetric log scale)", per: "step" },
    { key: "return", label: "cumulative return", per: "state" },
  ];
  const PM = { left: 50, right: 12, top: 18, bottom: 14 };
  let plotCache = null;
  const symlog = (v) => Math.sign(v) * Math.log10(1 + Math.abs(v) / 0.01);
  const unsymlog = (u) => Math.sign(u) * 0.01 * (Math.pow(10, Math.abs(u)) - 1);

  function seriesOf(p) {  // [{values, color, label}] of one plot
    if (p.key === "terms") {
      const f = F[state.focus];
      if (!f.terms || !state.visible[state.focus]) return [];
      return f.terms.map((row, j) => ({ values: row.map(symlog), color: TERM_COLORS[j], label: D.term_labels[j],
                                        raw: row }));
    }
    return F.map((f, i) => ({ values: f[p.key], color: f.color, label: f.label, i }))
            .filter((s) => state.visible[s.i]);
  }

  function plotBox(j) {
    return { x: PM.left, y: j * PLOT_H + PM.top, w: mapW - PM.left - PM.right, h: PLOT_H - PM.top - PM.bottom };
  }
  const plotX = (box, t) => box.x + (MAX > 0 ? t / MAX : 0) * box.w;

  function renderPlots() {
    const off = document.createElement("canvas");
    off.width = $("plots").width; off.height = $("plots").height;
    const ctx = off.getContext("2d");
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.fillStyle = "#fff"; ctx.fillRect(0, 0, mapW, PLOT_H * PLOTS.length + 20);
    const ranges = [];
    PLOTS.forEach((p, j) => {
      const box = plotBox(j), series = seriesOf(p);
      let lo = Infinity, hi = -Infinity;
      for (const s of series) for (const v of s.values) if (v !== null) { lo = Math.min(lo, v); hi = Math.max(hi, v); }
      if (!isFinite(lo)) { lo = 0; hi = 1; }
      if (p.key === "terms") { const m = Math.max(Math.abs(lo), Math.abs(hi), 1); lo = -m; hi = m; }
      if (hi - lo < 1e-9) { lo -= 1; hi += 1; }
      const padv = 0.06 * (hi - lo); lo -= padv; hi += padv;
      ranges.push([lo, hi]);
      const Y = (v) => box.y + box.h - (v - lo) / (hi - lo) * box.h;
      ctx.fillStyle = "#fbfbfc"; ctx.fillRect(box.x, box.y, box.w, box.h);
      ctx.strokeStyle = "#ececec"; ctx.lineWidth = 1; ctx.font = "10px system-ui, sans-serif"; ctx.fillStyle = "#555";
      ctx.textAlign = "right"; ctx.textBaseline = "middle";
      if (p.key === "terms") {
        for (const v of [-100, -10, -1, 0, 1, 10, 100]) {
          const u = symlog(v);
          if (u < lo || u > hi) continue;
          ctx.beginPath(); ctx.moveTo(box.x, Y(u)); ctx.lineTo(box.x + box.w, Y(u)); ctx.stroke();
          ctx.fillText(String(v), box.x - 4, Y(u));
        }
      } else {
        const st = niceStep(hi - lo, 4);
        for (let v = Math.ceil(lo / st) * st; v <= hi; v += st) {
          ctx.beginPath(); ctx.moveTo(box.x, Y(v)); ctx.lineTo(box.x + box.w, Y(v)); ctx.stroke();
          ctx.fillText(String(Math.round(v * 1000) / 1000), box.x - 4, Y(v));
        }
      }
      ctx.textAlign = "center"; ctx.textBaseline = "top";
      const xs = niceStep(MAX || 1, 10);
      for (let t = 0; t <= MAX; t += xs) {
        ctx.beginPath(); ctx.moveTo(plotX(box, t), box.y); ctx.lineTo(plotX(box, t), box.y + box.h); ctx.stroke();
        ctx.fillText(String(t), plotX(box, t), box.y + box.h + 1);
      }
      ctx.strokeStyle = "#999"; ctx.strokeRect(box.x, box.y, box.w, box.h);
      ctx.font = "600 11px system-ui, sans-serif"; ctx.fillStyle = "#333"; ctx.textAlign = "left";
      ctx.textBaseline = "bottom"; ctx.fillText(p.label, box.x, box.y - 3);
      // lines: per-state series start at step 0, per-step ones at step 1 (the step that earned it)
      const first = p.per === "state" ? 0 : 1;
      for (const s of series) {
        ctx.beginPath();
        s.values.forEach((v, k) => {
          const X = plotX(box, k + first), YY = Y(v);
          k ? ctx.lineTo(X, YY) : ctx.moveTo(X, YY);
        });
        ctx.strokeStyle = s.color; ctx.lineWidth = 1.3; ctx.stroke();
      }
      // legend, right-aligned on the title line
      ctx.font = "10px system-ui, sans-serif"; ctx.textBaseline = "bottom"; ctx.textAlign = "left";
      const items = p.key === "terms" ? series.map((s) => [s.label.split(" ")[0], s.color]) : [];
      let lx = box.x + box.w;
      for (const [name, col] of items.reverse()) {
        const w = ctx.measureText(name).width;
        lx -= w + 22;
        ctx.fillStyle = col; ctx.fillRect(lx, box.y - 9, 12, 3);
        ctx.fillStyle = "#333"; ctx.fillText(name, lx + 15, box.y - 3);
      }
    });
    ctx.font = "11px system-ui, sans-serif"; ctx.fillStyle = "#555"; ctx.textAlign = "center";
    ctx.textBaseline = "bottom"; ctx.fillText("step", PM.left + (mapW - PM.left - PM.right) / 2, PLOT_H * PLOTS.length + 16);
    plotCache = { canvas: off, ranges };
  }

  function drawPlots(t) {
    if (!plotCache) renderPlots();
    const c = $("plots"), ctx = c.getContext("2d");
    ctx.setTransform(1, 0, 0, 1, 0, 0);
    ctx.drawImage(plotCache.canvas, 0, 0);
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    PLOTS.forEach((p, j) => {
      const box = plotBox(j), [lo, hi] = plotCache.ranges[j];
      const Y = (v) => box.y + box.h - (v - lo) / (hi - lo) * box.h;
      const X = plotX(box, t);
      ctx.beginPath(); ctx.moveTo(X, box.y); ctx.lineTo(X, box.y + box.h);
      ctx.strokeStyle = "rgba(0,0,0,0.55)"; ctx.lineWidth = 1; ctx.stroke();
      const first = p.per === "state" ? 0 : 1;
      for (const s of seriesOf(p)) {
        const k = t - first;
        if (k < 0 || k >= s.values.length) continue;
        ctx.beginPath(); ctx.arc(X, Y(s.values[k]), 3, 0, 2 * Math.PI);
        ctx.fillStyle = s.color; ctx.fill(); ctx.strokeStyle = "#fff"; ctx.stroke();
      }
    });
  }

  // -- the panel --------------------------------------------------------------------------------
  const fmt = (v, d) => (v === null || v === undefined ? "–" : Number(v).toFixed(d));
  function outcome(f) {
    let text = (EVENT_WORDS[f.event] || f.event) + " after " + f.steps + " steps (" + fmt(f.time_s, 0) + " s), " +
               fmt(f.length_m, 0) + " m";
    if (f.plan) text += f.plan.found ? "; plan found in " + fmt(f.plan.compute_ms, 0) + " ms"
                                     : "; no plan found: flies straight on";
    return text;
  }
  function buildLegend() {
    const box = $("legend");
    F.forEach((f, i) => {
      const row = document.createElement("div");
      row.className = "flight";
      row.innerHTML = '<input type="checkbox" checked><span class="swatch"></span><span class="name"></span>' +
                      '<span></span><span></span><span class="outcome"></span><span></span><span></span>' +
                      '<label class="focus"><input type="radio" name="focus"> focus</label>';
      const [check] = row.getElementsByTagName("input");
      check.id = "show-flight-" + i;
      check.addEventListener("change", () => setVisible(i, check.checked));
      row.querySelector(".swatch").style.background = f.color;
      row.querySelector(".name").textContent = f.label;
      row.querySelector(".outcome").textContent = outcome(f);
      const radio = row.querySelector(".focus input");
      radio.id = "focus-flight-" + i; radio.checked = i === state.focus;
      radio.addEventListener("change", () => { if (radio.checked) setFocus(i); });
      box.appendChild(row);
    });
  }
  function buildKey() {
    const C = D.colors, items = [
      ["static threat", (c) => { c.beginPath(); c.arc(10, 7, 6, 0, 7); c.fillStyle = C.static; c.fill(); c.strokeStyle = C.static_edge; c.stroke(); }],
      ["moving threat (dashed: where it started; line: its track)", (c) => { c.beginPath(); c.arc(10, 7, 6, 0, 7); c.fillStyle = C.moving; c.fill(); c.strokeStyle = C.moving_edge; c.stroke(); }],
      ["start", (c) => { c.beginPath(); c.moveTo(10, 1); c.lineTo(4, 12); c.lineTo(16, 12); c.closePath(); c.fillStyle = C.start; c.fill(); c.stroke(); }],
      ["target, in its arrival circle", (c) => { star(c, 10, 7, 6); c.fillStyle = C.target; c.fill(); }],
      ["ray that sees a threat (its range); dashed: sees nothing", (c) => { c.beginPath(); c.moveTo(1, 7); c.lineTo(19, 7); c.strokeStyle = "#c81e1e"; c.stroke(); }],
      ["H-PPO sub-goal (step in its interval / M)", (c) => { c.beginPath(); c.moveTo(10, 1); c.lineTo(16, 7); c.lineTo(10, 13); c.lineTo(4, 7); c.closePath(); c.strokeStyle = F[0].color; c.lineWidth = 2; c.stroke(); }],
      ["planner's plan ahead (dotted)", (c) => { c.setLineDash([2, 3]); c.beginPath(); c.moveTo(1, 7); c.lineTo(19, 7); c.lineWidth = 1.6; c.strokeStyle = "#555"; c.stroke(); }],
    ];
    for (const [label, draw] of items) {
      const cv = document.createElement("canvas");
      cv.width = 20 * dpr; cv.height = 14 * dpr;
      const c = cv.getContext("2d"); c.scale(dpr, dpr); draw(c);
      const span = document.createElement("span"); span.textContent = label;
      $("key").append(cv, span);
    }
  }
  function readout(t) {
    const f = F[state.focus], s = at(f, t), rows = [];
    $("readout-title").textContent = "At this step: " + f.label;
    rows.push(["position", fmt(f.x[s], 1) + ", " + fmt(f.y[s], 1) + " m"]);
    rows.push(["speed, heading", fmt(f.speed[s], 2) + " m/s, " + fmt(f.heading[s] * 180 / Math.PI, 1) + "°"]);
    if (s > 0) rows.push(["turn rate", fmt(f.turn_deg_s[s - 1], 1) + " °/s"]);
    if (f.rays) {
      const R = f.rays.range_m;
      rows.push(["rays (m; from ahead, anticlockwise; – sees nothing)",
                 f.rays.fractions[s].map((v) => (v >= 0.999 ? "–" : Math.round(v * R))).join(" ")]);
    }
    if (f.subgoal && f.steps > 0) {
      const j = Math.min(s, f.steps - 1);
      rows.push(["sub-goal", fmt(f.subgoal.x[j], 0) + ", " + fmt(f.subgoal.y[j], 0) + " m; step " +
                 (f.subgoal.step[j] + 1) + " of at most " + f.subgoal.interval]);
    }
    if (f.terms && s > 0) {
      rows.push(["reward of step " + s, fmt(f.reward[s - 1], 3)]);
      D.term_names.forEach((_, j) => rows.push(["  w·" + D.term_labels[j], fmt(f.terms[j][s - 1], 3)]));
    }
    rows.push(["return so far", fmt(f.return[s], 2)]);
    rows.push(["status", t >= f.steps ? '<span class="event">' + (EVENT_WORDS[f.event] || f.event) +
               "</span> at step " + f.steps : "in flight"]);
    $("readout").innerHTML = rows.map(([k, v]) => "<tr><td>" + k + "</td><td>" + v + "</td></tr>").join("");
  }

  // -- time -------------------------------------------------------------------------------------
  function draw() {
    const t = state.step;
    drawMap(t); drawPlots(t); readout(t);
    $("slider").value = String(t);
    $("clock").textContent = "step " + t + " / " + MAX + " · " + (t * D.dt_s).toFixed(0) + " s";
    $("play").innerHTML = state.playing ? "&#10074;&#10074; Pause" : "&#9654; Play";
  }
  // Every frame drawn while playing, as the map drew it (for tests: what a viewer saw).
  const remember = () => state.history.push({ step: state.step, xy: state.drawn.map((d) => [d.x_m, d.y_m]) });
  function setStep(t) {
    state.step = Math.max(0, Math.min(MAX, Math.round(t)));
    state.ended = state.step >= MAX;
    draw();
  }
  let last = null, carry = 0;
  function tick(now) {
    if (!state.playing) return;
    if (last !== null) {
      carry += (now - last) / 1000 * state.speed;
      const n = Math.floor(carry);
      if (n > 0) {
        carry -= n;
        state.step = Math.min(MAX, state.step + n);
        if (state.step >= MAX) { state.playing = false; state.ended = true; }
        draw(); remember();
      }
    }
    last = now;
    if (state.playing) requestAnimationFrame(tick);
  }
  function play() {
    if (state.playing) return;
    if (state.step >= MAX) state.step = 0;
    state.playing = true; state.ended = false; last = null; carry = 0; state.history = [];
    draw(); remember();
    requestAnimationFrame(tick);
  }
  function pause() { state.playing = false; draw(); }
  function setVisible(i, on) {
    state.visible[i] = !!on;
    $("show-flight-" + i).checked = !!on;
    plotCache = null; draw();
  }
  function setFocus(i) {
    state.focus = i;
    $("focus-flight-" + i).checked = true;
    plotCache = null; draw();
  }

  // -- wiring -----------------------------------------------------------------------------------
  $("title").textContent = D.title;
  $("subtitle").textContent = D.subtitle;
  $("slider").max = String(MAX);
  $("slider").addEventListener("input", () => { state.playing = false; setStep(Number($("slider").value)); });
  $("play").addEventListener("click", () => (state.playing ? pause() : play()));
  $("back").addEventListener("click", () => { state.playing = false; setStep(state.step - 1); });
  $("fwd").addEventListener("click", () => { state.playing = false; setStep(state.step + 1); });
  $("speed").addEventListener("change", () => { state.speed = Number($("speed").value); });
  for (const name of ["rays", "subgoal", "plan", "tracks"]) {
    $("show-" + name).addEventListener("change", () => { state.show[name] = $("show-" + name).checked; draw(); });
  }
  document.addEventListener("keydown", (e) => {
    if (["INPUT", "SELECT", "BUTTON"].includes(e.target.tagName)) return;  // those handle their own keys
    if (e.key === " ") { e.preventDefault(); state.playing ? pause() : play(); }
    else if (e.key === "ArrowRight") { state.playing = false; setStep(state.step + 1); }
    else if (e.key === "ArrowLeft") { state.playing = false; setStep(state.step - 1); }
    else if (e.key === "Home") setStep(0);
    else if (e.key === "End") { state.playing = false; setStep(MAX); }
  });
  function seek(e) {
    const r = $("plots").getBoundingClientRect(), box = plotBox(0);
    const t = ((e.clientX - r.left) - box.x) / box.w * MAX;
    state.playing = false; setStep(t);
  }
  $("plots").addEventListener("mousedown", (e) => { seek(e); $("plots").onmousemove = (m) => (m.buttons ? seek(m) : null); });
  window.addEventListener("resize", () => { layout(); draw(); });

  // #focus=N selects the focused flight (0 is the first); #step=T the starting step.
  const hash = new URLSearchParams(window.location.hash.slice(1));
  const wanted = Number(hash.get("focus"));
  if (Number.isInteger(wanted) && wanted >= 0 && wanted < F.length) state.focus = wanted;
  layout(); buildLegend(); buildKey();
  setStep(Number(hash.get("step")) || 0);
  state.ready = true;

  window.replay = {
    data: D, state,
    get step() { return state.step; }, get playing() { return state.playing; }, get ended() { return state.ended; },
    get drawn() { return state.drawn; }, get history() { return state.history; },
    get ready() { return state.ready; },
    setStep, play, pause, setVisible, setFocus,
    setSpeed(v) { state.speed = v; },
    mapPixel(x, y) { return [px(x), py(y)]; },
  };
})();
