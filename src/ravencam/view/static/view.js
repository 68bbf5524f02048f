// ravencam view: one WebSocket for state and frames, POSTs with the token for the two controls.
"use strict";
const $ = (id) => document.getElementById(id);
const STAGES = ["capture", "perception", "geometry", "policy", "command"];
const COLOURS = ["#4e79a7", "#f28e2b", "#59a14f", "#e15759", "#b07aa1"];
const HISTORY = 160;
const latency = [];  // the last HISTORY states' latency_ms
let mode = "live";
let ws = null;
let frameUrl = null;
let playing = null;
let steps = 0;
let lastStep = null;  // the index of the step whose state came last: the next frame is its image

function token() {
  const fromUrl = new URLSearchParams(location.hash.slice(1)).get("token");
  if (fromUrl) { sessionStorage.setItem("ravencam-token", fromUrl); }
  return $("token").value || sessionStorage.getItem("ravencam-token") || "";
}

function fmt(x, digits = 2) { return x === null || x === undefined ? "-" : Number(x).toFixed(digits); }
function pct(x) { return x === null || x === undefined ? "-" : (100 * x).toFixed(1) + " %"; }

function connect() {
  ws = new WebSocket((location.protocol === "https:" ? "wss://" : "ws://") + location.host + "/ws");
  ws.binaryType = "blob";
  ws.onopen = () => {
    ws.send(JSON.stringify({type: "hello", token: token()}));
    ws.send(JSON.stringify({type: "eye", eye: $("eye-right").checked ? "right" : "left"}));
    $("conn").textContent = "connected"; $("conn").className = "tag ok";
  };
  ws.onclose = (ev) => {
    $("conn").textContent = ev.code === 4403 ? "refused: wrong token" : "offline";
    $("conn").className = "tag bad";
    if (ev.code !== 4403) { setTimeout(connect, 1000); }
  };
  ws.onmessage = (ev) => {
    if (typeof ev.data !== "string") { showFrame(ev.data); return; }
    const msg = JSON.parse(ev.data);
    if (msg.type === "hello") { hello(msg); } else if (msg.type === "state") { state(msg); }
  };
}

function showFrame(blob) {
  const url = URL.createObjectURL(blob);
  const img = $("frame"), step = lastStep;
  const done = () => {
    if (frameUrl && frameUrl !== url) { URL.revokeObjectURL(frameUrl); }
    frameUrl = url;
    img.dataset.shown = step;  // the step this image is of
    if (ws && ws.readyState === 1) { ws.send(JSON.stringify({type: "ack"})); }  // ready for the next frame
  };
  img.onload = done; img.onerror = done;
  img.src = url;
}

function showInfo(info) {
  mode = info.mode || "live";
  $("mode").textContent = mode + (info.source ? " · " + info.source : "");
  $("model").textContent = info.perception || "-";
}

function hello(msg) {
  const info = msg.info || {};
  showInfo(info);
  $("token-row").classList.toggle("hidden", !!token());
  if (mode === "replay") {
    steps = msg.steps;
    $("replay").classList.remove("hidden");
    $("step-slider").max = Math.max(0, steps - 1);
    $("controls-card").classList.add("hidden");
  }
  if (msg.controls) { showControls(msg.controls); }
}

function showControls(c) {
  for (const b of document.querySelectorAll("[data-autonomy]")) {
    b.classList.toggle("active", b.dataset.autonomy === c.autonomy);
  }
  $("resume").classList.toggle("hidden", !c.held);
  $("held").textContent = c.held ? "holding: " + c.held : "";
}

function state(msg) {
  const s = msg.step;
  if (msg.info) { showInfo(msg.info); }
  if (msg.controls) { showControls(msg.controls); }
  $("run-state").textContent = mode === "replay" ? "recorded" : (msg.running ? "running" : "ended");
  $("run-state").className = "tag " + (msg.running ? "ok" : "");
  showFigures(msg.figures);
  if (msg.link) { showLink(msg.link); }
  if (!s) { return; }
  $("step-index").textContent = s.index;
  lastStep = s.index;
  if (mode === "replay") {
    $("replay-pos").textContent = (msg.version + 1) + " / " + steps;
    if (!playing) { $("step-slider").value = msg.version; }
  }
  const p = s.proposal;
  $("proposal").textContent = p ? (p.commands || "hold") + " (zoom " + p.zoom + ", tilt " + p.tilt + ", pan " + p.pan + ", " + p.n_objects + " objects)" : "-";
  $("reasons").textContent = p && p.reasons ? Object.entries(p.reasons).map(([k, v]) => k + ": " + v).join("; ") : "-";
  $("decision").textContent = s.decision ? (s.decision.commands || "hold") + (s.decision.reason ? " — " + s.decision.reason : "") : "-";
  $("sent").textContent = s.sent ? s.sent : (s.refused ? "nothing: " + s.refused : (s.autonomy !== "on" ? "nothing (" + s.autonomy + ")" : "nothing"));
  const rows = [];
  for (const eye of ["left", "right"]) {
    for (const d of (s.detections && s.detections[eye]) || []) {
      rows.push("<tr><td>" + eye + "</td><td>" + esc(d.label) + "</td><td>" + fmt(d.score) + "</td></tr>");
    }
  }
  $("detections").tBodies[0].innerHTML = rows.join("") || "<tr><td colspan=3 class=muted>none</td></tr>";
  const pedals = $("pedals");
  pedals.textContent = s.pedals ? "PEDAL PRESSED: the surgeon has the camera" : "pedals: released";
  pedals.className = "tag " + (s.pedals ? "bad" : "ok");
  const arm = s.arm;
  if (arm) {
    const j = arm.joints;
    $("joints").textContent = j ? "base " + fmt(j.base_rad, 3) + ", bottom " + fmt(j.bottom_rad, 3) + ", top " + fmt(j.top_rad, 3) + " rad, z " + fmt(j.z_in, 2) + " in" : "-";
    $("limits").textContent = arm.limits ? "0b" + Number(arm.limits).toString(2) : "none";
    $("firmware").textContent = arm.firmware_ms === null || arm.firmware_ms === undefined ? "-" : arm.firmware_ms + " ms";
  }
  latency.push(s.latency_ms || {});
  if (latency.length > HISTORY) { latency.shift(); }
  drawLatency();
}

function esc(t) { const d = document.createElement("span"); d.textContent = t; return d.innerHTML; }

function showFigures(f) {
  if (!f) { return; }
  $("fig-steps").textContent = f.steps;
  $("fig-inview").textContent = pct(f.in_view_share);
  $("fig-centring").textContent = "median " + fmt(f.centring_error_median) + ", p90 " + fmt(f.centring_error_p90);
  $("fig-commands").textContent = f.commands;
}

function showLink(l) {
  if (l.error) { $("link").textContent = l.error; return; }
  const keys = ["commands", "retries", "ack_timeouts", "crc_errors", "seq_gaps", "link_downs", "reconnects"];
  const parts = keys.filter((k) => k in l).map((k) => k.replace("_", " ") + " " + l[k]);
  if (l.round_trip_p50_ms !== undefined && l.round_trip_p50_ms !== null) {
    parts.push("round trip p50 " + fmt(l.round_trip_p50_ms, 1) + " ms");
  }
  $("link").textContent = parts.join(", ") || "-";
}

function drawLatency() {
  const c = $("latency-chart"), g = c.getContext("2d");
  g.clearRect(0, 0, c.width, c.height);
  const totals = latency.map((l) => STAGES.reduce((a, k) => a + (l[k] || 0), 0));
  const top = Math.max(10, ...totals) * 1.1;
  const dx = c.width / HISTORY, y = (v) => c.height - 12 - (c.height - 20) * v / top;
  latency.forEach((l, i) => {
    let base = 0;
    STAGES.forEach((k, n) => {
      const v = l[k] || 0;
      g.fillStyle = COLOURS[n];
      g.fillRect(i * dx, y(base + v), Math.max(1, dx - 0.5), y(base) - y(base + v));
      base += v;
    });
  });
  g.fillStyle = "#9aa4ae"; g.font = "11px sans-serif";
  g.fillText(top.toFixed(0) + " ms", 4, 12);
  const last = latency[latency.length - 1] || {};
  const legend = $("latency-legend");
  legend.replaceChildren(...STAGES.map((k, n) => {
    const item = document.createElement("span"), swatch = document.createElement("i");
    swatch.style.background = COLOURS[n];  // CSSOM, not an inline style attribute (the page's CSP forbids those)
    item.append(swatch, k + " " + fmt(last[k], 1));
    return item;
  }));
}

async function post(path, body) {
  const msg = $("ctl-msg");
  try {
    const r = await fetch(path, {method: "POST", headers: {"Content-Type": "application/json", "X-Ravencam-Token": token()}, body: JSON.stringify(body || {})});
    const reply = await r.json().catch(() => ({}));
    if (r.status === 403) { msg.textContent = "refused: wrong token"; $("token-row").classList.remove("hidden"); return; }
    if (!r.ok) { msg.textContent = "refused: " + (reply.error || r.status); return; }
    msg.textContent = path === "/api/stop" ? "stopped: the arm holds" : (path === "/api/resume" ? "resumed" : "autonomy " + reply.autonomy);
  } catch (err) { msg.textContent = "no answer: " + err; }
}

for (const b of document.querySelectorAll("[data-autonomy]")) {
  b.addEventListener("click", () => post("/api/autonomy", {autonomy: b.dataset.autonomy}));
}
$("stop").addEventListener("click", () => post("/api/stop"));
$("resume").addEventListener("click", () => post("/api/resume"));
$("eye-right").addEventListener("change", () => {
  const eye = $("eye-right").checked ? "right" : "left";
  $("eye-title").textContent = eye + " eye";
  if (ws && ws.readyState === 1) { ws.send(JSON.stringify({type: "eye", eye})); }
});
$("step-slider").addEventListener("input", () => seek(Number($("step-slider").value)));
$("play").addEventListener("click", () => {
  if (playing) { clearInterval(playing); playing = null; $("play").textContent = "play"; return; }
  $("play").textContent = "pause";
  playing = setInterval(() => {
    const s = $("step-slider"), next = Number(s.value) + 1;
    if (next >= steps) { clearInterval(playing); playing = null; $("play").textContent = "play"; return; }
    s.value = next; seek(next);
  }, 100);
});
function seek(step) { if (ws && ws.readyState === 1) { ws.send(JSON.stringify({type: "seek", step})); } }

token();
connect();
