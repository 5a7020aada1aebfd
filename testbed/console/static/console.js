// tfr-hil console page: view records from /ws (feed.py), rendered up to a cursor time.
// Live: the cursor follows the newest record. Replay: the scrub bar sets it.
"use strict";

const COMP = ["#d62728", "#2ca02c", "#1f77b4"];
const S = {
  meta: null, recs: [], T: 1.0, replay: false, cursor: Infinity, tmax: 0,
  dirty: true, plots: {}, dof: null, playing: null, Tknown: false,
};
const $ = (id) => document.getElementById(id);
const fmt = (x, d = 3) => (x === null || x === undefined || Number.isNaN(x)) ? "-" : Number(x).toFixed(d);

// ------------------------------------------------------------------ the feed
function connect() {
  const ws = new WebSocket(`ws://${location.host}/ws`);
  ws.onopen = () => setConn(S.replay ? "replay" : "live", "up");
  ws.onmessage = (ev) => {
    const m = JSON.parse(ev.data);
    if (m.type === "hello") {
      S.meta = m.meta; S.replay = m.meta.replay; S.recs = m.history;
      setConn(S.replay ? "replay" : "live", "up");
      setup();
    } else if (m.type === "recs") {
      for (const r of m.recs) S.recs.push(r);
    }
    S.dirty = true;
  };
  ws.onclose = () => {
    setConn(S.replay ? "replay (server gone)" : "disconnected", "down");
    if (!S.replay) setTimeout(connect, 2000);
  };
}

function setConn(text, cls) { const c = $("conn"); c.textContent = text; c.className = "conn " + cls; }

// ------------------------------------------------------------------ derived view at the cursor
function derive(tc) {
  const v = { truth: [], plan: null, state: null, solver: [], acks: [], glink: null, relay: null, clock: null,
              events: [], actions: [], health: {}, paused: false, isolatedFrom: {}, lastTs: 0 };
  for (const r of S.recs) {
    if (r.ts > tc) continue;
    v.lastTs = Math.max(v.lastTs, r.ts);
    switch (r.key) {
      case "tfr/plant/truth":
        if (!S.Tknown && r.k > 0 && r.t > 0) { S.T = r.t / r.k; S.Tknown = true; }
        v.truth.push(r); break;
      case "tfr/plant/clock": v.clock = r; break;
      case "tfr/gs/state": v.state = r; break;
      case "tfr/gs/plan": v.plan = r; break;
      case "tfr/gs/solver":
        v.solver.push(r);
        for (const id of r.mask || []) if (!(id in v.isolatedFrom)) v.isolatedFrom[id] = r.ts;
        break;
      case "tfr/gs/ack": v.acks.push(r); break;
      case "tfr/gs/link": v.glink = r; break;
      case "tfr/link/stats": v.relay = r; break;
      case "tfr/console/action": v.actions.push(r); break;
      case "tfr/plant/event":
        if (r.type === "paused") v.paused = !r.unchanged || v.paused;
        if (r.type === "resumed") v.paused = false;
        v.events.push(r); break;
      case "tfr/gs/event": case "tfr/gs/command": v.events.push(r); break;
      default:
        if (/health|fdi/i.test(r.key)) v.health[r.key] = r;
        else if (r.key.endsWith("/event")) v.events.push(r);
    }
  }
  return v;
}

// ------------------------------------------------------------------ plots (uPlot)
function makePlot(el, label, n, names, withGoal) {
  const series = [{ label: "t [s]" }];
  names.forEach((nm, i) => series.push({ label: nm, stroke: COMP[i], width: 1.5 }));
  names.forEach((nm, i) => series.push({ label: nm + " plan", stroke: COMP[i], dash: [6, 4], width: 1.2,
                                         spanGaps: true }));
  if (withGoal) names.forEach((nm, i) => series.push({ label: nm + " goal", stroke: COMP[i], dash: [1, 3],
                                                        width: 1, spanGaps: true }));
  const opts = {
    width: Math.max(300, el.clientWidth), height: 165, series,
    scales: { x: { time: false } }, cursor: { sync: { key: "tfr" } }, legend: { live: false },
    axes: [{ label: "t [s]", size: 34, labelSize: 14 }, { label, size: 52, labelSize: 14 }],
  };
  const data = [[0]]; for (let i = 1; i < series.length; i++) data.push([null]);
  return new uPlot(opts, data, el);
}

function plotData(v, field, n, withGoal) {
  const T = S.T;
  const K = Math.max(v.truth.length ? Math.round(v.truth[v.truth.length - 1].t / T) : 0,
                     v.plan ? v.plan.k_start + (v.plan[field].length - 1) * v.plan.step_periods : 0);
  const x = []; for (let k = 0; k <= K; k++) x.push(k * T);
  const cols = []; const nc = n * (withGoal ? 3 : 2);
  for (let i = 0; i < nc; i++) cols.push(new Array(K + 1).fill(null));
  for (const r of v.truth) {
    const k = Math.round(r.t / T);
    for (let i = 0; i < n; i++) cols[i][k] = r[field][i];
  }
  if (v.plan) {
    v.plan[field].forEach((p, j) => {
      const k = v.plan.k_start + j * v.plan.step_periods;
      if (k <= K) for (let i = 0; i < n; i++) cols[n + i][k] = p[i];
    });
  }
  if (withGoal && v.state && v.state.goal) {
    const g = v.state.goal[field];
    for (const k of [0, K]) for (let i = 0; i < n; i++) cols[2 * n + i][k] = g[i];
  }
  return [x, ...cols];
}

function ensurePlots(dof) {
  if (S.dof === dof) return;
  S.dof = dof;
  const six = dof === 6;
  const np = six ? 3 : 2, na = six ? 3 : 1;
  for (const id of ["plot-pos", "plot-att", "plot-rate"]) $(id).innerHTML = "";
  S.plots = {
    pos: [makePlot($("plot-pos"), "m", np, six ? ["x", "y", "z"] : ["x", "y"], true), "pos", np, true],
    att: [makePlot($("plot-att"), "deg", na, six ? ["roll", "pitch", "yaw"] : ["theta"], false), "att", na, false],
    rate: [makePlot($("plot-rate"), "deg/s", na, six ? ["wx", "wy", "wz"] : ["w"], false), "rate", na, false],
  };
}

// ------------------------------------------------------------------ canvases
function canvasCtx(c) {
  // the height attribute is the CSS height [px]; the bitmap is scaled by the pixel ratio
  const dpr = window.devicePixelRatio || 1;
  const w = c.clientWidth;
  if (!c._h) c._h = c.height;
  c.width = w * dpr; c.height = c._h * dpr; c.style.height = c._h + "px";
  const g = c.getContext("2d"); g.setTransform(dpr, 0, 0, dpr, 0, 0);
  return [g, w, c._h];
}

function drawRaster(v) {
  const [g, w, h] = canvasCtx($("raster"));
  g.clearRect(0, 0, w, h);
  const n = v.truth.length ? v.truth[0].on_times.length : 12;
  const K = Math.max(1, v.truth.length ? Math.round(v.truth[v.truth.length - 1].t / S.T) : 1);
  const left = 34, top = 4, bottom = 18, rh = (h - top - bottom) / n, cw = (w - left - 4) / K;
  const failedFrom = {};
  for (const r of v.truth) for (let i = 0; i < n; i++)
    if ((r.fault_mask >> i) & 1 && !(i + 1 in failedFrom)) failedFrom[i + 1] = Math.round(r.t / S.T) - 1;
  for (let i = 0; i < n; i++) {
    const y = top + i * rh, id = i + 1;
    if (id in failedFrom) {
      g.fillStyle = "rgba(179,38,30,0.22)";
      g.fillRect(left + Math.max(0, failedFrom[id]) * cw, y, (K - Math.max(0, failedFrom[id])) * cw, rh);
    }
    if (id in v.isolatedFrom) {
      const x0 = left + Math.max(0, v.isolatedFrom[id] / S.T) * cw;
      g.strokeStyle = "#c77a00"; g.lineWidth = 2;
      g.strokeRect(x0, y + 1, w - 4 - x0, rh - 2);
    }
    g.fillStyle = id in failedFrom ? "#b3261e" : "#1c2330";
    g.font = "11px system-ui"; g.textBaseline = "middle";
    g.fillText((id in v.isolatedFrom ? "\u2715" : "") + id, 4, y + rh / 2);
  }
  g.fillStyle = "#1f4e9c";
  for (const r of v.truth) {
    const k = Math.round(r.t / S.T) - 1;
    r.on_times.forEach((on, i) => {
      if (on > 0) { g.globalAlpha = Math.min(1, 0.25 + on / S.T * 3); g.fillRect(left + k * cw, top + i * rh + 2, Math.max(1, cw), rh - 4); }
    });
  }
  g.globalAlpha = 1; g.fillStyle = "#596273"; g.textBaseline = "top";
  for (let t = 0; t <= K * S.T; t += niceStep(K * S.T)) {
    const x = left + t / S.T * cw;
    if (x < w - 14) g.fillText(`${t}`, x, h - bottom + 4);
  }
}

function niceStep(span) { for (const s of [5, 10, 20, 50, 100, 200, 500]) if (span / s <= 10) return s; return 1000; }

function drawTraj(v) {
  const [g, w, h] = canvasCtx($("traj"));
  g.clearRect(0, 0, w, h);
  if (!v.truth.length) return;
  const six = v.truth[0].pos.length === 3;
  const views = six ? [[0, 1, "x-y"], [0, 2, "x-z"]] : [[0, 1, "x-y"]];
  const goal = v.state && v.state.goal ? v.state.goal.pos : null;
  const pts = v.truth.map((r) => r.pos).concat(v.plan ? v.plan.pos : []).concat(goal ? [goal] : []);
  const vw = w / views.length;
  views.forEach(([a, b, name], j) => {
    let lo = Math.min(...pts.map((p) => Math.min(p[a], p[b]))), hi = Math.max(...pts.map((p) => Math.max(p[a], p[b])));
    const pad = 0.1 * (hi - lo || 1); lo -= pad; hi += pad;
    const s = Math.min(vw - 20, h - 24) / (hi - lo), ox = j * vw + 14, oy = h - 16;
    const X = (p) => ox + (p[a] - lo) * s, Y = (p) => oy - (p[b] - lo) * s;
    g.strokeStyle = "#c9ced6"; g.strokeRect(ox, oy - (hi - lo) * s, (hi - lo) * s, (hi - lo) * s);
    g.fillStyle = "#596273"; g.font = "11px system-ui"; g.fillText(name, ox + 3, oy - (hi - lo) * s + 12);
    line(g, v.truth.map((r) => [X(r.pos), Y(r.pos)]), "#1c2330", []);
    if (v.plan) line(g, v.plan.pos.map((p) => [X(p), Y(p)]), "#d62728", [5, 4]);
    const cur = v.truth[v.truth.length - 1].pos;
    g.fillStyle = "#1f77b4"; g.beginPath(); g.arc(X(cur), Y(cur), 4, 0, 7); g.fill();
    if (goal) {
      g.strokeStyle = "#1f7a3a"; g.lineWidth = 2;
      for (const rad of [4, 8]) { g.beginPath(); g.arc(X(goal), Y(goal), rad, 0, 7); g.stroke(); }
      g.lineWidth = 1;
    }
  });
}

function line(g, xy, color, dash) {
  if (xy.length < 2) return;
  g.strokeStyle = color; g.setLineDash(dash); g.lineWidth = 1.5; g.beginPath();
  xy.forEach(([x, y], i) => (i ? g.lineTo(x, y) : g.moveTo(x, y))); g.stroke(); g.setLineDash([]);
}

// ------------------------------------------------------------------ panels
function banner(v) {
  const b = $("banner");
  let text = "waiting for data", cls = "unknown", mode = "";
  if (v.state) {
    const name = S.meta.sat_modes[v.state.mode] || `mode ${v.state.mode}`;
    mode = name;
    if (name === "MPC") { text = "MPC"; cls = "mpc"; }
    else if (name === "LOCAL") { text = "ON-BOARD CONTROLLER"; cls = "local"; }
    else if (name.startsWith("SAFE")) { text = `SAFE MODE (${name.slice(5).toLowerCase()})`; cls = "safe"; }
    else { text = name; cls = "idle"; }
    const tNow = v.clock ? v.clock.t : v.lastTs;
    if (tNow - v.state.t > 3.0) { text = `LINK LOST (${(tNow - v.state.t).toFixed(0)} s)`; cls = "lost"; mode = "LINK_LOST"; }
  }
  if (v.paused) { text = "PAUSED \u00b7 " + text; cls = "paused"; }
  if (v.clock && v.clock.phase === "end") text = "RUN ENDED \u00b7 " + text;
  b.textContent = text; b.className = "banner " + cls; b.dataset.mode = mode;
}

function pct(a, p) { const s = [...a].sort((x, y) => x - y); return s[Math.min(s.length - 1, Math.floor(p * s.length))]; }

function panels(v) {
  $("simtime").textContent = v.clock ? v.clock.t.toFixed(0) : "-";
  $("clockmode").textContent = v.clock ? `(${v.clock.mode})` : "";
  const sv = v.solver;
  if (sv.length) {
    const ms = sv.map((s) => s.ms), last = sv[sv.length - 1];
    $("solver-n").textContent = sv.length;
    $("solver-ms").textContent = `${fmt(pct(ms, 0.5), 0)} / ${fmt(pct(ms, 0.95), 0)} ms`;
    $("solver-miss").textContent = sv.filter((s) => s.deadline_miss).length;
    $("solver-last").textContent = `k=${last.request_k} ${last.status}, ${last.iterations} it, cost ${fmt(last.cost, 1)}, ${fmt(last.ms, 0)} ms`;
    $("solver-mask").textContent = last.mask.length ? `[${last.mask.join(", ")}]` : "none";
  }
  if (v.glink) {
    const a = Object.entries(v.glink.acks || {}).map(([k, n]) => `${k} ${n}`).join(", ");
    $("link-gs").textContent = `sent ${v.glink.sent}, received ${v.glink.received}, schedules ${v.glink.schedules_sent}, rejected ${v.glink.schedules_rejected}; acks ${a || "-"}`;
  }
  if (v.relay) for (const d of ["up", "down"]) {
    const s = v.relay[d] || {};
    $("link-" + d).textContent = `sent ${s.sent}, delivered ${s.delivered}, lost ${s.lost}, dup ${s.duplicated}, ${s.bytes_delivered} B`;
  }
  if (v.state) $("link-age").textContent = `${fmt((v.clock ? v.clock.t : v.lastTs) - v.state.t, 0)} s (last estimate k=${v.state.k})`;
  const counts = {};
  for (const a of v.acks) counts[a.result] = (counts[a.result] || 0) + 1;
  $("verdict-counts").textContent = Object.entries(counts).map(([k, n]) => `${k}: ${n}`).join("  ");
  list($("verdicts"), v.acks.slice(-40).reverse().map((a) => [
    `t=${fmt(a.k * S.T, 0)} s  schedule ${a.schedule_id}: ${a.result}${a.detail ? " (" + a.detail + ")" : ""}`,
    a.result === "ACCEPTED" || a.result === "DUPLICATE" ? "good" : "bad"]));
  list($("events"), v.events.slice(-60).reverse().map(eventText));
  list($("actions"), v.actions.slice(-40).reverse().map((a) => [
    `t=${fmt(a.t, 0)} s ${a.action}: ${a.status}${a.latency_ms !== undefined ? ` in ${a.latency_ms} ms` : ""} \u2014 ${a.result}`,
    a.status === "done" ? "good" : (["unsupported", "unconfirmed"].includes(a.status) ? "warn" : "bad")]));
  health(v);
}

function eventText(e) {
  const t = `t=${fmt(e.ts, 0)} s `;
  if (e.key === "tfr/plant/event") {
    if (e.type === "inject") return [`${t}plant: thruster ${e.thruster} failed (${e.mode})`, "bad"];
    if (e.type === "watchdog") return [`${t}plant: watchdog (no thruster command, period ${e.k})`, "bad"];
    if (e.type === "paused" || e.type === "resumed") return [`${t}plant: clock ${e.type}`, "warn"];
    return [`${t}plant: ${e.type}${e.who ? " " + e.who : ""}${e.reason ? " \u2014 " + e.reason : ""}`, ""];
  }
  if (e.key === "tfr/gs/command") return [`${t}satellite: command ${e.result}, controller ${e.controller} from period ${e.k_apply}`, e.result === "ACCEPTED" ? "good" : "warn"];
  if (e.type === "command") return [`${t}ground: command ${e.what} ${e.ok ? "applied" : "refused: " + e.error}`, e.ok ? "good" : "warn"];
  return [`${t}${e.key.split("/")[1]}: ${e.type || JSON.stringify(e).slice(0, 80)}`, ""];
}

function list(el, items) {
  const html = items.map(([txt, cls]) => `<li class="${cls}">${esc(txt)}</li>`).join("");
  if (el._html !== html) { el.innerHTML = html; el._html = html; }
}
function esc(s) { return String(s).replace(/[&<>"]/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" })[c]); }

function health(v) {
  const keys = Object.keys(v.health);
  if (!keys.length) return;
  const n = v.truth.length ? v.truth[0].on_times.length : 12;
  let html = "";
  for (const key of keys) {
    const r = v.health[key];
    html += `<div>${esc(key)} <span class="small">t=${fmt(r.ts, 0)} s</span></div><table class="health"><tr><th></th>`;
    for (let i = 1; i <= n; i++) html += `<th>${i}</th>`;
    html += "</tr>";
    for (const [f, val] of Object.entries(r)) {
      let cells = null;
      if (Array.isArray(val) && val.length >= n) cells = val.slice(0, n);
      else if (/mask$/.test(f) && Number.isInteger(val)) cells = [...Array(n)].map((_, i) => ((val >> i) & 1 ? "\u2715" : ""));
      if (!cells) continue;
      html += `<tr><th>${esc(f)}</th>`;
      for (const c of cells) {
        if (f === "state") { const nm = S.meta.thruster_states[c] || c; html += `<td class="st-${esc(nm)}">${esc(String(nm).replace("FAILED_", ""))}</td>`; }
        else html += `<td>${typeof c === "number" ? fmt(c, Number.isInteger(c) ? 0 : 2) : esc(c ?? "-")}</td>`;
      }
      html += "</tr>";
    }
    html += "</table>";
  }
  const el = $("health"); if (el._html !== html) { el.innerHTML = html; el._html = html; }
}

// ------------------------------------------------------------------ render loop
function render() {
  if (!S.dirty || !S.meta) return;
  S.dirty = false;
  S.tmax = S.recs.reduce((m, r) => Math.max(m, r.ts), 0);
  if (S.replay) { $("scrub").max = String(Math.ceil(S.tmax)); }
  const tc = S.replay ? S.cursor : Infinity;
  if (S.replay) $("scrubtime").textContent = `${fmt(Math.min(tc, S.tmax), 0)} / ${fmt(S.tmax, 0)} s`;
  const v = derive(tc);
  if (v.truth.length) {
    ensurePlots(v.truth[0].pos.length === 3 ? 6 : 3);
    for (const [u, field, n, goal] of Object.values(S.plots)) u.setData(plotData(v, field, n, goal));
  }
  banner(v); panels(v); drawRaster(v); drawTraj(v);
}

// ------------------------------------------------------------------ operator actions
async function action(name, params) {
  const token = $("token").value.trim();
  sessionStorage.setItem("tfr-token", token);
  const headers = { "Content-Type": "application/json" };
  if (token) headers["X-Console-Token"] = token;
  try {
    const r = await fetch(`/api/action/${name}`, { method: "POST", headers, body: JSON.stringify(params || {}) });
    await r.json();
  } catch (e) { console.error(e); }
  S.dirty = true;
}

function ids(text) { return text.split(",").map((s) => s.trim()).filter((s) => s).map(Number); }

function setup() {
  $("title").textContent = S.meta.title;
  $("replaybar").hidden = !S.replay;
  const th = $("inject-thruster");
  if (!th.options.length) {
    for (let i = 1; i <= 12; i++) th.add(new Option(`thruster ${i}`, String(i)));
    for (const m of S.meta.failure_modes) $("inject-mode").add(new Option(m, m));
    for (const c of S.meta.controllers) $("controller").add(new Option(c, c));
  }
  for (const b of document.querySelectorAll(".ops button")) b.disabled = S.replay;
  if (S.replay && S.cursor === Infinity) { S.cursor = S.recs.reduce((m, r) => Math.max(m, r.ts), 0); $("scrub").max = String(Math.ceil(S.cursor)); $("scrub").value = String(Math.ceil(S.cursor)); }
  S.dirty = true;
}

function wire() {
  const h = new URLSearchParams(location.hash.slice(1));
  if (h.get("token")) { sessionStorage.setItem("tfr-token", h.get("token")); history.replaceState(null, "", location.pathname); }
  $("token").value = sessionStorage.getItem("tfr-token") || "";
  $("act-target").onclick = () => action("target", { position: ids($("target").value) });
  $("act-inject").onclick = () => action("inject", { thruster: Number($("inject-thruster").value), mode: $("inject-mode").value });
  $("act-declare").onclick = () => action("failures", { failed: ids($("mask").value) });
  $("act-clear").onclick = () => action("failures", { failed: [] });
  $("act-controller").onclick = () => action("controller", { controller: $("controller").value });
  $("act-pause").onclick = () => action("pause");
  $("act-resume").onclick = () => action("resume");
  $("act-safe").onclick = () => action("safe");
  $("act-mpc").onclick = () => action("mpc");
  $("scrub").oninput = () => { S.cursor = Number($("scrub").value); S.dirty = true; };
  $("play").onclick = () => {
    if (S.playing) { clearInterval(S.playing); S.playing = null; $("play").textContent = "play"; return; }
    if (S.cursor >= S.tmax) S.cursor = 0;
    $("play").textContent = "pause";
    S.playing = setInterval(() => {
      S.cursor = Math.min(S.tmax, S.cursor + Number($("speed").value) * 0.1);
      $("scrub").value = String(S.cursor); S.dirty = true;
      if (S.cursor >= S.tmax) $("play").onclick();
    }, 100);
  };
  window.addEventListener("resize", () => {
    for (const [u] of Object.values(S.plots)) u.setSize({ width: u.root.parentElement.clientWidth, height: 165 });
    S.dirty = true;
  });
  setInterval(render, 250);
  connect();
}

wire();
