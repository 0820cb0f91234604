// SPG operator console: plain ES module, no third-party code, no build step (docs/CONSOLE.md).
// Every action is a call of the documented HTTP API (/docs); live data arrive over /ws.

const $ = (id) => document.getElementById(id);
const state = { user: null, csrf: null, simulated: false, live: null, ws: null, screen: null,
  calibration: null, positioning: null, selected: null, naming: null, trace: [], status: null,
  pending: false, positioningRunning: false };
// Latencies measured here (ms, capture → shown), read by the benchmark.
// ``hops``: per monitoring state, [capture → loop decision, → reporter sent, → console
// received, → pushed, → handled here, and the push's wall-clock time]: where the permit's time to
// the browser goes.
window.spgLatency = { live: [], liveAt: [], permit: [], status: [], hops: [] };

function esc(v) {
  return String(v ?? "").replace(/[&<>"']/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" }[c]));
}
function num(v, d = 3) { return v === null || v === undefined || Number.isNaN(v) ? "-" : Number(v).toFixed(d); }
function say(text) { $("message").textContent = text || ""; }

async function api(method, path, body) {
  const headers = { "Accept": "application/json" };
  if (body !== undefined) headers["Content-Type"] = "application/json";
  if (method !== "GET" && state.csrf) headers["X-CSRF-Token"] = state.csrf;
  const r = await fetch(path, { method, headers, body: body === undefined ? undefined : JSON.stringify(body), credentials: "same-origin" });
  const text = await r.text();
  let data = null;
  try { data = text ? JSON.parse(text) : null; } catch { data = text; }
  if (!r.ok) {
    const detail = data && data.detail ? (typeof data.detail === "string" ? data.detail : JSON.stringify(data.detail)) : r.statusText;
    if (r.status === 401) { state.user = null; showLogin(detail); }
    throw new Error(detail);
  }
  return data;
}
async function act(fn) {
  try { say(""); return await fn(); } catch (e) { say(e.message); return null; }
}

// ------------------------------------------------------------------ screens and login
function can(role) {
  const r = state.user && state.user.role;
  if (role === "physicist") return r === "physicist";
  if (role === "admin") return r === "admin";
  return true;
}
function show(screen) {
  for (const s of document.querySelectorAll("main > section")) s.hidden = s.id !== screen;
  for (const a of document.querySelectorAll("nav a")) {
    if (a.getAttribute("href") === "#" + screen) a.setAttribute("aria-current", "page"); else a.removeAttribute("aria-current");
  }
  state.screen = screen;
  viewImages();
  if (screen === "live" && state.live) drawLive(state.live);
  if (screen === "calibration") refreshCalibration();
  if (screen === "system") refreshSystem();
  if (screen === "positioning") refreshPositioning();
  if (screen === "records") refreshRecords();
  if (screen === "users") refreshUsers();
  if (screen === "qa") refreshQA();
  if (screen === "simulation") {
    const allowed = can("physicist") && state.simulated;
    $("simulation-refused").hidden = allowed;
    $("simulation-controls").hidden = !allowed;
  }
}
function route() {
  if (!state.user) return;
  const screen = (location.hash || "#live").slice(1);
  show(document.getElementById(screen) ? screen : "live");
}
function showLogin(why) {
  $("nav").hidden = true; $("logout").hidden = true; $("who").textContent = "";
  for (const s of document.querySelectorAll("main > section")) s.hidden = true;
  $(state.setupNeeded ? "setup" : "login").hidden = false;
  if (why) say(why);
  if (state.ws) { state.ws.onclose = null; state.ws.close(); state.ws = null; }
}
function loggedIn(user) {
  state.user = user; state.csrf = user.csrf;
  $("who").textContent = `${user.name} (${user.role})`;
  $("nav").hidden = false; $("logout").hidden = false;
  for (const a of document.querySelectorAll("nav a[data-role]")) {
    a.hidden = !can(a.dataset.role) || (a.dataset.sim && !state.simulated);
  }
  connect();
  route();
}
async function start() {
  const s = await api("GET", "/api/state");
  state.simulated = s.simulated; state.setupNeeded = s.setup_needed;
  const sim = $("sim-camera");
  for (const name of s.cameras || []) if (![...sim.options].some((o) => o.value === name)) sim.add(new Option(name, name));
  if (s.user) loggedIn(s.user); else showLogin();
}
$("login-form").addEventListener("submit", (e) => {
  e.preventDefault();
  act(async () => {
    const u = await api("POST", "/api/login", { name: $("login-name").value, password: $("login-password").value });
    $("login-password").value = "";
    loggedIn(u);
  });
});
$("setup-form").addEventListener("submit", (e) => {
  e.preventDefault();
  act(async () => {
    await api("POST", "/api/setup", { token: $("setup-token").value, name: $("setup-name").value, password: $("setup-password").value });
    state.setupNeeded = false; showLogin("Admin created: log in.");
  });
});
$("logout").addEventListener("click", () => act(async () => { await api("POST", "/api/logout"); state.user = null; showLogin("Logged out."); }));
window.addEventListener("hashchange", route);
$("stop").addEventListener("click", () => act(() => api("POST", "/api/monitoring/stop")));

// ------------------------------------------------------------------ camera panels
// A panel is the camera's downscaled image under an SVG in full-resolution pixel coordinates.
function panel(container, name, withBinary) {
  let fig = container.querySelector(`figure[data-camera="${name}"]`);
  if (!fig) {
    fig = document.createElement("figure");
    fig.className = "camera"; fig.dataset.camera = name;
    fig.innerHTML = `<figcaption><span>${esc(name)}</span><span class="fault-text"></span></figcaption>
      <div class="${withBinary ? "pair" : ""}"><div class="view"><canvas class="grey" role="img" aria-label="${esc(name)} grey image"></canvas><svg></svg></div>
      ${withBinary ? `<div class="view"><canvas class="binary" role="img" aria-label="${esc(name)} binary image"></canvas></div>` : ""}</div>`;
    container.appendChild(fig);
  }
  return fig;
}
// Each canvas shows an image the browser decoded off this thread (createImageBitmap on the
// JPEG's blob, see decodeLive); drawing a decoded bitmap is a copy.
function showBitmap(canvas, bitmap, frame) {
  if (!bitmap || canvas.spgBitmap === bitmap) return;
  if (canvas.width !== bitmap.width) canvas.width = bitmap.width;
  if (canvas.height !== bitmap.height) canvas.height = bitmap.height;
  canvas.getContext("2d").drawImage(bitmap, 0, 0);
  canvas.spgBitmap = bitmap; canvas.dataset.frame = frame;
}
// The overlays are rewritten only when they changed (no DOM work for an unchanged overlay).
function setSvg(fig, svg) {
  const el = fig.querySelector("svg");
  if (el.spgHtml !== svg) { el.spgHtml = svg; el.innerHTML = svg; }
}
function drawImage(fig, cam) {
  showBitmap(fig.querySelector("canvas.grey"), cam.image, cam.frame);
  const b = fig.querySelector("canvas.binary");
  if (b) showBitmap(b, cam.binary, cam.frame);
  const box = `0 0 ${cam.width} ${cam.height}`;
  const svg = fig.querySelector("svg");
  if (svg.getAttribute("viewBox") !== box) svg.setAttribute("viewBox", box);
  fig.classList.toggle("fault", !!cam.fault);
  fig.querySelector(".fault-text").textContent = cam.fault ? "FAULT: " + cam.fault : "";
}
function circle(x, y, r, cls, label, onClick) {
  const c = `<circle cx="${x}" cy="${y}" r="${r}" class="${cls}"${label ? ` role="button" tabindex="0" aria-label="${esc(label)}"` : ""}${onClick ? ` data-click="${esc(onClick)}"` : ""}></circle>`;
  return c;
}
function text(x, y, t) { return t ? `<text x="${x + 22}" y="${y - 14}">${esc(t)}</text>` : ""; }
function bindClicks(fig, handler) {
  const svg = fig.querySelector("svg");
  if (svg.dataset.bound) return;
  svg.dataset.bound = "1";
  const go = (e) => { const t = e.target.closest("[data-click]"); if (t) handler(t.dataset.click); };
  svg.addEventListener("click", go);
  svg.addEventListener("keydown", (e) => { if (e.key === "Enter" || e.key === " ") { e.preventDefault(); go(e); } });
}

function drawLive(msg) {
  if (state.screen === "calibration") drawCalibrationImages(msg);
  if (state.screen === "positioning") drawNamingImages(msg);
  if (state.screen !== "live") return;  // drawn when the live screen is shown (no hidden work)
  const box = $("live-cameras");
  const sel = $("threshold-camera");
  for (const cam of msg.cameras) {
    const fig = panel(box, cam.name, true);
    drawImage(fig, cam);
    let svg = "";
    for (const [x, y, n] of cam.expected) svg += circle(x, y, 18, "expected") + text(x, y, n);
    for (const [x, y, w, h] of cam.windows) svg += `<rect class="window" x="${x}" y="${y}" width="${w}" height="${h}"></rect>`;
    for (const [x, y, n, kind] of cam.found) svg += circle(x, y, 14, kind === "found" ? "found" : kind) + text(x, y, n);
    setSvg(fig, svg);
    if (![...sel.options].some((o) => o.value === cam.name)) sel.add(new Option(cam.name, cam.name));
    if (sel.value === cam.name) {
      drawCameraControls(cam);
      $("threshold-suggested").textContent = cam.suggested;
      if (document.activeElement !== $("threshold")) { $("threshold").value = cam.threshold; $("threshold-value").textContent = cam.threshold; }
    }
  }
}
// Gain and offset, only for a camera that supports them (the live message lists its controls).
function drawCameraControls(cam) {
  const box = $("camera-controls");
  const controls = cam.controls || [];
  const key = cam.name + "|" + controls.map((c) => c.name).join(",");
  if (box.dataset.key !== key) {
    box.dataset.key = key;
    box.innerHTML = controls.map((c) => {
      const label = c.name.charAt(0).toUpperCase() + c.name.slice(1);
      const range = (c.minimum !== null ? ` min="${c.minimum}"` : "") + (c.maximum !== null ? ` max="${c.maximum}"` : "") + ` step="${c.step !== null ? c.step : "any"}"`;
      return `<label>${esc(label)} <input type="number" data-control="${esc(c.name)}"${range} value="${c.value}"></label><span class="unit">${esc(c.unit)}</span>`;
    }).join("");
    for (const input of box.querySelectorAll("input[data-control]")) {
      input.addEventListener("change", () => act(() => api("POST", "/api/camera-control", { camera: cam.name, name: input.dataset.control, value: Number(input.value) })));
    }
  }
  for (const c of controls) {
    const input = box.querySelector(`input[data-control="${c.name}"]`);
    if (input && document.activeElement !== input) input.value = c.value;
  }
}
$("threshold-camera").addEventListener("change", () => { if (state.live) drawLive(state.live); });
$("threshold").addEventListener("input", () => { $("threshold-value").textContent = $("threshold").value; });
$("threshold").addEventListener("change", () => act(() => api("POST", "/api/threshold", { camera: $("threshold-camera").value, threshold: Number($("threshold").value) })));
$("threshold-suggest").addEventListener("click", () => act(() => api("POST", "/api/threshold", { camera: $("threshold-camera").value, threshold: null })));

// ------------------------------------------------------------------ live connection
// A live message is binary (docs/CONSOLE.md): a 4-byte big-endian length, that much JSON, then
// each camera's grey and binary JPEG.  Only the small JSON is parsed on this thread; the JPEGs
// become blobs that the browser decodes off it (createImageBitmap), and they are drawn at the
// next animation frame.  A state message is handled as it arrives, ahead of any image work.
function unpackLive(buf) {
  const n = new DataView(buf).getUint32(0);
  const msg = JSON.parse(new TextDecoder().decode(new Uint8Array(buf, 4, n)));
  let at = 4 + n;
  const blob = (size) => { const b = new Blob([new Uint8Array(buf, at, size)], { type: "image/jpeg" }); at += size; return b; };
  for (const cam of msg.cameras) { cam.imageBlob = blob(cam.image_bytes); cam.binaryBlob = blob(cam.binary_bytes); }
  return msg;
}
// The screens that show camera images, and whether this page shows one now; the console makes
// and sends live images only while some page does ("images on" / "images off").
const IMAGE_SCREENS = { live: true, calibration: false, positioning: false };  // value: binary view too
function showsImages() { return document.visibilityState === "visible" && state.screen in IMAGE_SCREENS; }
function viewImages() {
  const on = showsImages();
  if (state.ws && state.ws.readyState === WebSocket.OPEN && state.ws.spgImages !== on) {
    state.ws.spgImages = on; state.ws.send(on ? "images on" : "images off");
  }
}
document.addEventListener("visibilitychange", viewImages);
async function decodeLive(msg) {
  const binary = IMAGE_SCREENS[state.screen] === true;
  await Promise.all(msg.cameras.map(async (cam) => {
    cam.image = await createImageBitmap(cam.imageBlob);
    cam.binary = binary ? await createImageBitmap(cam.binaryBlob) : null;
  }));
}
function release(msg) {
  if (!msg) return;
  for (const cam of msg.cameras) { if (cam.image) cam.image.close(); if (cam.binary) cam.binary.close(); }
}
function connect() {
  if (state.ws) return;
  const ws = new WebSocket((location.protocol === "https:" ? "wss://" : "ws://") + location.host + "/ws");
  ws.binaryType = "arraybuffer";
  state.ws = ws;
  ws.onopen = viewImages;
  const ack = () => { if (ws.readyState === WebSocket.OPEN) ws.send("live-ack"); };
  ws.onmessage = (e) => {
    if (typeof e.data === "string") {
      const msg = JSON.parse(e.data);
      if (msg.type === "status") onStatus(msg);
      return;
    }
    const msg = unpackLive(e.data);
    if (msg.captured_at_ms) {
      window.spgLatency.live.push(Date.now() - msg.captured_at_ms);
      window.spgLatency.liveAt.push(Date.now());
    }
    if (!showsImages()) { ack(); return; }
    // Decoded off this thread, drawn at the next animation frame, then acknowledged: the console
    // sends the next image only after this ack, so images never pile up in the connection.
    decodeLive(msg).then(() => new Promise((done) => requestAnimationFrame(() => {
      try { const old = state.live; state.live = msg; drawLive(msg); if (old !== msg) release(old); } finally { done(); }
    }))).catch((err) => { release(msg); say("live view: " + err.message); }).finally(ack);
  };
  ws.onclose = () => { state.ws = null; if (state.user) setTimeout(connect, 1000); };
}

function showQANotice(notice) {
  const b = $("qa-banner");
  b.hidden = !notice;
  b.textContent = notice ? "warning: " + notice : "";  // the line spg prints before every stage
}
function onStatus(s) {
  showQANotice(s.qa_notice);
  if (s.frame && s.frame.captured_at_ms && s.running) {
    const now = Date.now(), f = s.frame;
    if (window.spgLatency.hops.length > 50000) { window.spgLatency.hops = []; window.spgLatency.status = []; }
    window.spgLatency.status.push(now - f.captured_at_ms);
    window.spgLatency.hops.push([f.decided_at_ms - f.captured_at_ms, f.sent_at_ms - f.decided_at_ms,
      f.received_at_ms - f.sent_at_ms, s.pushed_at_ms - f.received_at_ms, now - s.pushed_at_ms, s.pushed_at_ms]);
  }
  const el = $("permit");
  if (el.textContent !== s.permit) {  // at once; the rest of the screen at the next animation frame
    el.textContent = s.permit; el.className = "permit " + s.permit;
    if (s.frame && s.frame.captured_at_ms) window.spgLatency.permit.push(Date.now() - s.frame.captured_at_ms);
  }
  state.status = s;
  const f = s.frame;
  if (f) {  // every frame in the trace, even when several arrive between two animation frames
    const now = f.captured_at_ms;
    if (!state.trace.length || state.trace[state.trace.length - 1][0] !== now) state.trace.push([now, f.max_mm, f.tumour_mm, f.entry_mm]);
    while (state.trace.length && now - state.trace[0][0] > 60000) state.trace.shift();
  }
  if (!state.drawPending) {  // the table and the trace at most every 100 ms (the permit: above)
    state.drawPending = true;
    const wait = Math.max(0, 100 - (performance.now() - (state.drawnAt || 0)));
    setTimeout(() => requestAnimationFrame(() => {
      state.drawPending = false; state.drawnAt = performance.now(); drawMonitoring(state.status);
    }), wait);
  }
  if (s.chair_move_pending !== state.pending || s.positioning_running !== state.positioningRunning) {
    state.pending = s.chair_move_pending; state.positioningRunning = s.positioning_running;
    if (state.screen === "positioning") refreshPositioning();
  }
}

// ------------------------------------------------------------------ calibration
async function refreshCalibration(data) {
  const c = data || await act(() => api("GET", "/api/calibration"));
  if (!c) return;
  state.calibration = c;
  $("calibration-state").textContent = c.accepted ? "calibrations accepted by a physicist" : "";
  let rows = "<tr><th>camera</th><th>σ̂0 mm</th><th>points</th><th>result</th><th>suspects</th></tr>";
  for (const r of c.results) {
    rows += `<tr><td>${esc(r.camera)}</td><td>${num(r.sigma0_mm, 5)}</td><td>${r.points}</td>
      <td class="${r.accepted ? "good" : "bad"}">${r.accepted ? "accepted (id " + r.calibration_id + ")" : "rejected: " + esc(r.reason)}</td>
      <td>${esc(r.suspects.map((s) => `${s.id} ${s.axis} w=${s.w}`).join(", "))}</td></tr>`;
  }
  $("calibration-results").innerHTML = c.results.length ? rows : "";
  const k = c.check;
  if (k) {
    let t = `<caption>Calibration check by re-intersection: ${k.passed ? "passed" : "FAILED"}, RMSE ${num(k.rmse_mm)} mm, largest ${num(k.max_mm)} mm (limit ${k.limit_mm} mm)</caption>
      <tr><th>target</th><th>dX mm</th><th>dY mm</th><th>dZ mm</th><th>vector mm</th></tr>`;
    for (const r of k.targets) t += `<tr><td>${esc(r.id)}</td><td>${num(r.d_mm[0])}</td><td>${num(r.d_mm[1])}</td><td>${num(r.d_mm[2])}</td><td class="${r.vector_mm > k.limit_mm ? "bad" : ""}">${num(r.vector_mm)}</td></tr>`;
    $("calibration-check").innerHTML = t;
  } else $("calibration-check").innerHTML = "";
  if (state.live) drawCalibrationImages(state.live);
}
function drawCalibrationImages(msg) {
  const c = state.calibration;
  const box = $("calibration-cameras");
  if (!c) return;
  const captured = Object.fromEntries(c.captured.map((x) => [x.camera, x]));
  const results = Object.fromEntries(c.results.map((x) => [x.camera, x]));
  for (const cam of msg.cameras) {
    const fig = panel(box, cam.name, false);
    drawImage(fig, cam);
    let svg = "";
    const cap = captured[cam.name];
    if (cap) {
      for (const e of cap.expected) svg += circle(e.xy[0], e.xy[1], 20, "expected");
      for (const d of cap.detections) {
        const cls = d.eliminated ? "eliminated" : d.name ? "named" : "distractor";
        const sel = state.selected && state.selected.camera === cam.name && state.selected.index === d.index ? " selected" : "";
        svg += circle(d.xy[0], d.xy[1], 14, cls + sel, `${cam.name} detection ${d.index}${d.name ? " " + d.name : ""}`, `${cam.name}|${d.index}`) + text(d.xy[0], d.xy[1], d.eliminated ? "✗" : d.name);
      }
    }
    const res = results[cam.name];
    if (res) {
      for (const v of res.residuals) {
        const f = 200; // residual vectors ×200
        svg += `<line class="residual" x1="${v.xy[0]}" y1="${v.xy[1]}" x2="${v.xy[0] + f * v.v_px[0]}" y2="${v.xy[1] + f * v.v_px[1]}"></line>`;
      }
    }
    setSvg(fig, svg);
    bindClicks(fig, (key) => {
      const [camera, index] = key.split("|");
      state.selected = { camera, index: Number(index) };
      $("calibration-editor").hidden = false;
      $("calibration-selected").textContent = `${camera} detection ${index}`;
      const d = captured[camera] && captured[camera].detections[Number(index)];
      $("calibration-target").value = d && d.name ? d.name : "";
      $("calibration-target").focus();
    });
  }
}
$("calibrate").addEventListener("click", () => act(async () => { say("Capturing and identifying…"); refreshCalibration(await api("POST", "/api/calibration/capture")); say(""); }));
$("calibration-compute").addEventListener("click", () => act(async () => { say("Calibrating…"); refreshCalibration(await api("POST", "/api/calibration/compute")); say(""); }));
$("calibration-accept").addEventListener("click", () => act(async () => refreshCalibration(await api("POST", "/api/calibration/accept"))));
$("calibration-rename").addEventListener("click", () => act(async () => {
  const s = state.selected;
  refreshCalibration(await api("POST", "/api/calibration/rename", { camera: s.camera, detection: s.index, target: $("calibration-target").value }));
}));
$("calibration-not-target").addEventListener("click", () => act(async () => {
  const s = state.selected;
  refreshCalibration(await api("POST", "/api/calibration/not-a-target", { camera: s.camera, detection: s.index }));
}));

// ------------------------------------------------------------------ system check
async function refreshSystem(data) {
  const s = data === undefined ? await act(() => api("GET", "/api/system-check")) : data;
  if (!s) { $("system-table").innerHTML = ""; return; }
  $("system-state").textContent = s.passed ? `passed: largest ${num(s.max_mm)} mm (limit ${s.limit_mm} mm)` : `FAILED: ${s.reason}`;
  let t = "<tr><th>target</th><th>dX mm</th><th>dY mm</th><th>dZ mm</th><th>vector mm</th><th>result</th></tr>";
  for (const r of s.targets) t += `<tr><td>${esc(r.id)}</td><td>${num(r.d_mm[0])}</td><td>${num(r.d_mm[1])}</td><td>${num(r.d_mm[2])}</td><td>${num(r.vector_mm)}</td><td class="${r.passed ? "good" : "bad"}">${r.passed ? "pass" : "fail"}</td></tr>`;
  $("system-table").innerHTML = t;
}
$("system-check").addEventListener("click", () => act(async () => { say("Checking the system…"); await refreshSystem(await api("POST", "/api/system-check")); say(""); }));

// ------------------------------------------------------------------ positioning
async function refreshPositioning(data) {
  const p = data || await act(() => api("GET", "/api/positioning"));
  if (!p) return;
  state.positioning = p;
  const sel = $("plan");
  for (const plan of p.plans) if (![...sel.options].some((o) => o.value === plan.key)) sel.add(new Option(`${plan.patient}`, plan.key));
  if (p.plan) sel.value = p.plan;
  const names = $("naming-target");
  names.innerHTML = p.references.map((r) => `<option>${esc(r)}</option>`).join("");
  const res = p.result;
  $("positioning-state").textContent = p.running ? "positioning…" : res ? `run ${res.run_id}: ${res.outcome}${res.reason ? " — " + res.reason : ""}${res.aligned ? `; collimator λ ${num(res.collimator_deg, 2)}°` : ""}` : p.error || (p.identification ? `${p.identification.mode} naming${p.identification.edited ? " (edited)" : ""}${p.identification.reason ? ": " + p.identification.reason : ""}` : "");
  let t = "<tr><th>it.</th><th>σ̂0 mm</th><th>tumour mm</th><th>entry axis °</th><th>within tolerance</th><th>residuals mm</th><th>suspects</th><th>move, IEC 61217 lat/lng/vrt mm, pitch/roll/rot °</th></tr>";
  for (const it of p.iterations) {
    const r = it.residuals.map((x) => `${x.id} ${Math.hypot(...x.v_mm.map((v) => v || 0)).toFixed(2)}`).join(", ");
    t += `<tr><td>${it.number}</td><td>${num(it.sigma0_mm)}</td><td>${num(it.tumour_error_mm)}</td><td>${num(it.entry_axis_error_deg)}</td><td class="${it.within_tolerance ? "good" : ""}">${it.within_tolerance ? "yes" : "no"}</td><td>${esc(r)}</td><td>${esc(it.suspects.join(", "))}</td><td>${it.iec61217 && !it.within_tolerance ? iecShort(it.iec61217) : "-"}</td></tr>`;
  }
  $("iterations").innerHTML = p.iterations.length ? `<caption>Tolerance ${p.tolerance_mm} mm, ${p.tolerance_deg}°</caption>` + t : "";
  const m = p.pending_move;
  $("pending-move").hidden = !m;
  if (m) {
    let mt = `<caption>Move ${m.number}; tolerance ${p.tolerance_mm} mm, ${p.tolerance_deg}°; entry axis now ${num(m.entry_axis_error_deg)}°</caption><tr><th></th><th>Target</th><th>Current</th><th>Delta</th></tr>`;
    for (const r of m.rows) mt += `<tr><td>${esc(r.what)}</td><td>${num(r.target, 2)}</td><td>${num(r.current, 2)}</td><td>${num(r.delta, 2)}</td></tr>`;
    $("move-table").innerHTML = mt;
    $("move-iec").innerHTML = m.iec61217 ? iecTable(m.iec61217) : "";
  }
  if (state.live) drawNamingImages(state.live);
}
// The chair correction in IEC 61217 table-top terms, as the workflow computed and recorded it.
const IEC = [["lateral_mm", "lateral (mm)"], ["longitudinal_mm", "longitudinal (mm)"], ["vertical_mm", "vertical (mm)"],
  ["pitch_deg", "pitch (°)"], ["roll_deg", "roll (°)"], ["rotation_deg", "rotation (°)"]];
function iecTable(c) {
  let t = `<caption>The same move as an IEC 61217 table-top correction${c.beam_line_gantry_deg !== undefined && c.beam_line_gantry_deg !== null ? ` (beam line at gantry ${num(c.beam_line_gantry_deg, 0)}°)` : ""}</caption><tr><th>IEC 61217</th><th>Delta</th></tr>`;
  for (const [k, label] of IEC) t += `<tr><td>${label}</td><td>${num(c[k], 2)}</td></tr>`;
  return t;
}
function iecShort(c) {
  return IEC.map(([k]) => num(c[k], 2)).join(" / ");
}
function drawNamingImages(msg) {
  const p = state.positioning;
  const box = $("naming-cameras");
  if (!p || !p.identification) { box.innerHTML = ""; return; }
  const cams = Object.fromEntries(p.identification.cameras.map((c) => [c.camera, c]));
  for (const cam of msg.cameras) {
    const fig = panel(box, cam.name, false);
    drawImage(fig, cam);
    let svg = "";
    const c = cams[cam.name];
    if (c) for (const d of c.detections) {
      const sel = state.naming && state.naming.camera === cam.name && state.naming.index === d.index ? " selected" : "";
      svg += circle(d.xy[0], d.xy[1], 16, (d.name ? "named" : "distractor") + sel, `${cam.name} detection ${d.index}${d.name ? " " + d.name : ""}`, `${cam.name}|${d.index}`) + text(d.xy[0], d.xy[1], d.name);
    }
    setSvg(fig, svg);
    bindClicks(fig, (key) => {
      const [camera, index] = key.split("|");
      state.naming = { camera, index: Number(index) };
      $("naming-editor").hidden = false;
      $("naming-selected").textContent = `${camera} detection ${index}`;
      const d = cams[camera] && cams[camera].detections[Number(index)];
      if (d && d.name) $("naming-target").value = d.name;
      drawNamingImages(state.live);
    });
  }
}
$("plan-choose").addEventListener("click", () => act(async () => { say("Searching the images…"); refreshPositioning(await api("POST", "/api/positioning/plan", { plan: $("plan").value })); say(""); }));
$("naming-apply").addEventListener("click", () => act(async () => {
  const s = state.naming;
  refreshPositioning(await api("POST", "/api/positioning/name", { camera: s.camera, detection: s.index, target: $("naming-target").value }));
}));
$("naming-clear").addEventListener("click", () => act(async () => {
  const s = state.naming;
  refreshPositioning(await api("POST", "/api/positioning/name", { camera: s.camera, detection: s.index, target: null }));
}));
$("position").addEventListener("click", () => act(async () => refreshPositioning(await api("POST", "/api/positioning/start", {}))));
$("move-chair").addEventListener("click", () => act(async () => refreshPositioning(await api("POST", "/api/positioning/move", { confirm: true }))));
$("move-refuse").addEventListener("click", () => act(async () => refreshPositioning(await api("POST", "/api/positioning/move", { confirm: false }))));

// ------------------------------------------------------------------ monitoring
function drawMonitoring(s) {
  const f = s.frame;
  $("monitor-state").textContent = s.running ? `monitoring: ${s.connections} console connection(s)` : s.summary ? `${s.summary.end}: ${s.summary.reason}` : "";
  if (f) {
    const tol = s.tolerance_mm;
    let t = `<tr><th>target</th><th>displacement mm</th><th>of ${tol} mm</th></tr>`;
    const row = (name, d) => {
      const w = d === null ? 0 : Math.min(100, (100 * d) / tol);
      return `<tr><td>${esc(name)}</td><td class="${d !== null && d > tol ? "bad" : ""}">${num(d)}</td><td><span class="bar${d !== null && d > tol ? " over" : ""}" style="width:${w}px"></span></td></tr>`;
    };
    for (const x of f.targets) t += row(x.id, x.d_mm);
    t += row("tumour", f.tumour_mm) + row("entry point", f.entry_mm);
    $("displacements").innerHTML = t;
    if (state.screen === "monitoring") drawTrace(tol, f.captured_at_ms);
  }
  const last = s.events.length ? s.events[s.events.length - 1].at_ms : 0;
  const key = `${s.events.length}|${last}`;  // the event log rewritten only when it changed
  if ($("events").dataset.key !== key) {
    $("events").dataset.key = key;
    $("events").innerHTML = s.events.map((e) => `<li>${new Date(e.at_ms).toLocaleTimeString()} ${esc(e.text)}</li>`).join("");
  }
}
function drawTrace(tol, now) {
  const cv = $("trace"); const g = cv.getContext("2d");
  const W = cv.width, H = cv.height, top = Math.max(tol * 1.5, 0.5);
  g.clearRect(0, 0, W, H);
  const y = (v) => H - (H * Math.min(v, top)) / top;
  g.strokeStyle = "#c62828"; g.beginPath(); g.moveTo(0, y(tol)); g.lineTo(W, y(tol)); g.stroke();
  const colours = ["#00e676", "#40c4ff", "#ffd600"];
  for (let k = 1; k <= 3; k++) {
    g.strokeStyle = colours[k - 1]; g.beginPath();
    let first = true;
    for (const p of state.trace) {
      if (p[k] === null) { first = true; continue; }
      const x = W - (W * (now - p[0])) / 60000;
      if (first) g.moveTo(x, y(p[k])); else g.lineTo(x, y(p[k]));
      first = false;
    }
    g.stroke();
  }
}
$("monitor-start").addEventListener("click", () => act(async () => { state.trace = []; await api("POST", "/api/monitoring/start"); }));

// ------------------------------------------------------------------ records and users
function table(title, rows, cols, link) {
  if (!rows.length) return `<h3>${esc(title)}</h3><p>none</p>`;
  let t = `<table aria-label="${esc(title)}"><caption>${esc(title)}</caption><tr>${cols.map((c) => `<th>${esc(c)}</th>`).join("")}${link ? "<th>report</th>" : ""}</tr>`;
  for (const r of rows) t += `<tr>${cols.map((c) => `<td>${esc(typeof r[c] === "object" && r[c] !== null ? JSON.stringify(r[c]) : r[c])}</td>`).join("")}${link ? `<td>${link(r)}</td>` : ""}</tr>`;
  return t + "</table>";
}
async function refreshRecords() {
  const r = await act(() => api("GET", "/api/records"));
  if (!r) return;
  $("records-tables").innerHTML =
    table("Patients", r.patients.map((p) => ({ patient: p })), ["patient"]) +
    table("Plans", r.plans, ["id", "patient", "created_at", "source"]) +
    table("Positioning runs", r.positioning, ["id", "plan_id", "entry", "created_at"], (x) => `<a href="/api/reports/positioning/${x.id}" target="_blank">report</a>`) +
    table("Monitoring runs", r.monitoring, ["id", "positioning_run_id", "created_at", "end", "reason"], (x) => `<a href="/api/reports/monitoring/${x.id}" target="_blank">report</a> <a href="/api/reports/monitoring/${x.id}/plot.png" target="_blank">plot</a>`) +
    table("Console sessions", r.sessions, ["id", "user", "created_at", "expires_at"]) +
    table("Audited actions", r.actions, ["id", "created_at", "operator", "action", "detail"]);
}
$("records-refresh").addEventListener("click", refreshRecords);

// ------------------------------------------------------------------ QA (the same run_qa as spg qa)
function qaValue(r) { return r.value === null || r.value === undefined ? "-" : Number(r.value).toFixed(3); }
async function refreshQA(data) {
  const q = data || await act(() => api("GET", "/api/qa"));
  if (!q) return;
  state.qa = q;
  showQANotice(q.notice);
  const sel = $("qa-test");
  for (const t of q.tests) if (![...sel.options].some((o) => o.value === t.name)) sel.add(new Option(`${t.name} (${t.frequency})`, t.name));
  const last = q.runs[0];
  if (last) {
    let t = `<caption>${esc(last.frequency)} QA run ${last.id} by ${esc(last.operator)}: ${last.passed ? "passed" : "FAILED"}</caption><tr><th>test</th><th>value</th><th>tolerance</th><th>unit</th><th>result</th><th>detail</th></tr>`;
    for (const r of last.results) t += `<tr><td>${esc(r.name)}</td><td>${qaValue(r)}</td><td>${r.tolerance}</td><td>${esc(r.unit)}</td><td class="${r.passed ? "good" : "bad"}">${r.passed ? "pass" : "FAIL"}</td><td>${esc(r.detail)}</td></tr>`;
    $("qa-results").innerHTML = t;
    $("qa-state").textContent = `last run ${last.id}: ${last.frequency} ${last.passed ? "passed" : "FAILED"}${last.acknowledged.length ? " (acknowledged)" : ""}`;
  } else { $("qa-results").innerHTML = ""; $("qa-state").textContent = "no QA run recorded"; }
  const open = q.runs.find((r) => !r.passed && !r.acknowledged.length);
  $("qa-acknowledge").hidden = !open || !can("physicist");
  if (open) { $("qa-ack-run").textContent = `Failed ${open.frequency} QA run ${open.id}`; state.qaOpen = open.id; }
  const rows = q.runs.map((r) => ({ ...r, result: r.passed ? "passed" : "FAILED", reviewed: r.acknowledged.map((a) => `${a.by}: ${a.reason}`).join("; ") }));
  $("qa-runs").innerHTML = table("QA runs", rows, ["id", "at", "frequency", "operator", "result", "reviewed"], (r) => `<a href="/api/qa/reports/${r.id}" target="_blank">report</a>`);
}
for (const b of document.querySelectorAll("button[data-qa]")) {
  b.addEventListener("click", () => act(async () => {
    say(`Running the ${b.dataset.qa} QA…`);
    const run = await api("POST", "/api/qa/run", { frequency: b.dataset.qa });
    say(`${run.frequency} QA run ${run.run_id}: ${run.passed ? "passed" : "FAILED"}`);
    await refreshQA();
  }));
}
$("qa-ack").addEventListener("click", () => act(async () => {
  await api("POST", "/api/qa/acknowledge", { run: state.qaOpen, reason: $("qa-reason").value });
  $("qa-reason").value = ""; await refreshQA();
}));
$("qa-trend-show").addEventListener("click", () => act(async () => {
  const tr = await api("GET", "/api/qa/trend/" + encodeURIComponent($("qa-test").value));
  const runs = tr.runs;
  let t = `<caption>QA trend: ${esc(tr.name)}</caption><tr><th>run</th><th>when</th><th>value</th><th>tolerance</th><th>result</th></tr>`;
  for (const r of runs) t += `<tr><td>${r.run_id}</td><td>${esc(r.at)}</td><td>${qaValue(r)}</td><td>${r.tolerance} ${esc(r.unit)}</td><td class="${r.passed ? "good" : "bad"}">${r.passed ? "pass" : "FAIL"}</td></tr>`;
  $("qa-trend").innerHTML = t;
  // The plot: values over the runs, the tolerance band from 0 to the limit.
  const W = 640, H = 180, pad = 10;
  const top = Math.max(1e-9, ...runs.map((r) => Math.max(r.tolerance, r.value ?? 0))) * 1.2;
  const y = (v) => H - pad - ((H - 2 * pad) * v) / top;
  const x = (k) => pad + ((W - 2 * pad) * (runs.length > 1 ? k / (runs.length - 1) : 0.5));
  let svg = "";
  if (runs.length) svg += `<rect class="band" x="0" y="${y(runs[runs.length - 1].tolerance)}" width="${W}" height="${H - pad - y(runs[runs.length - 1].tolerance)}"></rect><line class="limit" x1="0" x2="${W}" y1="${y(runs[runs.length - 1].tolerance)}" y2="${y(runs[runs.length - 1].tolerance)}"></line>`;
  runs.forEach((r, k) => { if (r.value !== null) svg += `<circle class="${r.passed ? "pass" : "fail"}" cx="${x(k)}" cy="${y(r.value)}" r="5"><title>run ${r.run_id}: ${qaValue(r)} ${esc(r.unit)}</title></circle>`; });
  $("qa-trend-plot").innerHTML = svg;
}));
$("audit-verify").addEventListener("click", () => act(async () => {
  const v = await api("POST", "/api/audit/verify");
  $("audit-result").textContent = v.ok ? `audit ok: ${v.entries} entries` : `audit BROKEN: ${v.problem}`;
}));
async function refreshUsers() {
  const u = await act(() => api("GET", "/api/users"));
  if (u) $("users-table").innerHTML = table("Users", u, ["name", "role", "active", "by"]);
}
$("user-form").addEventListener("submit", (e) => {
  e.preventDefault();
  act(async () => {
    await api("POST", "/api/users", { name: $("user-name").value, role: $("user-role").value, password: $("user-password").value });
    $("user-password").value = ""; say(`user ${$("user-name").value} added`); refreshUsers();
  });
});
for (const b of document.querySelectorAll("#simulation-controls button[data-sim]")) {
  b.addEventListener("click", () => act(async () => {
    const amount = $("sim-amount").value === "" ? null : Number($("sim-amount").value);
    const r = await api("POST", "/api/simulation", { action: b.dataset.sim, camera: $("sim-camera").value || null, amount });
    say(r.done);
  }));
}

start().catch((e) => say(e.message));
