// fault-lab browser UI: a 3D view of the fault (three.js), live plots, and the controls.
// Talks to the server only through its REST API and the WebSocket /api/ws (binary frames
// "FLF1": JSON header + Float32 positions, Float32 speeds, Uint8 classes; JSON events).
import * as THREE from 'three';
import { OrbitControls } from './vendor/three/OrbitControls.js';

const $ = (id) => document.getElementById(id);
const PI = Math.PI;

// ---------------------------------------------------------------- state kept by the page
const samples = { t: [], x: [], mu: [], p: [] };  // plate history, every 0.1 time units
let nextSample = 0;                                // index of the next history sample expected
const sigmaSeries = { t: [], s: [] };
let slipStarts = [];
let latestSpectrum = null;
let lastFrame = null;
let geometry = null;
let colourBy = 'class';
// what end-to-end tests (and curious users, in the console) can read
const lab = { samples, sigmaSeries, frames: 0, plotDraws: 0, errors: [] };
window.faultLab = lab;
window.addEventListener('error', (e) => lab.errors.push(String(e.message || e.type)), true);
window.addEventListener('unhandledrejection', (e) => lab.errors.push(String(e.reason)));

// ---------------------------------------------------------------- REST helpers
async function api(method, path, body, raw) {
  const opts = { method, headers: {} };
  if (body !== undefined) {
    if (raw) { opts.body = body; opts.headers['Content-Type'] = 'application/octet-stream'; }
    else { opts.body = JSON.stringify(body); opts.headers['Content-Type'] = 'application/json'; }
  }
  const r = await fetch('api/' + path, opts);
  const text = await r.text();
  let data = null;
  try { data = text ? JSON.parse(text) : null; } catch { data = { error: text }; }
  if (!r.ok) throw new Error((data && data.error) || r.statusText);
  return data;
}

function showError(e) {
  $('file-status').textContent = String(e.message || e);
}

// ---------------------------------------------------------------- 3D view
const view = $('view');
const renderer = new THREE.WebGLRenderer({ antialias: true });
renderer.setPixelRatio(Math.min(window.devicePixelRatio, 2));
view.appendChild(renderer.domElement);
const scene = new THREE.Scene();
scene.background = new THREE.Color(0x0f1620);
const camera = new THREE.PerspectiveCamera(40, 1, 0.1, 500);
camera.up.set(0, 0, 1);
camera.position.set(10, -26, 14);
const controls = new OrbitControls(camera, renderer.domElement);
controls.target.set(10, 2.5, 5.5);
controls.update();
scene.add(new THREE.HemisphereLight(0xffffff, 0x334455, 1.6));
const sun = new THREE.DirectionalLight(0xffffff, 1.6);
sun.position.set(5, -10, 20);
scene.add(sun);

const sphereGeo = new THREE.SphereGeometry(1, 14, 10);
let grainMesh = null, bottomMesh = null, topMesh = null;
const tmpM = new THREE.Matrix4();
const tmpC = new THREE.Color();
const BACKBONE = new THREE.Color(0x6e8cbe), RATTLER = new THREE.Color(0xf08c28);

function buildScene(g) {
  geometry = g;
  const n = g.n_grains;
  grainMesh = new THREE.InstancedMesh(sphereGeo, new THREE.MeshStandardMaterial({ roughness: 0.6 }), n);
  grainMesh.instanceMatrix.setUsage(THREE.DynamicDrawUsage);
  for (let i = 0; i < n; i++) grainMesh.setColorAt(i, BACKBONE);
  scene.add(grainMesh);
  const plateMat = new THREE.MeshStandardMaterial({ color: 0x9a9a9a, roughness: 0.8 });
  bottomMesh = new THREE.InstancedMesh(sphereGeo, plateMat, g.bottom.length);
  g.bottom.forEach((p, k) => {
    tmpM.makeScale(g.plate_radius, g.plate_radius, g.plate_radius).setPosition(p[0], p[1], p[2]);
    bottomMesh.setMatrixAt(k, tmpM);
  });
  scene.add(bottomMesh);
  topMesh = new THREE.InstancedMesh(sphereGeo, plateMat, g.top_offsets.length);
  topMesh.instanceMatrix.setUsage(THREE.DynamicDrawUsage);
  scene.add(topMesh);
  // the periodic box outline
  const box = new THREE.BoxGeometry(g.lx, g.ly, 12);
  const edges = new THREE.LineSegments(new THREE.EdgesGeometry(box), new THREE.LineBasicMaterial({ color: 0x3b4a5c }));
  edges.position.set(g.lx / 2, g.ly / 2, 6);
  scene.add(edges);
  controls.target.set(g.lx / 2, g.ly / 2, 5.5);
  controls.update();
}

function speedColour(v, out) {
  // log scale from 1e-4 to 1e-1 d/time: blue → yellow → red
  const s = Math.min(1, Math.max(0, (Math.log10(Math.max(v, 1e-6)) + 4) / 3));
  out.setHSL(0.66 * (1 - s), 0.85, 0.5);
  return out;
}

function drawFrame(f) {
  if (!grainMesh) return;
  const n = f.n, pos = f.positions, g = geometry;
  for (let i = 0; i < n; i++) {
    const r = g.grain_radii[i];
    tmpM.makeScale(r, r, r).setPosition(pos[3 * i], pos[3 * i + 1], pos[3 * i + 2]);
    grainMesh.setMatrixAt(i, tmpM);
    if (colourBy === 'speed') grainMesh.setColorAt(i, speedColour(f.speeds[i], tmpC));
    else grainMesh.setColorAt(i, f.classes[i] ? RATTLER : BACKBONE);
  }
  grainMesh.instanceMatrix.needsUpdate = true;
  if (grainMesh.instanceColor) grainMesh.instanceColor.needsUpdate = true;
  const [cx, cy, cz] = f.header.top_plate;
  g.top_offsets.forEach((o, k) => {
    let x = (cx + o[0]) % g.lx; if (x < 0) x += g.lx;
    let y = (cy + o[1]) % g.ly; if (y < 0) y += g.ly;
    tmpM.makeScale(g.plate_radius, g.plate_radius, g.plate_radius).setPosition(x, y, cz + o[2]);
    topMesh.setMatrixAt(k, tmpM);
  });
  topMesh.instanceMatrix.needsUpdate = true;
}

function resize() {
  const w = view.clientWidth, h = view.clientHeight;
  renderer.setSize(w, h, false);
  camera.aspect = w / Math.max(h, 1);
  camera.updateProjectionMatrix();
}
new ResizeObserver(resize).observe(view);
function animate() { controls.update(); renderer.render(scene, camera); requestAnimationFrame(animate); }

// ---------------------------------------------------------------- plots (plain canvas)
function setupCanvas(c) {
  const dpr = window.devicePixelRatio || 1;
  const w = c.clientWidth, h = c.clientHeight;
  if (c.width !== Math.round(w * dpr) || c.height !== Math.round(h * dpr)) {
    c.width = Math.round(w * dpr); c.height = Math.round(h * dpr);
  }
  const ctx = c.getContext('2d');
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  ctx.clearRect(0, 0, w, h);
  return { ctx, w, h };
}

function niceRange(lo, hi) {
  if (!isFinite(lo) || !isFinite(hi)) return [0, 1];
  if (hi - lo < 1e-12) { const d = Math.abs(hi) * 0.01 + 1e-6; return [lo - d, hi + d]; }
  const pad = 0.05 * (hi - lo);
  return [lo - pad, hi + pad];
}

function fmt(v) {
  const a = Math.abs(v);
  if (a !== 0 && (a < 1e-2 || a >= 1e4)) return v.toExponential(1);
  return a >= 100 ? v.toFixed(0) : a >= 10 ? v.toFixed(1) : v.toFixed(2);
}

// opts: {xs, ys, color, xr, yr, marks: [x], bars: bool, vlines: [{x, color, label}]}
function plot(canvas, opts) {
  const { ctx, w, h } = setupCanvas(canvas);
  const L = 44, R = 6, T = 6, B = 16;
  const xs = opts.xs, ys = opts.ys;
  let [x0, x1] = opts.xr || niceRange(Math.min(...xs), Math.max(...xs));
  let [y0, y1] = opts.yr || niceRange(Math.min(...ys), Math.max(...ys));
  if (!xs.length) { x0 = 0; x1 = 1; }
  const X = (x) => L + (x - x0) / (x1 - x0) * (w - L - R);
  const Y = (y) => h - B - (y - y0) / (y1 - y0) * (h - T - B);
  ctx.strokeStyle = '#c8ced6'; ctx.lineWidth = 1;
  ctx.strokeRect(L, T, w - L - R, h - T - B);
  ctx.fillStyle = '#4a5560'; ctx.font = '10px system-ui';
  ctx.textAlign = 'right';
  ctx.fillText(fmt(y1), L - 3, T + 8); ctx.fillText(fmt(y0), L - 3, h - B);
  ctx.textAlign = 'left'; ctx.fillText(fmt(x0), L, h - 3);
  ctx.textAlign = 'right'; ctx.fillText(fmt(x1), w - R, h - 3);
  ctx.save();
  ctx.beginPath(); ctx.rect(L, T, w - L - R, h - T - B); ctx.clip();
  for (const m of (opts.marks || [])) {
    if (m < x0 || m > x1) continue;
    ctx.strokeStyle = '#e8893a'; ctx.setLineDash([4, 3]);
    ctx.beginPath(); ctx.moveTo(X(m), T); ctx.lineTo(X(m), h - B); ctx.stroke();
  }
  ctx.setLineDash([]);
  for (const v of (opts.vlines || [])) {
    ctx.strokeStyle = v.color; ctx.lineWidth = 1.5;
    ctx.beginPath(); ctx.moveTo(X(v.x), T); ctx.lineTo(X(v.x), h - B); ctx.stroke();
    ctx.fillStyle = v.color; ctx.textAlign = 'left'; ctx.fillText(v.label, X(v.x) + 3, T + 10 + (v.dy || 0));
  }
  ctx.strokeStyle = opts.color || '#1f77b4'; ctx.fillStyle = opts.color || '#1f77b4'; ctx.lineWidth = 1.5;
  if (opts.bars) {
    const bw = Math.max(1, (X(xs[1] ?? 1) - X(xs[0] ?? 0)) * 0.85);
    for (let i = 0; i < xs.length; i++) ctx.fillRect(X(xs[i]) - bw / 2, Y(Math.max(ys[i], y0)), bw, Y(y0) - Y(Math.max(ys[i], y0)));
  } else {
    ctx.beginPath();
    const step = Math.max(1, Math.floor(xs.length / 1500));
    for (let i = 0; i < xs.length; i += step) {
      const px = X(xs[i]), py = Y(ys[i]);
      if (i === 0) ctx.moveTo(px, py); else ctx.lineTo(px, py);
    }
    ctx.stroke();
  }
  ctx.restore();
}

let plotsDirty = true;
function drawPlots() {
  if (!plotsDirty) return;
  plotsDirty = false;
  lab.plotDraws += 1;
  const t = samples.t;
  const tr = t.length ? niceRange(t[0], t[t.length - 1]) : [0, 1];
  plot($('plot-x'), { xs: t, ys: samples.x, color: '#1f77b4', xr: tr, marks: slipStarts });
  plot($('plot-mu'), { xs: t, ys: samples.mu, color: '#9467bd', xr: tr, marks: slipStarts });
  // the pressure over the last 20 time units (its oscillation is fast)
  const k0 = Math.max(0, t.length - 200);
  plot($('plot-p'), { xs: t.slice(k0), ys: samples.p.slice(k0), color: '#ff7f0e' });
  if (latestSpectrum) {
    const s = latestSpectrum;
    const xs = s.omega.map((w) => w / PI);
    plot($('plot-spec'), {
      xs, ys: s.c_hat, bars: true, color: '#2ca02c', xr: [0, Math.min(8, xs[xs.length - 1])],
      yr: [Math.min(0, ...s.c_hat), Math.max(0.02, ...s.c_hat) * 1.1],
      vlines: [{ x: s.omega_af / PI, color: '#d62728', label: 'ω_AF' }, { x: s.omega_star / PI, color: '#17becf', label: 'ω*', dy: 11 }],
    });
  } else {
    plot($('plot-spec'), { xs: [], ys: [] });
  }
  if (lastFrame) {
    const a = lastFrame.header.angles;
    const xs = a.p_theta.map((_, i) => (i + 0.5) * a.bin_deg);
    plot($('plot-theta'), { xs, ys: a.p_theta, bars: true, color: '#8c564b', xr: [0, 90], yr: [0, Math.max(0.01, ...a.p_theta) * 1.1] });
  }
  plot($('plot-sigma'), { xs: sigmaSeries.t, ys: sigmaSeries.s, color: '#e377c2', marks: slipStarts });
}
setInterval(drawPlots, 250);
window.addEventListener('resize', () => { plotsDirty = true; });

// ---------------------------------------------------------------- data intake
function addSamples(from, list) {
  if (from > nextSample) { fetchHistory(nextSample); return; }
  for (let k = 0; k < list.length; k++) {
    if (from + k < nextSample) continue;
    const s = list[k];
    samples.t.push(s.t); samples.x.push(s.x_top); samples.mu.push(s.mu_eff); samples.p.push(s.pressure);
  }
  nextSample = Math.max(nextSample, from + list.length);
  plotsDirty = true;
}

let fetchingHistory = false;
async function fetchHistory(since) {
  if (fetchingHistory) return;
  fetchingHistory = true;
  try {
    for (;;) {
      const h = await api('GET', `history?since=${since}&max=50000`);
      addSamples(h.from, h.samples);
      if (h.samples.length < 50000) break;
      since = h.from + h.samples.length;
    }
  } catch (e) { showError(e); }
  fetchingHistory = false;
}

function decodeFrame(buf) {
  const dv = new DataView(buf);
  const magic = String.fromCharCode(dv.getUint8(0), dv.getUint8(1), dv.getUint8(2), dv.getUint8(3));
  if (magic !== 'FLF1') return null;
  const hlen = dv.getUint32(4, true);
  const header = JSON.parse(new TextDecoder().decode(new Uint8Array(buf, 8, hlen)));
  const n = header.n;
  let at = Math.ceil((8 + hlen) / 4) * 4;
  const positions = new Float32Array(buf, at, 3 * n); at += 12 * n;
  const speeds = new Float32Array(buf, at, n); at += 4 * n;
  const classes = new Uint8Array(buf, at, n);
  return { header, n, positions, speeds, classes };
}

function onFrame(f) {
  lastFrame = f;
  lab.frames += 1;
  const h = f.header;
  addSamples(h.recent_from, h.recent);
  if (sigmaSeries.t.length === 0 || h.t > sigmaSeries.t[sigmaSeries.t.length - 1]) {
    sigmaSeries.t.push(h.t); sigmaSeries.s.push(h.angles.sigma);
    if (sigmaSeries.t.length > 20000) { sigmaSeries.t.shift(); sigmaSeries.s.shift(); }
  }
  $('status-run').textContent = h.running ? 'running' : 'paused';
  $('status-run').className = 'pill ' + (h.running ? 'running' : 'paused');
  $('status-t').textContent = h.t.toFixed(1);
  $('status-mu').textContent = h.plate.mu_eff.toFixed(4);
  $('status-lz').textContent = h.plate.lz.toFixed(3);
  $('status-waf').textContent = (h.omega_af / PI).toFixed(3);
  $('sim-rate').textContent = h.running ? h.sim_rate.toFixed(2) : '0 (paused)';
  $('status-slip').classList.toggle('hidden', !h.slipping);
  const p = h.perturbation;
  $('status-pert').classList.toggle('hidden', !p.enabled);
  $('pert-server').textContent = p.enabled
    ? `${p.form}, A = ${(100 * p.amplitude).toFixed(1)} %, ω = ${p.omega_over_pi.toFixed(3)}π, p/p₀ = ${p.pressure_factor.toFixed(4)}`
    : (p.amplitude_now > 0 ? 'ramping off' : 'off');
  $('pert-server').dataset.amplitude = p.enabled ? p.amplitude : 0;
  $('pert-server').dataset.omega = p.omega;
  if (latestSpectrum === null && h.spectrum_id > 0) loadSpectrum();
  drawFrame(f);
  plotsDirty = true;
}

async function loadSpectrum() {
  try {
    latestSpectrum = await api('GET', 'spectrum/latest');
    const s = latestSpectrum;
    $('spectrum-status').textContent =
      `t = ${s.t.toFixed(1)}: ω* = ${(s.omega_star / PI).toFixed(2)}π, ω_AF = ${(s.omega_af / PI).toFixed(2)}π, peak ${s.peak.toFixed(3)}, Σ = ${s.bin_sum.toFixed(3)}`;
    plotsDirty = true;
  } catch (e) { /* none yet */ }
}

function onEvent(ev) {
  switch (ev.event) {
    case 'slip_start': slipStarts.push(ev.t); $('status-slips').textContent = String(slipStarts.length); break;
    case 'spectrum_done': latestSpectrum = null; loadSpectrum(); break;
    case 'error': showError(new Error(ev.message)); break;
    case 'state':
      if (ev.what === 'reset' || ev.what === 'snapshot restored') restart();
      break;
    default: break;
  }
}

let ws = null;
function connect() {
  const url = `${location.protocol === 'https:' ? 'wss' : 'ws'}://${location.host}${location.pathname.replace(/[^/]*$/, '')}api/ws`;
  ws = new WebSocket(url);
  ws.binaryType = 'arraybuffer';
  ws.onopen = () => { $('status-conn').textContent = 'live'; $('status-conn').className = 'pill on'; };
  ws.onclose = () => {
    $('status-conn').textContent = 'disconnected'; $('status-conn').className = 'pill off';
    setTimeout(connect, 1500);
  };
  ws.onerror = () => {};
  ws.onmessage = (m) => {
    if (typeof m.data === 'string') {
      try { onEvent(JSON.parse(m.data)); } catch { /* ignore */ }
    } else {
      const f = decodeFrame(m.data);
      if (f) onFrame(f);
    }
  };
}

async function restart() {
  samples.t = []; samples.x = []; samples.mu = []; samples.p = [];
  nextSample = 0; sigmaSeries.t = []; sigmaSeries.s = [];
  const st = await api('GET', 'state');
  slipStarts = (st.slips || []).map((s) => s.t_start);
  if (st.slip_in_progress_since != null) slipStarts.push(st.slip_in_progress_since);
  $('status-slips').textContent = String(slipStarts.length);
  await fetchHistory(0);
  plotsDirty = true;
}

// ---------------------------------------------------------------- controls
$('start').onclick = () => api('POST', 'start').catch(showError);
$('pause').onclick = () => api('POST', 'pause').catch(showError);
$('reset').onclick = () => api('POST', 'reset').catch(showError);
$('colour-by').onchange = (e) => { colourBy = e.target.value; if (lastFrame) drawFrame(lastFrame); };

function showSliders() {
  $('amp-val').textContent = Number($('amp').value).toFixed(1);
  $('omega-val').textContent = Number($('omega').value).toFixed(2);
}
let perturbTimer = null;
function sendPerturbation() {
  clearTimeout(perturbTimer);
  perturbTimer = setTimeout(() => {
    if ($('perturb-on').checked) {
      api('POST', 'perturb', { amplitude: Number($('amp').value) / 100, omega: Number($('omega').value) * PI, form: $('form').value })
        .catch(showError);
    } else {
      api('DELETE', 'perturb').catch(showError);
    }
  }, 120);
}
for (const id of ['amp', 'omega']) $(id).addEventListener('input', () => { showSliders(); if ($('perturb-on').checked) sendPerturbation(); });
$('form').onchange = () => { if ($('perturb-on').checked) sendPerturbation(); };
$('perturb-on').onchange = sendPerturbation;
$('omega-af').onclick = () => {
  if (!lastFrame) return;
  $('omega').value = (lastFrame.header.omega_af / PI).toFixed(2);
  showSliders();
  if ($('perturb-on').checked) sendPerturbation();
};
$('speed').onchange = (e) => {
  const v = e.target.value;
  api('POST', 'speed', { real_time_factor: v === '' ? null : Number(v) }).catch(showError);
};
$('spectrum-now').onclick = async () => {
  try {
    const r = await api('POST', 'spectrum', {});
    $('spectrum-status').textContent = `replica #${r.id} from t = ${r.t.toFixed(1)} running (window ${r.window} time units)…`;
  } catch (e) { $('spectrum-status').textContent = e.message; }
};
$('snapshot-upload').onchange = async (e) => {
  const file = e.target.files[0];
  if (!file) return;
  try {
    const buf = await file.arrayBuffer();
    await api('POST', 'snapshot', buf, true);
    $('file-status').textContent = `restored ${file.name}`;
  } catch (err) { showError(err); }
  e.target.value = '';
};
$('recording-download').onclick = async (e) => {
  // check first, so a server without --record gives a message instead of a broken download
  const r = await fetch('api/recording', { method: 'HEAD' }).catch(() => null);
  if (r && r.status === 404) { e.preventDefault(); $('file-status').textContent = 'not recording: start the server with --record FILE.rrd'; }
};

// ---------------------------------------------------------------- start
async function main() {
  showSliders();
  try {
    buildScene(await api('GET', 'geometry'));
    const st = await api('GET', 'state');
    $('omega').value = Math.min(4, Math.max(0.2, st.omega_af / PI)).toFixed(2);
    showSliders();
    await restart();
  } catch (e) { showError(e); }
  resize();
  animate();
  connect();
}
main();
