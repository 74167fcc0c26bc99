// The Pentabot daemon's dashboard: plain script, no build step. Talks to the daemon's API
// (/api/...) and its two WebSockets (/ws/telemetry JSON, /ws/camera JPEG frames).
"use strict";

const params = new URLSearchParams(location.search);
const TOKEN = params.get("token") || "";
const HISTORY = 500;  // samples kept for the plots (20 s at 25 Hz)
const COLORS = ["#1565c0", "#ef6c00", "#2e7d32", "#6a1b9a", "#00838f"];

const dash = {       // exposed for people poking at it from the console (and for the browser test)
  status: null, live: null, control: localStorage.getItem("pentabot-control") || "",
  frames: 0, history: [], image: null,
};
window.dashboard = dash;

const $ = (id) => document.getElementById(id);

function note(text, isError) {
  const line = document.createElement("div");
  line.textContent = `${new Date().toLocaleTimeString()} ${text}`;
  if (isError) line.style.color = "#c62828";
  $("messages").prepend(line);
  while ($("messages").childNodes.length > 30) $("messages").lastChild.remove();
}

async function api(method, path, body) {
  const headers = { "Content-Type": "application/json" };
  if (TOKEN) headers["Authorization"] = `Bearer ${TOKEN}`;
  if (dash.control) headers["X-Pentabot-Control"] = dash.control;
  const res = await fetch(path, { method, headers, body: body === undefined ? undefined : JSON.stringify(body) });
  let data = {};
  try { data = await res.json(); } catch (e) { data = {}; }
  if (!res.ok) {
    note(`${method} ${path}: ${data.error || res.status}`, true);
    throw new Error(data.error || String(res.status));
  }
  return data;
}

function wsUrl(path) {
  const proto = location.protocol === "https:" ? "wss" : "ws";
  return `${proto}://${location.host}${path}${TOKEN ? "?token=" + encodeURIComponent(TOKEN) : ""}`;
}

// ---- control lease -----------------------------------------------------------------------
async function takeControl() {
  try {
    const got = await api("POST", "/api/control", { client: "dashboard" });
    dash.control = got.control;
    localStorage.setItem("pentabot-control", got.control);
    note("you control the daemon");
  } catch (e) { /* the message says who controls it */ }
}

async function releaseControl() {
  try { await api("DELETE", "/api/control"); } catch (e) { /* expired already */ }
  dash.control = "";
  localStorage.removeItem("pentabot-control");
}

function mine() {
  const c = dash.status && dash.status.control;
  return Boolean(c && dash.control && c.client === "dashboard");
}

setInterval(() => { if (dash.control) api("POST", "/api/control", { client: "dashboard" }).catch(() => {
  dash.control = ""; localStorage.removeItem("pentabot-control"); }); }, 5000);

// ---- requests ----------------------------------------------------------------------------
async function act(method, path, body, what) {
  if (!dash.control) await takeControl();
  try { await api(method, path, body); note(what); } catch (e) { /* noted */ }
}

$("control-btn").onclick = () => (dash.control ? releaseControl() : takeControl());
$("connect").onclick = () => act("POST", "/api/connect", $("port").value ? { port: $("port").value } : {}, "board connected");
$("clear-fault").onclick = () => act("POST", "/api/clear_fault", undefined, "faults cleared");
$("load").onclick = () => act("POST", "/api/load", { controller: $("controller").value || "model" }, "controller loaded");
$("start").onclick = () => act("POST", "/api/run/start", {}, "run started (holding the target)");
$("stop").onclick = () => act("POST", "/api/run/stop", undefined, "run stopped");
$("start-plan").onclick = () => {
  let plan;
  try { plan = JSON.parse($("plan").value); } catch (e) { note(`the plan is not JSON: ${e.message}`, true); return; }
  act("POST", "/api/run/start", plan, "run started");
};
$("estop").onclick = async () => {
  // no lease, no token needed: the daemon honours it from anyone, first
  const t0 = performance.now();
  const res = await fetch("/api/estop", { method: "POST", headers: { "X-Pentabot-Client": "dashboard" } });
  const data = await res.json().catch(() => ({}));
  dash.lastEstop = { ...data, round_trip_ms: performance.now() - t0 };
  note(data.acknowledged ? `EMERGENCY STOP: coils off (board ack in ${data.ack_ms} ms)` :
    `EMERGENCY STOP sent: ${data.detail || res.status}`, !data.acknowledged);
};

$("camera").addEventListener("click", (ev) => {
  const c = $("camera"), r = c.getBoundingClientRect();
  const u = (ev.clientX - r.left) * (c.width / r.width), v = (ev.clientY - r.top) * (c.height / r.height);
  act("POST", "/api/target", { pixel: [u, v] }, `target set at pixel ${u.toFixed(0)}, ${v.toFixed(0)}`);
});

// ---- camera --------------------------------------------------------------------------------
function connectCamera() {
  const ws = new WebSocket(wsUrl("/ws/camera"));
  ws.binaryType = "blob";
  ws.onmessage = async (ev) => {
    try {
      dash.image = await createImageBitmap(ev.data);
      dash.frames += 1;
      drawCamera();
    } catch (e) { /* a torn frame: the next one comes */ }
  };
  ws.onclose = () => setTimeout(connectCamera, 1000);
}

function drawCamera() {
  const c = $("camera"), g = c.getContext("2d");
  if (dash.image) {
    if (c.width !== dash.image.width) { c.width = dash.image.width; c.height = dash.image.height; }
    g.drawImage(dash.image, 0, 0);
  }
  const ws = dash.status && dash.status.camera && dash.status.camera.workspace_px;
  if (ws) {
    g.strokeStyle = "#ffd600"; g.lineWidth = 2; g.beginPath();
    ws.forEach(([u, v], i) => (i ? g.lineTo(u, v) : g.moveTo(u, v))); g.closePath(); g.stroke();
  }
  const live = dash.live;
  if (live && live.target_px) {
    const [u, v] = live.target_px;
    g.strokeStyle = "#ff1744"; g.lineWidth = 2; g.beginPath();
    g.moveTo(u - 12, v); g.lineTo(u + 12, v); g.moveTo(u, v - 12); g.lineTo(u, v + 12); g.stroke();
  }
  if (live && live.pos_px) {
    const [u, v] = live.pos_px;
    g.strokeStyle = "#00e676"; g.lineWidth = 3; g.beginPath(); g.arc(u, v, 14, 0, 2 * Math.PI); g.stroke();
  }
}

// ---- telemetry ---------------------------------------------------------------------------
function connectTelemetry() {
  const ws = new WebSocket(wsUrl("/ws/telemetry"));
  ws.onmessage = (ev) => {
    const msg = JSON.parse(ev.data);
    if (msg.type === "status") { dash.status = msg; showStatus(msg); }
    else if (msg.type === "live") { onLive(msg); }
  };
  ws.onclose = () => { $("state").textContent = "daemon unreachable"; $("state").className = "badge fault";
    setTimeout(connectTelemetry, 1000); };
}

function mm(v) { return v === null || v === undefined ? "–" : (v * 1000).toFixed(1); }

function onLive(live) {
  dash.live = live;
  $("state").textContent = live.state; $("state").className = `badge ${live.state}`;
  $("ball-pos").textContent = live.pos_m ? live.pos_m.map(mm).join(", ") : "not seen";
  $("target-pos").textContent = live.target_m ? live.target_m.map(mm).join(", ") : "–";
  let err = null;
  if (live.pos_m && live.target_m) err = Math.hypot(...live.pos_m.map((p, i) => p - live.target_m[i]));
  $("error-mm").textContent = mm(err);
  dash.history.push({ t: performance.now() / 1000, pos: live.pos_m, target: live.target_m, err,
                      duty: live.applied_duty || [] });
  if (dash.history.length > HISTORY) dash.history.shift();
  if (!dash.image) drawCamera();
  drawPlots();
}

function showStatus(s) {
  const b = s.board || {};
  const ident = b.identify ? `firmware ${b.identify.firmware_major}.${b.identify.firmware_minor}.${b.identify.firmware_patch}` +
    ` protocol ${b.identify.protocol_major}.${b.identify.protocol_minor}, ${b.identify.channels} channels` : "";
  $("board-info").textContent = `${b.connected ? "connected" : "not connected"} ${b.port || ""}\n${ident}${b.error ? "\n" + b.error : ""}`;
  if (!$("port").value && b.port) $("port").placeholder = b.port;
  $("controller-info").textContent = s.controller ? `${s.controller.name || "none"}` : "";
  const r = s.run;
  $("run-info").textContent = r ? `${r.running ? "running" : "last run"} ${r.id}: ${r.plan}` +
    `${r.reason ? `\n${r.reason}: ${r.message}` : ""}\n${r.cycles ?? 0} cycles · ${r.log_mcap || r.log_csv}` : "no run yet";
  $("faults").innerHTML = "";
  (b.faults || []).forEach((f) => { const e = document.createElement("span"); e.className = "fault"; e.textContent = f; $("faults").append(e); });
  if (!(b.faults || []).length) $("faults").textContent = "no faults latched";
  const tel = b.telemetry || {};
  const rows = Object.entries(tel).filter(([k]) => k !== "applied");
  $("counters").innerHTML = rows.map(([k, v]) => `<tr><td>${k}</td><td>${v}</td></tr>`).join("");
  const c = s.control;
  $("control-info").textContent = c ? `controlled by ${c.client}${mine() ? " (you)" : ""}` : "nobody controls";
  $("control-btn").textContent = dash.control ? "Release control" : "Take control";
}

function plot(id, series, opts) {
  const c = $(id), g = c.getContext("2d"), W = c.width, H = c.height;
  g.clearRect(0, 0, W, H);
  const all = series.flatMap((s) => s.values.filter((v) => v !== null && isFinite(v)));
  if (!all.length) return;
  let lo = Math.min(...all, opts.min ?? Infinity), hi = Math.max(...all, opts.max ?? -Infinity);
  if (hi - lo < 1e-9) { hi += 1; lo -= 1; }
  const pad = (hi - lo) * 0.08; lo -= pad; hi += pad;
  const y = (v) => H - 14 - ((v - lo) / (hi - lo)) * (H - 24);
  g.fillStyle = "#666"; g.font = "10px sans-serif";
  g.fillText(hi.toFixed(opts.digits ?? 1), 2, 10); g.fillText(lo.toFixed(opts.digits ?? 1), 2, H - 2);
  series.forEach((s) => {
    g.strokeStyle = s.color; g.setLineDash(s.dash ? [4, 3] : []); g.lineWidth = 1.5; g.beginPath();
    let started = false;
    s.values.forEach((v, i) => {
      if (v === null || !isFinite(v)) { started = false; return; }
      const x = 30 + (i / (HISTORY - 1)) * (W - 34);
      if (started) g.lineTo(x, y(v)); else { g.moveTo(x, y(v)); started = true; }
    });
    g.stroke();
  });
  g.setLineDash([]);
}

function drawPlots() {
  const h = dash.history;
  const axis = (key, i) => h.map((s) => (s[key] ? s[key][i] * 1000 : null));
  const dim = (h.length && h[h.length - 1].target) ? h[h.length - 1].target.length : 2;
  const pos = [];
  for (let i = 0; i < dim; i++) {
    pos.push({ values: axis("pos", i), color: COLORS[i] });
    pos.push({ values: axis("target", i), color: COLORS[i], dash: true });
  }
  plot("plot-pos", pos, {});
  plot("plot-err", [{ values: h.map((s) => (s.err === null ? null : s.err * 1000)), color: "#c62828" }], { min: 0 });
  const n = (dash.status && dash.status.scenario && dash.status.scenario.n_coils) || 5;
  const duties = [];
  for (let i = 0; i < n; i++) duties.push({ values: h.map((s) => (s.duty.length ? s.duty[i] : null)), color: COLORS[i] });
  plot("plot-duty", duties, { min: -1, max: 1, digits: 2 });
}

connectTelemetry();
connectCamera();
