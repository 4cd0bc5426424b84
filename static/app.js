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
let slipSpans = [];     // [{a: start, b: end or null while open}] of this run's slips
let slipList = [];      // this run's finished slips (the state lists the latest; events add)
let slipListShown = -1;
let slipEvents = 0;     // slip events seen: the list redraws when it changes
let basePressure = null; // the state's pressure without perturbation [k_m/d]
let thetaBefore = null, thetaBeforeAt = null;  // P(θ) when the perturbation was switched on
let perturbedBefore = false;
let prevAngles = null, prevAnglesAt = null;
let latestSpectrum = null;
let shownSpectrum = 0;   // id of the spectrum drawn (the frame carries the latest finished id)
let presets = [];       // GET /api/presets: [{name, summary}]
let slipTotal = 0;      // slips started since the start state (the state lists only the latest)
let recording = null;    // path of the server's recording, if any
let lastFrame = null;
let geometry = null;
let colourBy = 'class';
let needsRender = true;
// what end-to-end tests (and curious users, in the console) can read
let along = null;        // GET /api/spectra/along: Ĉ(t, ω_j) of the spectra along the run
let scanStatus = null;   // GET /api/scan: the running or last resonance scan
let knockStatus = null;  // GET /api/knock: the running or last knock
let modeStatus = null;   // GET /api/mode: the mode being computed, or the last one
let modeShown = false;   // the 3D view animates the mode instead of the run
const seis = { t: [], f: [] };   // the seismogram (bottom plate's normal force), last 50 time units
let song = null;         // GET /api/song: the live spectrogram's windows (kept: the last 50)
const audio = { ctx: null, gain: null, source: null, loops: 0, rings: 0 };
const lab = {
  samples, sigmaSeries, seis, frames: 0, modeFrames: 0, plotDraws: 0, errors: [], ms: { frame: 0, plot: 0, render: 0 },
  along: () => along, scan: () => scanStatus, knock: () => knockStatus, song: () => song,
  mode: () => ({ status: modeStatus, shown: modeShown, animating: modeAnimating() }),
  drawn: () => (grains ? grains.geometry.attributes.position.array : null),
  lastFrame: () => lastFrame,
  spectrum: () => latestSpectrum,
  spring: () => (springLine ? { from: springLine.geometry.attributes.position.array[0], to: driveBox.position.x, ref: springRef } : null),
  slipSpans: () => slipSpans,
  audio: () => ({ state: audio.ctx ? audio.ctx.state : 'none', playing: !!audio.source, loops: audio.loops, rings: audio.rings }),
};
window.faultLab = lab;
// the page's errors, the latest 100 (a test reads them; a drawing that fails every frame
// must not grow them without end)
const noteError = (m) => { lab.errors.push(m); if (lab.errors.length > 100) lab.errors.shift(); };
window.addEventListener('error', (e) => noteError(String(e.message || e.type)), true);
window.addEventListener('unhandledrejection', (e) => noteError(String(e.reason)));

// ---------------------------------------------------------------- REST helpers
// A lab served off loopback needs its token: the address it prints carries it in the
// fragment (#token=…), which the browser never sends to the server; every request carries it.
const token = new URLSearchParams(location.hash.slice(1)).get('token');
const withToken = (url) => (token ? `${url}${url.includes('?') ? '&' : '?'}token=${encodeURIComponent(token)}` : url);
for (const id of ['snapshot-download', 'recording-download']) {
  const a = document.getElementById(id);
  if (a) a.href = withToken(a.getAttribute('href'));
}

async function api(method, path, body, raw) {
  const opts = { method, headers: {} };
  if (token) opts.headers.Authorization = `Bearer ${token}`;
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

// Spheres are drawn as shaded point sprites (sphere impostors): one vertex per sphere, cheap
// enough for laptops and projectors without a GPU.
const sphereVS = `
  attribute float radius;
  attribute vec3 color;
  uniform float scale;
  varying vec3 vColor;
  void main() {
    vec4 mv = modelViewMatrix * vec4(position, 1.0);
    gl_Position = projectionMatrix * mv;
    gl_PointSize = max(2.0, radius * scale / -mv.z);
    vColor = color;
  }`;
const sphereFS = `
  varying vec3 vColor;
  void main() {
    vec2 p = gl_PointCoord * 2.0 - 1.0;
    float r2 = dot(p, p);
    if (r2 > 1.0) discard;
    vec3 n = vec3(p.x, -p.y, sqrt(1.0 - r2));
    float diff = max(dot(n, normalize(vec3(-0.4, 0.6, 0.7))), 0.0);
    float spec = pow(max(dot(n, normalize(vec3(-0.2, 0.3, 1.0))), 0.0), 24.0);
    gl_FragColor = vec4(vColor * (0.3 + 0.8 * diff) + 0.25 * spec, 1.0);
  }`;
const sphereUniforms = { scale: { value: 600 } };
function sphereCloud(n) {
  const g = new THREE.BufferGeometry();
  g.setAttribute('position', new THREE.BufferAttribute(new Float32Array(3 * n), 3));
  g.setAttribute('color', new THREE.BufferAttribute(new Float32Array(3 * n), 3));
  g.setAttribute('radius', new THREE.BufferAttribute(new Float32Array(n), 1));
  const m = new THREE.ShaderMaterial({ uniforms: sphereUniforms, vertexShader: sphereVS, fragmentShader: sphereFS });
  const pts = new THREE.Points(g, m);
  pts.frustumCulled = false;
  return pts;
}
let grains = null, bottomPts = null, topPts = null, boxEdges = null, springLine = null, driveBox = null, postBox = null;
let springRef = null;   // the spring's stretch [d] at the scene's first frame: drawn as 3 d
const tmpC = new THREE.Color();
const BACKBONE = new THREE.Color(0x6e8cbe), RATTLER = new THREE.Color(0xf08c28), PLATE = new THREE.Color(0x9a9a9a);

function buildScene(g) {
  // a restored state may have another box or another number of grains: the old scene goes
  for (const o of [grains, bottomPts, topPts, boxEdges, springLine, driveBox, postBox]) {
    if (!o) continue;
    scene.remove(o); o.geometry.dispose(); o.material.dispose();
  }
  geometry = g;
  const n = g.n_grains;
  grains = sphereCloud(n);
  grains.geometry.attributes.radius.array.set(g.grain_radii);
  scene.add(grains);
  bottomPts = sphereCloud(g.bottom.length);
  g.bottom.forEach((p, k) => {
    bottomPts.geometry.attributes.position.array.set(p, 3 * k);
    PLATE.toArray(bottomPts.geometry.attributes.color.array, 3 * k);
    bottomPts.geometry.attributes.radius.array[k] = g.plate_radius;
  });
  scene.add(bottomPts);
  topPts = sphereCloud(g.top_offsets.length);
  g.top_offsets.forEach((_, k) => {
    PLATE.toArray(topPts.geometry.attributes.color.array, 3 * k);
    topPts.geometry.attributes.radius.array[k] = g.plate_radius;
  });
  scene.add(topPts);
  // the periodic box outline
  const box = new THREE.BoxGeometry(g.lx, g.ly, 12);
  boxEdges = new THREE.LineSegments(new THREE.EdgesGeometry(box), new THREE.LineBasicMaterial({ color: 0x3b4a5c }));
  box.dispose();
  boxEdges.position.set(g.lx / 2, g.ly / 2, 6);
  scene.add(boxEdges);
  // the drive: a post on the top plate at the box's right edge, the spring, the block pulled
  // at constant speed (drawn off the periodic box, its length following the spring's stretch)
  const sg = new THREE.BufferGeometry();
  sg.setAttribute('position', new THREE.BufferAttribute(new Float32Array(3 * SPRING_POINTS), 3));
  springLine = new THREE.Line(sg, new THREE.LineBasicMaterial({ color: 0xe9c46a }));
  springLine.frustumCulled = false;
  scene.add(springLine);
  postBox = new THREE.Mesh(new THREE.BoxGeometry(0.4, Math.min(g.ly, 2), 1.4), new THREE.MeshLambertMaterial({ color: 0x9a9a9a }));
  driveBox = new THREE.Mesh(new THREE.BoxGeometry(1.2, Math.min(g.ly, 2), 1.2), new THREE.MeshLambertMaterial({ color: 0x2e9d55 }));
  scene.add(postBox); scene.add(driveBox);
  springRef = null;
  frameCamera(g, 11);
  // the first frame drawn into this scene frames the camera on its layer
  cameraFramed = false;
}
let cameraFramed = false;

// The view of the default box (lx = 20, the top plate at z ≈ 11) from the front, scaled to
// this box and this layer's height `zTop` [d].
const SPRING_POINTS = 42;
// The spring from the post (x = lx, on the top plate) to the drive block, a zigzag of
// 3 d · stretch / its first stretch (bounded to 0.5–12 d), at the top plate's height `z`.
function drawSpring(plate, z) {
  if (!springLine || !geometry) return;
  const g = geometry, stretch = plate.tether_x - plate.x_top;
  if (springRef == null || !(springRef > 0)) springRef = Math.max(1e-6, Math.abs(stretch));
  const len = Math.min(12, Math.max(0.5, 3 * stretch / springRef));
  const x0 = g.lx + 0.2, zc = z + 0.2, y = g.ly / 2;
  postBox.position.set(x0, y, zc);
  driveBox.position.set(x0 + 0.8 + len, y, zc);
  const a = springLine.geometry.attributes.position.array;
  for (let k = 0; k < SPRING_POINTS; k++) {
    const f = k / (SPRING_POINTS - 1);
    const wiggle = k === 0 || k === SPRING_POINTS - 1 ? 0 : (k % 2 ? 0.35 : -0.35);
    a[3 * k] = x0 + 0.2 + f * len; a[3 * k + 1] = y; a[3 * k + 2] = zc + wiggle;
  }
  springLine.geometry.attributes.position.needsUpdate = true;
}

// The camera in front of the box, a little above it, at the distance that fits the box and,
// right of it, the spring and the drive (about 5 d) into the view of its aspect, with a
// margin. A view the user has turned or zoomed is left alone when the window changes.
let cameraMoved = false, framedFor = null;
function frameCamera(g, zTop) {
  const width = g.lx + 5, height = Math.max(zTop, 4) + 2;
  const half = Math.tan((camera.fov * Math.PI / 180) / 2);
  const fit = Math.max(height / 2 / half, width / 2 / (half * Math.max(camera.aspect, 0.3)));
  const dist = 1.3 * fit + g.ly / 2;
  const tilt = Math.atan2(8.5, 28.5);
  // aimed a little below the layer's middle: the legend covers the view's bottom edge
  const zAim = zTop / 2 - 0.08 * height;
  controls.target.set(width / 2 - 0.5, g.ly / 2, zAim);
  camera.position.set(width / 2 - 0.5, g.ly / 2 - dist * Math.cos(tilt), zAim + dist * Math.sin(tilt));
  controls.update();
  framedFor = [g, zTop];
  cameraMoved = false;
  needsRender = true;
}
controls.addEventListener('start', () => { cameraMoved = true; });

function speedColour(v, out) {
  // log scale from 1e-4 to 1e-1 d/time: blue → yellow → red
  const s = Math.min(1, Math.max(0, (Math.log10(Math.max(v, 1e-6)) + 4) / 3));
  out.setHSL(0.66 * (1 - s), 0.85, 0.5);
  return out;
}

function drawFrame(f) {
  // while the mode is shown the view is the mode's; the run's returns when it is switched off
  if (!grains || modeAnimating()) return;
  const n = f.n, g = geometry;
  // a frame of a state of another size, before the page has its geometry: not drawn
  if (n !== g.n_grains) return;
  if (!cameraFramed) { cameraFramed = true; frameCamera(g, f.header.top_plate[2]); }
  grains.geometry.attributes.position.array.set(f.positions);
  const col = grains.geometry.attributes.color.array;
  for (let i = 0; i < n; i++) {
    const c = colourBy === 'speed' ? speedColour(f.speeds[i], tmpC) : (f.classes[i] ? RATTLER : BACKBONE);
    c.toArray(col, 3 * i);
  }
  grains.geometry.attributes.position.needsUpdate = true;
  grains.geometry.attributes.color.needsUpdate = true;
  const [cx, cy, cz] = f.header.top_plate;
  const tp = topPts.geometry.attributes.position.array;
  g.top_offsets.forEach((o, k) => {
    let x = (cx + o[0]) % g.lx; if (x < 0) x += g.lx;
    let y = (cy + o[1]) % g.ly; if (y < 0) y += g.ly;
    tp[3 * k] = x; tp[3 * k + 1] = y; tp[3 * k + 2] = cz + o[2];
  });
  topPts.geometry.attributes.position.needsUpdate = true;
  drawSpring(f.header.plate, cz);
  needsRender = true;
}

function resize() {
  const w = view.clientWidth, h = view.clientHeight;
  renderer.setSize(w, h, false);
  camera.aspect = w / Math.max(h, 1);
  camera.updateProjectionMatrix();
  // point size in pixels = radius · (viewport height) · P₁₁ / depth
  sphereUniforms.scale.value = h * renderer.getPixelRatio() * camera.projectionMatrix.elements[5];
  if (framedFor && !cameraMoved) frameCamera(...framedFor);
  needsRender = true;
}
new ResizeObserver(resize).observe(view);
// render on demand (a new frame, a camera move, a resize), not every animation frame
controls.addEventListener('change', () => { needsRender = true; });
let lastRender = 0;
function animate(now) {
  controls.update();
  if (modeAnimating() && (now === undefined || now - lastRender > 50)) animateMode(now || 0);
  // at most 20 renders per second: enough for 30 Hz data, light on laptops without a GPU
  if (needsRender && (now === undefined || now - lastRender > 50)) {
    needsRender = false; lastRender = now || 0;
    const t0 = performance.now(); renderer.render(scene, camera); lab.ms.render += performance.now() - t0;
  }
  requestAnimationFrame(animate);
}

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

// The range of the data with a margin of `pad` of its span on each side (none for time axes:
// the ends are the data's own); a flat series gets a small span around its value.
function niceRange(lo, hi, pad = 0.05) {
  if (!isFinite(lo) || !isFinite(hi)) return [0, 1];
  if (hi - lo <= 1e-9 * Math.max(Math.abs(lo), Math.abs(hi), 1e-300)) { const d = Math.abs(hi) * 0.01 + 1e-6; return [lo - d, hi + d]; }
  const p = pad * (hi - lo);
  return [lo - p, hi + p];
}

function fmt(v) {
  const a = Math.abs(v);
  if (a !== 0 && (a < 1e-2 || a >= 1e4)) return v.toExponential(1);
  return a >= 100 ? v.toFixed(0) : a >= 10 ? v.toFixed(1) : v.toFixed(2);
}

// Ticks at 1, 2 or 5 × 10^k inside [lo, hi], about `n` of them, with labels of as many
// decimals as the step needs.
function niceTicks(lo, hi, n) {
  const span = hi - lo;
  if (!(span > 0) || !isFinite(span)) return [];
  const raw = span / Math.max(1, n);
  const mag = Math.pow(10, Math.floor(Math.log10(raw)));
  const step = [1, 2, 5, 10].map((m) => m * mag).find((s) => s >= raw) || 10 * mag;
  const dec = Math.max(0, -Math.floor(Math.log10(step) + 1e-9));
  const out = [];
  const k0 = Math.ceil(lo / step - 1e-9);
  for (let k = k0; k <= k0 + 100; k++) {
    const v = k * step;
    if (v > hi + 1e-9 * step) break;
    const a = Math.abs(v);
    out.push({ v, label: a !== 0 && (a >= 1e5 || a < 1e-3) ? v.toExponential(0) : (Math.abs(v) < step / 2 ? 0 : v).toFixed(Math.min(dec, 4)) });
  }
  return out;
}

// Nice ticks, asking for more until there are two (a narrow range between two round values)
function ticksAtLeastTwo(lo, hi, n) {
  let t = niceTicks(lo, hi, n);
  for (let k = 2; t.length < 2 && k <= 16; k *= 2) t = niceTicks(lo, hi, n * k);
  return t;
}

// The plots' font size [px]: larger in the classroom view, for a projector.
const plotFont = () => (document.body.classList.contains('classroom') ? 14 : 11);

// opts: {xs, ys, color, xr, yr, marks: [x], spans: [{a, b, color}], strip: [{a, b}], bars: bool,
// vlines: [{x, color, label}], xlabel, outline: {xs, ys}}
// A panel's frame: the canvas cleared, the plot area outlined, ticks with values on both
// axes and the x axis's name; returns the context, the margins and the maps to pixels.
function axes(canvas, [x0, x1], [y0, y1], xlabel) {
  const { ctx, w, h } = setupCanvas(canvas);
  const fs = plotFont();
  ctx.font = `${fs}px system-ui`;
  const yt = ticksAtLeastTwo(y0, y1, Math.max(2, Math.floor(h / (3 * fs))));
  const L = Math.max(30, 8 + Math.max(...yt.map((t) => ctx.measureText(t.label).width), 10)), R = 8, T = 6, B = fs + 8;
  const X = (x) => L + (x - x0) / (x1 - x0) * (w - L - R);
  const Y = (y) => h - B - (y - y0) / (y1 - y0) * (h - T - B);
  ctx.strokeStyle = '#c8ced6'; ctx.lineWidth = 1;
  ctx.strokeRect(L, T, w - L - R, h - T - B);
  ctx.fillStyle = '#4a5560';
  ctx.textAlign = 'right'; ctx.textBaseline = 'middle';
  for (const t of yt) {
    const py = Y(t.v);
    ctx.beginPath(); ctx.moveTo(L - 4, py); ctx.lineTo(L, py); ctx.stroke();
    ctx.fillText(t.label, L - 6, Math.min(h - B, Math.max(T + fs / 2, py)));
  }
  // the x axis's name at its right end; tick labels keep clear of it
  ctx.textBaseline = 'alphabetic';
  const nameW = xlabel ? ctx.measureText(xlabel).width + 10 : 0;
  if (xlabel) { ctx.textAlign = 'right'; ctx.fillStyle = '#1d232b'; ctx.fillText(xlabel, w - R, h - 3); ctx.fillStyle = '#4a5560'; }
  const xt = ticksAtLeastTwo(x0, x1, Math.max(2, Math.floor((w - L - R) / (7 * fs))));
  ctx.textAlign = 'center';
  for (const t of xt) {
    const px = X(t.v);
    ctx.beginPath(); ctx.moveTo(px, h - B); ctx.lineTo(px, h - B + 4); ctx.stroke();
    const half = ctx.measureText(t.label).width / 2;
    if (px + half > w - R - nameW || px - half < L - 12) continue;
    ctx.fillText(t.label, px, h - 3);
  }
  return { ctx, w, h, L, R, T, B, X, Y };
}

// The smallest and largest finite value of an array, by a loop (spreading a long history into
// Math.min overflows the call stack)
function extent(a) {
  let lo = Infinity, hi = -Infinity;
  for (const v of a) { if (v < lo) lo = v; if (v > hi) hi = v; }
  return [lo, hi];
}
function plot(canvas, opts) {
  const xs = opts.xs, ys = opts.ys;
  let [x0, x1] = opts.xr || niceRange(...extent(xs), 0);
  const [y0, y1] = opts.yr || niceRange(...extent(ys));
  if (!xs.length) { x0 = 0; x1 = 1; }
  const { ctx, w, h, L, R, T, B, X, Y } = axes(canvas, [x0, x1], [y0, y1], opts.xlabel);
  ctx.save();
  ctx.beginPath(); ctx.rect(L, T, w - L - R, h - T - B); ctx.clip();
  // slips shaded from their start to their end (an open one to the right edge)
  for (const sp of (opts.spans || [])) {
    const a = Math.max(x0, sp.a), b = Math.min(x1, sp.b == null ? x1 : sp.b);
    if (b < a) continue;
    ctx.fillStyle = sp.color || 'rgba(214, 39, 40, 0.16)';
    ctx.fillRect(X(a), T, Math.max(1.5, X(b) - X(a)), h - T - B);
  }
  // the perturbation's on periods: a strip along the bottom of the plot
  for (const sp of (opts.strip || [])) {
    const a = Math.max(x0, sp.a), b = Math.min(x1, sp.b);
    if (b < a) continue;
    ctx.fillStyle = '#e9b824';
    ctx.fillRect(X(a), h - B - 6, Math.max(1.5, X(b) - X(a)), 6);
  }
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
  const outline = opts.outline;
  if (opts.bars) {
    const bw = Math.max(1, (X(xs[1] ?? 1) - X(xs[0] ?? 0)) * 0.85);
    for (let i = 0; i < xs.length; i++) ctx.fillRect(X(xs[i]) - bw / 2, Y(Math.max(ys[i], y0)), bw, Y(y0) - Y(Math.max(ys[i], y0)));
    // another histogram over the bars, as a step outline (P(θ) before the perturbation)
    if (outline) {
      ctx.strokeStyle = '#4a5560'; ctx.lineWidth = 1.5; ctx.setLineDash([4, 2]);
      ctx.beginPath();
      outline.xs.forEach((x, i) => {
        const a = X(x) - bw / 0.85 / 2, b = X(x) + bw / 0.85 / 2, py = Y(Math.max(outline.ys[i], y0));
        if (i === 0) ctx.moveTo(a, Y(y0));
        ctx.lineTo(a, py); ctx.lineTo(b, py);
        if (i === outline.xs.length - 1) ctx.lineTo(b, Y(y0));
      });
      ctx.stroke(); ctx.setLineDash([]);
    }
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
// The perturbation's on periods from the pressure history: where the applied pressure differs
// from the base (its oscillation passes through the base: gaps under 2 time units are bridged).
function perturbedSpans() {
  const out = [];
  if (!basePressure) return out;
  let open = null, last = null;
  for (let k = 0; k < samples.t.length; k++) {
    const t = samples.t[k];
    if (Math.abs(samples.p[k] / basePressure - 1) > 1e-9) {
      if (open != null && t - last > 2) { out.push({ a: open, b: last }); open = null; }
      if (open == null) open = t;
      last = t;
    }
  }
  if (open != null) out.push({ a: open, b: last });
  return out;
}
function shownGroup() { return document.body.classList.contains('classroom') ? 'slip' : $('plots').dataset.group; }
function drawPlots() {
  if (!plotsDirty) return;
  plotsDirty = false;
  lab.plotDraws += 1;
  const group = shownGroup();
  const t = samples.t;
  const tr = t.length ? niceRange(t[0], t[t.length - 1], 0) : [0, 1];
  if (group === 'slip') {
    const strip = perturbedSpans();
    lab.perturbedSpans = strip.length;
    plot($('plot-x'), { xs: t, ys: samples.x, color: '#1f77b4', xr: tr, spans: slipSpans, strip, xlabel: 't' });
    plot($('plot-mu'), { xs: t, ys: samples.mu, color: '#9467bd', xr: tr, spans: slipSpans, strip, xlabel: 't' });
    // the pressure over the last 20 time units (its oscillation is fast)
    const k0 = Math.max(0, t.length - 200);
    plot($('plot-p'), { xs: t.slice(k0), ys: samples.p.slice(k0), color: '#ff7f0e', xlabel: 't' });
  }
  if (group === 'vib') {
    if (latestSpectrum) {
      const s = latestSpectrum;
      const xs = s.omega.map((w) => w / PI);
      plot($('plot-spec'), {
        xs, ys: s.c_hat, bars: true, color: '#2ca02c', xr: [0, Math.min(8, xs[xs.length - 1])], xlabel: 'ω/π',
        yr: [Math.min(0, ...s.c_hat), Math.max(0.02, ...s.c_hat) * 1.1],
        vlines: [{ x: s.omega_af / PI, color: '#d62728', label: 'ω_AF' }, { x: s.omega_star / PI, color: '#17becf', label: 'ω*', dy: 11 }]
          .concat(omegaRing == null ? [] : [{ x: omegaRing / PI, color: '#2a9d8f', label: 'ω_ring', dy: 22 }]),
      });
      $('spec-note').textContent = `ω* is the largest bin after bin 0: Ĉ at ω = 0 (here ${s.c_hat[0].toFixed(2)}) holds the grains' drift over the window, not a vibration, and is left out of ω*. Bars drawn to 8π; bin width ${(s.omega[1] / PI).toFixed(3)}π.`;
    } else {
      plot($('plot-spec'), { xs: [], ys: [], xlabel: 'ω/π' });
    }
    if (lastFrame) {
      const a = lastFrame.header.angles;
      const xs = a.p_theta.map((_, i) => (i + 0.5) * a.bin_deg);
      const before = thetaBefore && thetaBefore.length === xs.length ? { xs, ys: thetaBefore } : null;
      plot($('plot-theta'), {
        xs, ys: a.p_theta, bars: true, color: '#8c564b', xr: [0, 90], xlabel: 'θ [°]', outline: before,
        yr: [0, Math.max(0.01, ...a.p_theta, ...(before ? before.ys : [])) * 1.1],
      });
      $('theta-key').textContent = before ? `dashed: at t = ${thetaBeforeAt.toFixed(1)}, before the perturbation` : 'switch the perturbation on to keep the distribution before it as an outline';
    }
    plot($('plot-sigma'), { xs: sigmaSeries.t, ys: sigmaSeries.s, color: '#e377c2', spans: slipSpans, xlabel: 't' });
    drawAlong();
  }
  if (group === 'scan') drawScan();
  if (group === 'seis') { drawSeismogram(); drawSpectrogram(); }
  if (group === 'knock') drawKnock();
  if (group === 'slip') drawSlipList();
}
function drawSlipList() {
  if (slipEvents === slipListShown) return;
  slipListShown = slipEvents;
  const rows = [];
  const open = slipSpans.find((sp) => sp.b == null);
  if (open) rows.push(`<tr class="open"><td>${open.a.toFixed(1)}</td><td colspan="4">slipping…</td></tr>`);
  for (const sl of slipList.slice(-100).reverse()) {
    rows.push(`<tr><td>${sl.t_start.toFixed(1)}</td><td>${sl.duration.toFixed(2)}</td><td>${sl.dx.toFixed(3)}</td><td>${sl.v_max.toFixed(3)}</td><td>${sl.d_mu.toFixed(4)}</td></tr>`);
  }
  $('slip-rows').innerHTML = rows.join('');
  $('slips-key').textContent = slipTotal
    ? `${slipTotal} since the start state; the latest ${Math.min(100, slipList.length)} listed, newest first`
    : 'none yet';
}
setInterval(() => { const t0 = performance.now(); drawPlots(); lab.ms.plot += performance.now() - t0; }, 250);

// Ĉ is not bounded (C(t, t') can exceed 1 when the velocities grow during a replica, e.g. at a
// slip): the axis spans the 2nd–98th percentiles of the values with a margin, and points beyond
// it are drawn on the edge as open triangles, so one outlier never flattens the panel.
function robustRange(values) {
  const v = values.filter(Number.isFinite).sort((a, b) => a - b);
  if (!v.length) return [0, 1];
  const q = (p) => v[Math.min(v.length - 1, Math.max(0, Math.round(p * (v.length - 1))))];
  let [lo, hi] = [Math.min(0, q(0.02)), q(0.98)];
  if (hi - lo < 1e-6) hi = lo + 1e-3;
  const pad = 0.1 * (hi - lo);
  return [lo - pad, hi + pad];
}

const ALONG_COLOURS = ['#1f77b4', '#2ca02c', '#9467bd', '#d62728', '#17becf'];
function drawAlong() {
  const c = $('plot-along');
  if (!along || !along.points.length) { plot(c, { xs: [], ys: [] }); return; }
  const pts = along.points;
  const labels = [...along.bins.map((j) => `j=${j}`), 'ω_AF', `ω* (j=${along.modal_bin})`];
  $('along-key').innerHTML = labels.map((l, k) => `<b style="color:${ALONG_COLOURS[k]}">${l}</b>`).join(' · ') +
    (along.skipped ? ` <span class="small">(${along.skipped} skipped)</span>` : '');
  const wj = along.bins.map((j) => `${(j * along.bin_width / PI).toFixed(2)}π`).join(', ');
  $('along-note').textContent = `The paper's Fig. 1 bins: ω_j = j·dω with j = ${along.bins.join(', ')} (${wj}; dω = ${(along.bin_width / PI).toFixed(3)}π = 2π over the replica's window), beside the bin of ω_AF and the modal ω*.` +
    (along.skipped ? ` ${along.skipped} skipped: a replica falls due every 5 time units, and one due while the previous still runs is skipped (this machine's speed).` : '');
  const all = pts.flatMap((p) => p.c_hat);
  const yr = robustRange(all);
  const xs = pts.map((p) => p.t);
  const xr = niceRange(Math.min(...xs, samples.t[0] ?? xs[0]), Math.max(...xs, samples.t[samples.t.length - 1] ?? xs[0]), 0);
  const { ctx, w, h, L, R, T, B, X, Y } = axes(c, xr, yr, 't');
  ctx.save(); ctx.beginPath(); ctx.rect(L, T - 4, w - L - R, h - T - B + 8); ctx.clip();
  ctx.strokeStyle = '#e8893a'; ctx.setLineDash([4, 3]);
  for (const m of slipStarts) { if (m >= xr[0] && m <= xr[1]) { ctx.beginPath(); ctx.moveTo(X(m), T); ctx.lineTo(X(m), h - B); ctx.stroke(); } }
  ctx.setLineDash([]);
  let clipped = 0;
  for (let k = 0; k < 5; k++) {
    ctx.strokeStyle = ALONG_COLOURS[k]; ctx.fillStyle = ALONG_COLOURS[k]; ctx.lineWidth = 1.2;
    ctx.beginPath();
    let open = false;
    for (const p of pts) {
      const v = p.c_hat[k];
      if (!Number.isFinite(v)) { open = false; continue; }
      const y = Math.min(yr[1], Math.max(yr[0], v));
      const px = X(p.t), py = Y(y);
      if (open) ctx.lineTo(px, py); else ctx.moveTo(px, py);
      open = true;
    }
    ctx.stroke();
    for (const p of pts) {
      const v = p.c_hat[k];
      if (Number.isFinite(v) && v >= yr[0] && v <= yr[1]) { ctx.beginPath(); ctx.arc(X(p.t), Y(v), 2, 0, 2 * Math.PI); ctx.fill(); }
    }
    for (const p of pts) {
      const v = p.c_hat[k];
      if (!Number.isFinite(v) || (v >= yr[0] && v <= yr[1])) continue;
      clipped += 1;
      const px = X(p.t), up = v > yr[1], py = up ? T + 1 : h - B - 1;
      ctx.beginPath(); ctx.moveTo(px, py); ctx.lineTo(px - 3, py + (up ? 6 : -6)); ctx.lineTo(px + 3, py + (up ? 6 : -6)); ctx.closePath(); ctx.stroke();
    }
  }
  ctx.restore();
  lab.alongClipped = clipped;
}

// the resonance curve: mean time to the next slip (± its standard error) per form against
// ω/π, the unperturbed copies' mean as a dashed line, ω_AF marked
const FORM_COLOURS = { compressive: '#1f77b4', sin: '#2ca02c' };
function drawScan() {
  const c = $('plot-scan');
  const r = scanStatus && scanStatus.result;
  if (!r || !r.points.length) {
    plot(c, { xs: [], ys: [], xlabel: 'ω/π' }); plot($('plot-scan-response'), { xs: [], ys: [], xlabel: 'ω/π' });
    $('scan-key').textContent = 'run one in the “Resonance scan” panel on the right';
    $('scan-response-key').textContent = '–';
    return;
  }
  const pts = r.points;
  const xs = pts.map((p) => p.omega / PI);
  const tops = pts.map((p) => p.time_to_slip.mean + (Number.isFinite(p.time_to_slip.se) ? p.time_to_slip.se : 0));
  const refT = r.reference.map((o) => o.time_to_slip);
  const ref = refT.reduce((a, b) => a + b, 0) / Math.max(1, refT.length);
  const af = r.omega_af / PI;
  const ring = r.omega_ring == null ? null : r.omega_ring / PI;
  const xr = niceRange(Math.min(...xs, af, ring ?? af), Math.max(...xs, af, ring ?? af));
  // the axis from the data (the horizon only where a copy was censored at it)
  const yr = [0, Math.max(...tops, ref, 1e-9) * 1.05];
  const { ctx, w, h, L, R, T, B, X, Y } = axes(c, xr, yr, 'ω/π');
  ctx.strokeStyle = '#7f7f7f'; ctx.setLineDash([4, 3]);
  ctx.beginPath(); ctx.moveTo(L, Y(ref)); ctx.lineTo(w - R, Y(ref)); ctx.stroke();
  ctx.setLineDash([]);
  ctx.strokeStyle = '#d62728'; ctx.lineWidth = 1.5;
  ctx.beginPath(); ctx.moveTo(X(af), T); ctx.lineTo(X(af), h - B); ctx.stroke();
  ctx.fillStyle = '#d62728'; ctx.textAlign = 'left'; ctx.fillText('ω_AF', X(af) + 3, T + 10);
  if (ring != null) {
    ctx.strokeStyle = '#2a9d8f'; ctx.setLineDash([4, 3]);
    ctx.beginPath(); ctx.moveTo(X(ring), T); ctx.lineTo(X(ring), h - B); ctx.stroke();
    ctx.setLineDash([]);
    ctx.fillStyle = '#2a9d8f'; ctx.fillText('ω_ring', X(ring) + 3, T + 22);
  }
  for (const form of r.options.forms) {
    const fp = pts.filter((p) => p.form === form);
    const col = FORM_COLOURS[form] || '#333';
    ctx.strokeStyle = col; ctx.fillStyle = col; ctx.lineWidth = 1.5;
    ctx.beginPath();
    fp.forEach((p, i) => { const px = X(p.omega / PI), py = Y(p.time_to_slip.mean); if (i) ctx.lineTo(px, py); else ctx.moveTo(px, py); });
    ctx.stroke();
    for (const p of fp) {
      const px = X(p.omega / PI), m = p.time_to_slip.mean, se = Number.isFinite(p.time_to_slip.se) ? p.time_to_slip.se : 0;
      ctx.beginPath(); ctx.arc(px, Y(m), 2.5, 0, 2 * Math.PI); ctx.fill();
      ctx.beginPath(); ctx.moveTo(px, Y(m - se)); ctx.lineTo(px, Y(m + se)); ctx.stroke();
    }
  }
  $('scan-key').innerHTML = r.options.forms.map((f) => `<b style="color:${FORM_COLOURS[f] || '#333'}">${f}</b>`).join(' · ') +
    ` · <span style="color:#7f7f7f">unperturbed ${fmt(ref)}</span> · <b style="color:#d62728">ω_AF (Eq. 1) = ${af.toFixed(2)}π</b>` +
    (ring == null ? '' : ` · <b style="color:#2a9d8f">ω_ring (measured) = ${ring.toFixed(2)}π</b>`) +
    ` · ${r.reference.length} states, censored at ${fmt(r.options.horizon)}` +
    (allCensored(r) ? ` · <b class="warn">every copy reached the horizon without a slip: these times are the horizon, not a response — raise the horizon above the fault's slip interval</b>` : '');
  drawScanResponse(r);
}

function allCensored(r) {
  const n = r.reference.length;
  return n > 0 && r.reference.every((o) => o.censored) && r.points.every((p) => p.censored === n);
}

// Δ⟨θ⟩ and the normal-stress gain per ω, each over its largest size (their units differ), with
// ± se bars, ω_AF and ω_ring marked; the gain's floor (the unperturbed copies') dashed
function drawScanResponse(r) {
  const c = $('plot-scan-response');
  const pts = r.points;
  const ok = (v) => v != null && Number.isFinite(v);
  const top = (f) => Math.max(1e-12, ...pts.map((p) => Math.abs(f(p).mean)).filter(ok));
  const series = [
    { name: 'Δ⟨θ⟩', get: (p) => p.d_theta, col: '#9467bd', unit: '°' },
    { name: 'Δσ', get: (p) => p.d_sigma || { mean: NaN, se: NaN }, col: '#17becf', unit: ' deg²' },
    { name: 'normal-stress gain', get: (p) => p.normal_gain || { mean: NaN, se: NaN }, col: '#e76f51', unit: '' },
  ].map((s) => ({ ...s, scale: top(s.get) }));
  const xs = pts.map((p) => p.omega / PI);
  const af = r.omega_af / PI, ring = r.omega_ring == null ? null : r.omega_ring / PI;
  const xr = niceRange(Math.min(...xs, af, ring ?? af), Math.max(...xs, af, ring ?? af));
  const { ctx, w, h, T, B, X, Y } = axes(c, xr, [-1.1, 1.1], 'ω/π');
  ctx.strokeStyle = '#c8ced6'; ctx.beginPath(); ctx.moveTo(X(xr[0]), Y(0)); ctx.lineTo(X(xr[1]), Y(0)); ctx.stroke();
  for (const [x, col] of [[af, '#d62728'], [ring, '#2a9d8f']]) {
    if (x == null) continue;
    ctx.strokeStyle = col; ctx.setLineDash([4, 3]);
    ctx.beginPath(); ctx.moveTo(X(x), T); ctx.lineTo(X(x), h - B); ctx.stroke();
    ctx.setLineDash([]);
  }
  for (const form of r.options.forms) {
    const fp = pts.filter((p) => p.form === form);
    for (const s of series) {
      ctx.strokeStyle = s.col; ctx.fillStyle = s.col; ctx.lineWidth = 1.5;
      ctx.beginPath();
      let on = false;
      for (const p of fp) {
        const m = s.get(p).mean;
        if (!ok(m)) { on = false; continue; }
        const px = X(p.omega / PI), py = Y(m / s.scale);
        if (on) ctx.lineTo(px, py); else ctx.moveTo(px, py);
        on = true;
      }
      ctx.stroke();
      for (const p of fp) {
        const { mean, se } = s.get(p);
        if (!ok(mean)) continue;
        const px = X(p.omega / PI), e = ok(se) ? se : 0;
        ctx.beginPath(); ctx.arc(px, Y(mean / s.scale), 2.5, 0, 2 * Math.PI); ctx.fill();
        ctx.beginPath(); ctx.moveTo(px, Y((mean - e) / s.scale)); ctx.lineTo(px, Y((mean + e) / s.scale)); ctx.stroke();
      }
    }
    const floor = series[2];
    ctx.strokeStyle = floor.col; ctx.setLineDash([2, 3]); ctx.lineWidth = 1;
    ctx.beginPath();
    let on = false;
    for (const p of fp) {
      const m = p.normal_floor && p.normal_floor.mean;
      if (!ok(m)) { on = false; continue; }
      if (on) ctx.lineTo(X(p.omega / PI), Y(m / floor.scale)); else ctx.moveTo(X(p.omega / PI), Y(m / floor.scale));
      on = true;
    }
    ctx.stroke(); ctx.setLineDash([]);
  }
  $('scan-response-key').innerHTML = series.map((s) => `<b style="color:${s.col}">${s.name}</b> (largest ${fmt(s.scale)}${s.unit})`).join(' · ') +
    ' · gain: the bottom\'s normal-force amplitude at ω over the pressure\'s oscillating force (1: the load carried quasi-statically); dotted, the same lock-in without the perturbation';
}

function showScanStatus() {
  const s = scanStatus;
  $('scan-cancel').disabled = !(s && s.running);
  $('scan-start').disabled = !!(s && s.running);
  if (!s) { $('scan-status').textContent = 'no scan yet'; return; }
  if (s.running) $('scan-status').textContent = `scan ${s.id}: ${s.done} / ${s.total} copies…`;
  else if (s.result) $('scan-status').textContent = `scan ${s.id} done (${s.total} copies, from t = ${s.started_at.toFixed(1)})`;
  else $('scan-status').textContent = `scan ${s.id}: ${s.ended}`;
}

// The scan's horizon follows this run's slips until the user sets one: 1.5 × the median time
// between slip starts (a stick state lies somewhere in its stick phase, so its unperturbed
// copy slips within one interval, and half an interval more leaves room for a perturbation
// that delays it), within the server's 20–200; with fewer than three slips it stays 30.
let horizonTouched = false;
$('scan-horizon').addEventListener('input', () => {
  horizonTouched = true;
  $('scan-horizon-note').textContent = 'horizon set by hand';
});
function suggestHorizon() {
  if (horizonTouched) return;
  const gaps = [];
  for (let k = 1; k < slipStarts.length; k++) gaps.push(slipStarts[k] - slipStarts[k - 1]);
  if (gaps.length < 2) {
    // before three slips of its own, the run's model's slip rate, if the study measured it
    const model = presets.find((q) => q.name === presetModel);
    const rate = model && model.slips_per_1000;
    if (rate) {
      const interval = 1000 / rate;
      const h = Math.min(200, Math.max(20, Math.round(1.5 * interval)));
      $('scan-horizon').value = String(h);
      $('scan-horizon-note').innerHTML = `horizon ${h}: 1.5 × ${presetModel}'s time between slips (${interval.toFixed(0)}, ${rate} per 1000 in the study)` +
        (1.5 * interval > 200 ? ', capped at 200: <b class="warn">most copies will reach the horizon without a slip</b>' : '') + '; this run\'s own once it has slipped three times';
      return;
    }
    $('scan-horizon').value = '30';
    $('scan-horizon-note').textContent = 'horizon 30 until this run has slipped three times; then 1.5 × its median time between slips';
    return;
  }
  gaps.sort((a, b) => a - b);
  const median = gaps.length % 2 ? gaps[(gaps.length - 1) / 2] : 0.5 * (gaps[gaps.length / 2 - 1] + gaps[gaps.length / 2]);
  const h = Math.min(200, Math.max(20, Math.round(1.5 * median)));
  $('scan-horizon').value = String(h);
  $('scan-horizon-note').textContent = `horizon ${h}: 1.5 × the median time between this run's ${slipStarts.length} slips (${median.toFixed(1)})` +
    (1.5 * median > 200 ? ', capped at 200: expect copies censored at the horizon' : '');
}

async function fetchScan() {
  try { takeScan(await api('GET', 'scan')); } catch (e) { showError(e); }
  showScanStatus();
  plotsDirty = true;
}

$('scan-start').onclick = async () => {
  const num = (id) => Number($(id).value);
  const req = { omega_from: num('scan-from'), omega_to: num('scan-to'), omegas: num('scan-n'), states: num('scan-states'), horizon: num('scan-horizon') };
  req.window = Math.min(10, req.horizon);
  try {
    takeScan(await api('POST', 'scan', req));
    showScanStatus();
    showGroup('scan', true);
  } catch (e) { $('scan-status').textContent = e.message; }
};
$('scan-cancel').onclick = async () => {
  try { takeScan(await api('DELETE', 'scan')); showScanStatus(); } catch (e) { $('scan-status').textContent = e.message; }
};

// at most one fetch a second, and always one after the latest request
let alongFetch = 0, alongTimer = null;
function fetchAlong() {
  if (alongTimer) return;
  const wait = Math.max(0, 1000 - (performance.now() - alongFetch));
  alongTimer = setTimeout(async () => {
    alongTimer = null; alongFetch = performance.now();
    try { along = await api('GET', 'spectra/along'); plotsDirty = true; } catch (e) { showError(e); }
  }, wait);
}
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

// σ(t) points the server kept (a page opened or reloaded mid-run), merged in time order with
// those of the frames
function addSigma(points) {
  if (!points.length) return;
  const merged = new Map();
  sigmaSeries.t.forEach((t, k) => merged.set(t, sigmaSeries.s[k]));
  for (const [t, v] of points) merged.set(t, v);
  const ts = [...merged.keys()].sort((a, b) => a - b).slice(-20000);
  sigmaSeries.t = ts; sigmaSeries.s = ts.map((t) => merged.get(t));
  plotsDirty = true;
}

// One history fetch per run at a time; a page that arrives after another run has started
// (two quick resets) is dropped, and that run fetches its own.
let fetchingHistory = null;
async function fetchHistory(since, gen = restartGen) {
  if (fetchingHistory === gen) return;
  fetchingHistory = gen;
  try {
    for (;;) {
      // pages of at most 20 000 samples (the server's page size)
      const h = await api('GET', `history?since=${since}&max=20000`);
      if (gen !== restartGen) break;
      addSamples(h.from, h.samples);
      addSigma(h.sigma || []);
      if (h.samples.length < 20000) break;
      since = h.from + h.samples.length;
    }
  } catch (e) { showError(e); }
  if (fetchingHistory === gen) fetchingHistory = null;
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
  addSeismogram(h.seismogram || []);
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
  const limited = h.running && h.real_time_factor != null && h.sim_rate > 0 && h.sim_rate < 0.8 * h.real_time_factor;
  $('rate-note').textContent = limited ? ` — below the ${h.real_time_factor} asked: this is as fast as this machine steps ${geometry ? geometry.n_grains : ''} grains` : '';
  // follow a speed set elsewhere (another browser, the REST API) unless the user is choosing
  const want = h.real_time_factor == null ? '' : String(h.real_time_factor);
  const sel = $('speed');
  if (document.activeElement !== sel && sel.value !== want) {
    // a speed not in the list (set through the API) gets its own entry
    if (![...sel.options].some((o) => o.value === want)) sel.add(new Option(`${want} time units / s`, want));
    sel.value = want;
  }
  $('status-slip').classList.toggle('hidden', !h.slipping);
  const p = h.perturbation;
  if (p.enabled && !perturbedBefore && prevAngles) { thetaBefore = prevAngles.slice(); thetaBeforeAt = prevAnglesAt; }
  perturbedBefore = p.enabled;
  prevAngles = h.angles.p_theta; prevAnglesAt = h.t;
  $('status-pert').classList.toggle('hidden', !p.enabled);
  $('class-perturb').setAttribute('aria-pressed', String(p.enabled));
  $('class-perturb').textContent = p.enabled ? `perturbation on (ω = ${p.omega_over_pi.toFixed(2)}π)` : 'perturbation off';
  $('class-note').textContent = h.classes_provisional ? ' (from the contacts now, until 5 time units have run)' : '';
  $('pert-server').textContent = p.enabled
    ? `${p.form}, A = ${(100 * p.amplitude).toFixed(1)} %, ω = ${p.omega_over_pi.toFixed(3)}π, p/p₀ = ${p.pressure_factor.toFixed(4)}`
    : (p.amplitude_now > 0 ? 'ramping off' : 'off');
  $('pert-server').dataset.amplitude = p.enabled ? p.amplitude : 0;
  $('pert-server').dataset.omega = p.omega;
  if (h.spectrum_id > shownSpectrum) { shownSpectrum = h.spectrum_id; loadSpectrum(); }
  drawFrame(f);
  plotsDirty = true;
}

function showSpectrumStatus() {
  const s = latestSpectrum;
  $('spectrum-status').textContent =
    `t = ${s.t.toFixed(1)}: ω* = ${(s.omega_star / PI).toFixed(2)}π, ω_AF = ${(s.omega_af / PI).toFixed(2)}π, peak ${s.peak.toFixed(3)}, Σ = ${s.bin_sum.toFixed(3)}`;
}

async function loadSpectrum() {
  try {
    latestSpectrum = await api('GET', 'spectrum/latest');
    showSpectrumStatus();
    plotsDirty = true;
  } catch (e) { showError(e); }
}

function onEvent(ev) {
  switch (ev.event) {
    case 'slip_start':
      slipStarts.push(ev.t); slipSpans.push({ a: ev.t, b: null }); slipEvents += 1;
      slipTotal += 1; $('status-slips').textContent = String(slipTotal); suggestHorizon(); plotsDirty = true;
      break;
    case 'slip_end': {
      const open = slipSpans.find((sp) => sp.b == null && Math.abs(sp.a - ev.slip.t_start) < 1e-6) || slipSpans.find((sp) => sp.b == null);
      if (open) open.b = ev.slip.t_end; else slipSpans.push({ a: ev.slip.t_start, b: ev.slip.t_end });
      slipList.push(ev.slip); slipEvents += 1;
      if (slipList.length > 500) slipList.shift();
      // the shaded spans too: the latest 2000
      if (slipSpans.length > 2000) slipSpans.splice(0, slipSpans.length - 2000);
      plotsDirty = true;
      break;
    }
    case 'spectrum_done':
      if (ev.id > shownSpectrum) { shownSpectrum = ev.id; latestSpectrum = ev.spectrum; showSpectrumStatus(); plotsDirty = true; }
      fetchAlong();
      break;
    case 'error': showError(new Error(ev.message)); break;
    case 'scan_progress':
      if (scanStatus && scanStatus.id === ev.id) { scanStatus.done = ev.done; scanStatus.total = ev.total; showScanStatus(); }
      break;
    case 'scan_ended': scanStatus = ev.status; showScanStatus(); plotsDirty = true; break;
    case 'knock_progress':
      if (knockStatus && knockStatus.id === ev.id) { knockStatus.followed = ev.followed; showKnockStatus(); }
      break;
    case 'knock_ended':
      knockStatus = ev.status; showKnockStatus(); showRing(null); plotsDirty = true;
      if (ev.status.result) showGroup('knock', true);
      break;
    case 'mode_progress':
      if (modeStatus && modeStatus.id === ev.id && modeStatus.running) { modeStatus.phase = ev.phase; modeStatus.elapsed_s = ev.elapsed_s; showModeStatus(); }
      break;
    case 'mode_ended':
      if (!modeStatus || ev.status.id >= modeStatus.id) {
        modeStatus = ev.status;
        if (!modeStatus.result) setModeShown(false);
        showModeStatus();
      }
      break;
    case 'state':
      // a new run: reset (to the start state, a preset or a prepared seed) or a restore
      if (/^reset(:|$)/.test(String(ev.what)) || String(ev.what).endsWith(' restored')) restart().catch(showError);
      break;
    default: break;
  }
}

let ws = null;
function connect() {
  const url = `${location.protocol === 'https:' ? 'wss' : 'ws'}://${location.host}${location.pathname.replace(/[^/]*$/, '')}api/ws`;
  ws = new WebSocket(withToken(url));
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
      const t0 = performance.now();
      const f = decodeFrame(m.data);
      if (f) onFrame(f);
      lab.ms.frame += performance.now() - t0;
    }
  };
}

let restartGen = 0;
async function restart() {
  const gen = ++restartGen;
  // a mode of the earlier state says nothing of this one
  if (modeStatus) modeStatus.current_run = false;
  setModeShown(false);
  const g = await api('GET', 'geometry');
  if (gen !== restartGen) return;
  if (!geometry || JSON.stringify(g) !== JSON.stringify(geometry)) {
    buildScene(g);
    // the frame of the new state may have come first (a paused lab sends no other)
    if (lastFrame && lastFrame.n === g.n_grains) drawFrame(lastFrame);
  }
  samples.t = []; samples.x = []; samples.mu = []; samples.p = [];
  nextSample = 0; sigmaSeries.t = []; sigmaSeries.s = [];
  seis.t = []; seis.f = []; song = null; songSince = null;
  const st = await api('GET', 'state');
  if (gen !== restartGen) return;
  // the state lists the latest slips; the count is of all of them
  slipStarts = (st.slips || []).map((s) => s.t_start);
  slipSpans = (st.slips || []).map((s) => ({ a: s.t_start, b: s.t_end }));
  slipList = (st.slips || []).slice();
  slipListShown = -1; slipEvents = 0;
  if (st.slip_in_progress_since != null) { slipStarts.push(st.slip_in_progress_since); slipSpans.push({ a: st.slip_in_progress_since, b: null }); }
  basePressure = st.config ? st.config.pressure : null;
  thetaBefore = null; perturbedBefore = !!(st.perturbation && st.perturbation.enabled);
  // the latest spectrum and the resonance scan were of the earlier run (the server dropped
  // them too)
  latestSpectrum = null;
  $('spectrum-status').textContent = 'no spectrum yet';
  scanStatus = null; showScanStatus(); fetchScan();
  slipTotal = st.slip_count + (st.slip_in_progress_since != null ? 1 : 0);
  $('status-slips').textContent = String(slipTotal);
  $('along-on').checked = st.spectra_along_every != null;
  showPreset(st.preset, st.preset_model);
  suggestHorizon();
  // a knock the page holds now is of the earlier run (the server's current_run says so for
  // one fetched later)
  knockRun = (knockStatus ? knockStatus.id : 0) + 1;
  ringKnock = null;
  showRing(st);
  along = null; fetchAlong();
  await fetchHistory(0, gen);
  plotsDirty = true;
}

// ---------------------------------------------------------------- controls
$('start').onclick = () => api('POST', 'start').catch(showError);
$('pause').onclick = () => api('POST', 'pause').catch(showError);
$('reset').onclick = () => api('POST', 'reset').catch(showError);
function showColourKeys() {
  for (const el of document.querySelectorAll('.key-class')) el.classList.toggle('off-key', colourBy !== 'class');
  for (const el of document.querySelectorAll('.key-speed')) el.classList.toggle('off-key', colourBy !== 'speed');
}
$('colour-by').onchange = (e) => { colourBy = e.target.value; showColourKeys(); if (lastFrame) drawFrame(lastFrame); };

function showSliders() {
  $('amp-val').textContent = Number($('amp').value).toFixed(1);
  $('omega-val').textContent = Number($('omega').value).toFixed(2);
  $('class-omega').textContent = `ω = ${Number($('omega').value).toFixed(2)}π, A = ${Number($('amp').value).toFixed(1)} %`;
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
// the fault's own frequency: the latest knock's of this run, else the one `fault-lab ringdown`
// measured on the preset's shipped state (`st`: the state, when it is known anew)
let omegaRing = null;
let presetRing = null;   // { omega, se } of the preset, if measured
let knockRun = 0;        // knocks of an earlier run do not count: the id of the first of this run
// the latest knock's result if it is of this run (a knock of an earlier run is not drawn)
function thisRunsKnock() { return knockStatus && knockStatus.current_run !== false && knockStatus.id >= knockRun ? knockStatus.result : null; }
let ringKnock = null;     // the latest knock of this run that found a ring (a cancelled or
                         // failed knock after it leaves it in place, as the server does)
function knockRing() {
  const r = thisRunsKnock();
  if (r && r.omega_ring != null && (!ringKnock || knockStatus.id >= ringKnock.id)) ringKnock = { id: knockStatus.id, result: r };
  return ringKnock && ringKnock.id >= knockRun ? ringKnock.result : null;
}
function showRing(st) {
  if (st) presetRing = st.omega_ring == null ? null : { omega: st.omega_ring, se: st.omega_ring_se };
  const k = knockRing();
  const before = omegaRing;
  omegaRing = k ? k.omega_ring : (presetRing ? presetRing.omega : null);
  $('status-wring').textContent = omegaRing == null ? 'not measured' : `${(omegaRing / PI).toFixed(3)}π`;
  for (const id of ['omega-ring', 'omega-off', 'knock-perturb']) $(id).disabled = omegaRing == null;
  const heard = thisRunsKnock() || knockRing();
  $('knock-hear').disabled = !(heard && heard.ring.length);
  const what = k
    ? `the knock at t = ${k.t.toFixed(1)}: ω_ring = ${(k.omega_ring / PI).toFixed(3)}π, Q = ${k.q == null ? '∞' : k.q.toFixed(1)}`
    : (presetRing ? `the preset's ring-down: ω_ring = ${(presetRing.omega / PI).toFixed(3)}π ± ${(presetRing.se / PI).toFixed(3)}π` : null);
  $('omega-ring').title = what || 'no measured ω_ring yet: knock the fault';
  $('omega-off').title = omegaRing == null ? 'knock the fault first' : `ω_ring/2 = ${(omegaRing / 2 / PI).toFixed(3)}π: an octave below the fault's own frequency`;
  // the resonance scan's defaults centre on the measured frequency: 0.4 … 2 ω_ring
  if (omegaRing != null && omegaRing !== before) {
    $('scan-from').value = (0.4 * omegaRing / PI).toFixed(2);
    $('scan-to').value = (2 * omegaRing / PI).toFixed(2);
  }
  plotsDirty = true;
}
function setOmega(omega) {
  $('omega').value = Math.min(4, Math.max(0.2, omega / PI)).toFixed(2);
  showSliders();
  if ($('perturb-on').checked) sendPerturbation();
}
$('omega-ring').onclick = () => { if (omegaRing != null) setOmega(omegaRing); };
$('omega-off').onclick = () => { if (omegaRing != null) setOmega(omegaRing / 2); };
$('knock-perturb').onclick = () => {
  if (omegaRing == null) return;
  $('perturb-on').checked = true;
  setOmega(omegaRing);
  sendPerturbation();
};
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
let presetModel = null;   // the preset whose model the state has (after a restore too)
function showPreset(name, model) {
  presetModel = model === undefined ? name : model;
  const other = $('preset').querySelector('option[value=""]');
  const m = presets.find((q) => q.name === presetModel);
  if (other) other.textContent = name || !m ? '(another state)' : `(a restored state of ${m.name}'s model)`;
  $('preset').value = name || '';
  const p = presets.find((q) => q.name === name);
  $('preset-summary').textContent = p ? p.summary
    : m ? `A state of the ${m.name} preset's model, not its shipped state (restored, or prepared from another seed; the ring and slip rate shown are the model's, measured on the shipped state): ${m.summary}`
      : 'a state that is not of a preset\'s model (its own parameters)';
}
$('preset').onchange = async (e) => {
  if (!e.target.value) return;
  try { const st = await api('POST', 'reset', { preset: e.target.value }); showPreset(st.preset, st.preset_model); } catch (err) { showError(err); }
};
$('along-on').onchange = async (e) => {
  try {
    const st = await api('POST', 'spectra/auto', { every: e.target.checked ? 5 : null });
    e.target.checked = st.spectra_along_every != null;
    if (e.target.checked) { fetchAlong(); showGroup('vib', true); }
  } catch (err) { showError(err); e.target.checked = !e.target.checked; }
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
    const st = await api('POST', 'snapshot', buf, true);
    $('file-status').textContent = `restored ${file.name}: t = ${st.t.toFixed(1)}` + (st.preset_model ? `, ${st.preset_model}'s model` : ', a model of its own');
  } catch (err) { showError(err); }
  e.target.value = '';
};
$('recording-upload').onchange = async (e) => {
  const file = e.target.files[0];
  if (!file) return;
  const at = $('resume-at').value.trim();
  if (at !== '' && !Number.isFinite(Number(at))) { showError(new Error(`"${at}" is not a time`)); e.target.value = ''; return; }
  $('file-status').textContent = `reading ${file.name}…`;
  try {
    // the file goes as it is read: the server decodes it as it arrives
    const st = await api('POST', 'recording/resume' + (at === '' ? '' : `?at=${encodeURIComponent(at)}`), file, true);
    $('file-status').textContent = `continuing ${file.name} from its checkpoint at t = ${st.t.toFixed(2)} (paused)`;
  } catch (err) { showError(err); }
  e.target.value = '';
};
$('snapshot-download').addEventListener('click', () => {
  const t = lastFrame ? lastFrame.header.t.toFixed(1) : '?';
  $('file-status').textContent = `snapshot of the state at t = ${t} downloading as fault-lab.flstate (the browser's downloads list has it); ⤒ restore loads it back`;
});
$('recording-download').onclick = (e) => {
  // a server started without --record has no recording: say so instead of a broken download
  if (!recording) { e.preventDefault(); $('file-status').textContent = 'not recording: start the server with --record FILE.rrd'; }
};

// ---------------------------------------------------------------- tabs, classroom view, full screen
// One group of plots at a time below the 3D view. A result the user asked for brings its group
// forward (a knock's ring, a scan, the spectra along the run), unless the user picked a tab in
// the last 10 s.
let tabPicked = -1e9;
function showGroup(group, auto) {
  if (auto && performance.now() - tabPicked < 10000) return;
  $('plots').dataset.group = group;
  for (const b of document.querySelectorAll('#plot-tabs button')) b.setAttribute('aria-selected', String(b.dataset.group === group));
  // the classroom view keeps x and μ_eff: the group chosen shows when it is left
  if (!document.body.classList.contains('classroom')) {
    for (const f of document.querySelectorAll('#plots figure')) f.classList.toggle('shown', f.dataset.group === group);
  }
  lab.group = group;
  plotsDirty = true;
}
for (const b of document.querySelectorAll('#plot-tabs button')) {
  b.onclick = () => { tabPicked = performance.now(); showGroup(b.dataset.group); };
}
function setClassroom(on) {
  document.body.classList.toggle('classroom', on);
  $('classroom-toggle').setAttribute('aria-pressed', String(on));
  $('class-bar').classList.toggle('hidden', !on);
  for (const f of document.querySelectorAll('#plots figure')) f.classList.toggle('shown', on ? f.dataset.group === 'slip' : f.dataset.group === $('plots').dataset.group);
  lab.classroom = on;
  plotsDirty = true;
}
$('classroom-toggle').onclick = () => setClassroom(!document.body.classList.contains('classroom'));
$('class-exit').onclick = () => setClassroom(false);
document.addEventListener('keydown', (e) => {
  const typing = e.target && /^(INPUT|SELECT|TEXTAREA)$/.test(e.target.tagName);
  if (!typing && !e.ctrlKey && !e.metaKey && !e.altKey && (e.key === 'c' || e.key === 'C')) setClassroom(!document.body.classList.contains('classroom'));
});
for (const b of document.querySelectorAll('#class-bar [data-click]')) b.onclick = () => $(b.dataset.click).click();
$('class-perturb').onclick = () => { $('perturb-on').checked = !$('perturb-on').checked; sendPerturbation(); };
$('fullscreen').onclick = () => {
  const el = $('view-wrap');
  if (document.fullscreenElement) document.exitFullscreen().catch(() => {});
  else if (el.requestFullscreen) el.requestFullscreen().catch((e) => showError(e));
};
document.addEventListener('fullscreenchange', () => {
  $('fullscreen').textContent = document.fullscreenElement ? '✕ leave full screen' : '⤢ full screen';
  resize();
});

// ---------------------------------------------------------------- start
async function main() {
  showSliders();
  showGroup('slip');
  showColourKeys();
  try {
    presets = await api('GET', 'presets');
    const sel = $('preset');
    for (const p of presets) sel.add(new Option(p.name, p.name));
    sel.add(new Option('(another state)', ''));
    const st = await api('GET', 'state');
    recording = st.recording;
    $('recording-download').title = recording ? `download ${recording}` : 'not recording (start with --record FILE.rrd)';
    $('omega').value = Math.min(4, Math.max(0.2, st.omega_af / PI)).toFixed(2);
    showSliders();
    await restart();
    await fetchScan();
    await fetchKnock();
    await fetchMode();
  } catch (e) { showError(e); }
  resize();
  animate();
  connect();
}

// ---------------------------------------------------------------- the fault's acoustics
// The seismogram comes with every frame (samples every 0.01 since the previous frame); the
// spectrogram and its song share are the server's (GET /api/song, the windows of
// measure::acoustics::seismogram): the page draws them and defines nothing.
const SEIS_SPAN = 50;
function addSeismogram(list) {
  for (const x of list) {
    const n = seis.t.length;
    if (n && x.t <= seis.t[n - 1]) continue;
    seis.t.push(x.t); seis.f.push(x.bottom_normal);
  }
  const tEnd = seis.t[seis.t.length - 1];
  let drop = 0;
  while (drop < seis.t.length && seis.t[drop] < tEnd - SEIS_SPAN) drop += 1;
  if (drop) { seis.t.splice(0, drop); seis.f.splice(0, drop); }
  if (list.length) fetchSong();
}

// at most one song fetch a second; each asks only for the windows after the last one held
let songFetch = 0, songTimer = null, songSince = null;
function fetchSong() {
  if (songTimer) return;
  const wait = Math.max(0, 1000 - (performance.now() - songFetch));
  songTimer = setTimeout(async () => {
    songTimer = null; songFetch = performance.now();
    try {
      const v = await api('GET', 'song' + (songSince == null ? '' : `?since=${songSince}`));
      const old = song ? song.windows : [];
      const windows = old.concat(v.windows);
      const last = windows.length ? windows[windows.length - 1].t : null;
      song = { ...v, windows: last == null ? [] : windows.filter((w) => w.t >= last - v.span) };
      songSince = last;
      plotsDirty = true;
    } catch (e) { showError(e); }
  }, wait);
}

function drawSeismogram() {
  const c = $('plot-seis');
  if (seis.t.length < 2) { plot(c, { xs: [], ys: [] }); return; }
  const mean = seis.f.reduce((a, b) => a + b, 0) / seis.f.length;
  const ys = seis.f.map((f) => 100 * (f / mean - 1));
  const t1 = seis.t[seis.t.length - 1];
  plot(c, { xs: seis.t, ys, color: '#3d6fb6', xr: [t1 - SEIS_SPAN, t1], yr: robustRange(ys), spans: slipSpans, xlabel: 't' });
}

// time × ω, log power over four decades below the panel's largest; ω_ring's and ω_AF's lines
function drawSpectrogram() {
  const c = $('plot-sgram');
  const sc = $('plot-share');
  const ws = song ? song.windows : [];
  if (!ws.length) {
    plot(c, { xs: [], ys: [] }); plot(sc, { xs: [], ys: [] });
    return;
  }
  const t1 = ws[ws.length - 1].t;
  const xr = [t1 - SEIS_SPAN, t1];
  const bins = ws[0].power.length;
  const wMax = (bins - 1) * song.d_omega / PI;
  const { ctx, w, h, L, R, T, B, X, Y } = axes(c, xr, [0, wMax], 't');
  let top = 0;
  for (const win of ws) for (const p of win.power) if (p > top) top = p;
  const dx = Math.max(1, (w - L - R) * song.hop / SEIS_SPAN);
  const dy = (h - T - B) / bins;
  for (const win of ws) {
    const x = X(win.t) - dx / 2;
    for (let k = 0; k < bins; k++) {
      const v = top > 0 && win.power[k] > 0 ? Math.max(0, 1 + Math.log10(win.power[k] / top) / 4) : 0;
      ctx.fillStyle = `hsl(${240 - 200 * v}, 80%, ${12 + 50 * v}%)`;
      ctx.fillRect(x, Y((k + 0.5) * song.d_omega / PI), dx + 0.5, dy + 0.5);
    }
  }
  const line = (om, col, label, off) => {
    if (om == null || om / PI > wMax) return;
    ctx.strokeStyle = col; ctx.lineWidth = 1.2; ctx.setLineDash([5, 3]);
    ctx.beginPath(); ctx.moveTo(L, Y(om / PI)); ctx.lineTo(w - R, Y(om / PI)); ctx.stroke();
    ctx.setLineDash([]); ctx.fillStyle = col; ctx.textAlign = 'left'; ctx.fillText(label, L + 3 + (off || 0), Y(om / PI) - 3);
  };
  line(song.omega_ring, '#ffffff', 'ω_ring');
  if (lastFrame) line(lastFrame.header.omega_af, '#ff6b6b', 'ω_AF (Eq. 1)', 50);
  ctx.strokeStyle = '#e8893a';
  for (const m of slipStarts) if (m >= xr[0] && m <= xr[1]) { ctx.beginPath(); ctx.moveTo(X(m), T); ctx.lineTo(X(m), T + 6); ctx.stroke(); }
  $('sgram-key').innerHTML = song.omega_ring == null
    ? 'ω<sub>ring</sub> not known yet: knock the fault'
    : `<b>ω<sub>ring</sub> = ${(song.omega_ring / PI).toFixed(3)}π</b> (${song.omega_ring_source}) dashed white; ω<sub>AF</sub> red`;
  const withShare = ws.filter((x) => x.share != null);
  plot(sc, {
    xs: withShare.map((x) => x.t), ys: withShare.map((x) => x.share), color: '#2a9d8f', xr, yr: [0, 1], spans: slipSpans, xlabel: 't',
  });
  const shares = withShare.slice(-10).map((x) => x.share).sort((a, b) => a - b);
  $('share-key').textContent = shares.length
    ? `median of the last ${shares.length}: ${shares[Math.floor(shares.length / 2)].toFixed(2)}; it sings above 0.5`
    : 'needs ω_ring: knock the fault';
}

function showKnockStatus() {
  const k = knockStatus;
  $('knock-cancel').disabled = !(k && k.running);
  $('knock-start').disabled = !!(k && k.running);
  if (!k) { $('knock-status').textContent = 'no knock yet'; return; }
  if (k.running) { $('knock-status').textContent = `knock ${k.id}: listening… ${k.followed.toFixed(0)} / ${k.horizon} time units`; return; }
  const r = k.result;
  if (!r) { $('knock-status').textContent = `knock ${k.id}: ${k.ended}`; return; }
  if (r.omega_ring == null) { $('knock-status').textContent = `knock ${k.id} at t = ${r.t.toFixed(1)}: no ring above 0.15π found`; return; }
  $('knock-status').innerHTML = `knock ${k.id} at t = ${r.t.toFixed(1)}: it rings at <b>ω<sub>ring</sub> = ${(r.omega_ring / PI).toFixed(3)}π</b>, ` +
    `Q = ${r.q == null ? '∞' : r.q.toFixed(1)} (decays as e<sup>−${r.gamma.toFixed(3)} t</sup>); Eq. (1) says ω<sub>AF</sub> = ${(r.omega_af / PI).toFixed(3)}π, ` +
    `so the measured ring is ${(r.omega_ring / r.omega_af).toFixed(2)} × Eq. (1)'s` + (r.slipping ? ' — the state was slipping: this is the slip\'s ring' : '');
}

// A status older than the one the page holds is dropped: the reply to a cancel (still
// running) can arrive after the event that the job ended.
function newer(held, got) {
  if (!got) return !held;
  return !held || got.id > held.id || (got.id === held.id && held.running);
}
function takeKnock(k) { if (newer(knockStatus, k)) knockStatus = k; }
function takeScan(s) { if (newer(scanStatus, s)) scanStatus = s; }
async function fetchKnock() {
  try { takeKnock(await api('GET', 'knock')); } catch (e) { showError(e); }
  showKnockStatus();
  showRing(null);
}

$('knock-start').onclick = async () => {
  const req = { form: $('knock-form').value, size: Number($('knock-size').value), horizon: Number($('knock-horizon').value) };
  try {
    takeKnock(await api('POST', 'knock', req));
    showKnockStatus();
  } catch (e) { $('knock-status').textContent = e.message; }
};
$('knock-cancel').onclick = async () => {
  try { takeKnock(await api('DELETE', 'knock')); showKnockStatus(); } catch (e) { $('knock-status').textContent = e.message; }
};
$('knock-form').onchange = (e) => {
  // a sensible size for each form: a velocity of 0.01 d/time, or 5 % of the pressure
  $('knock-size').value = e.target.value.startsWith('plate') ? '0.01' : '0.05';
};

function drawKnock() {
  // the latest knock's ring, or, after a knock cancelled or without a ring, the last one found
  const r = thisRunsKnock() || knockRing();
  if (!r) {
    plot($('plot-knock'), { xs: [], ys: [], xlabel: 'time after the knock' }); plot($('plot-knock-spec'), { xs: [], ys: [], xlabel: 'ω/π' });
    $('knock-key').textContent = 'knock the fault in the panel';
    return;
  }
  const xs = r.ring.map((_, i) => i * r.ring_every);
  const ys = r.ring.map((v) => 100 * v);
  plot($('plot-knock'), { xs, ys, color: '#3d6fb6', yr: robustRange(ys), marks: [r.fit_from], xlabel: 'time after the knock' });
  const vl = [{ x: r.omega_af / PI, color: '#d62728', label: 'ω_AF', dy: 11 }];
  if (r.omega_ring != null) vl.unshift({ x: r.omega_ring / PI, color: '#2a9d8f', label: 'ω_ring' });
  plot($('plot-knock-spec'), { xs: r.spectrum_omega.map((w) => w / PI), ys: r.spectrum_power, color: '#264653', yr: [0, 1.05], vlines: vl, xlabel: 'ω/π' });
  $('knock-key').textContent = `${r.knock} at t = ${r.t.toFixed(1)}; the fit from ${r.fit_from} on, residual ${(100 * r.residual).toFixed(0)} %`;
}

// ---------------------------------------------------------------- see the mode
// The mode's shape (each grain's translation, the largest 1) animated about the state it was
// computed for: position + s · sin(2π τ / MODE_PERIOD_S) · shape, s the exaggeration (the
// largest displacement drawn, in d), τ wall-clock seconds; grains coloured by amplitude.
const MODE_PERIOD_S = 1.5;
function modeResult() {
  const r = modeStatus && modeStatus.result;
  return r && modeStatus.current_run && geometry && r.positions.length === 3 * geometry.n_grains ? r : null;
}
function modeAnimating() { return modeShown && modeResult() != null; }
function setModeShown(on) {
  modeShown = on;
  $('mode-toggle').setAttribute('aria-pressed', String(on));
  $('mode-toggle').textContent = on ? 'Back to the run' : 'Show the mode';
  showModeStatus();
}
function modeColours(r) {
  const col = grains.geometry.attributes.color.array;
  for (let i = 0; i < geometry.n_grains; i++) {
    const a = Math.hypot(r.shape[3 * i], r.shape[3 * i + 1], r.shape[3 * i + 2]);
    tmpC.setHSL(0.66 * (1 - Math.min(1, a)), 0.85, 0.5).toArray(col, 3 * i);
  }
  grains.geometry.attributes.color.needsUpdate = true;
}
let modeColoured = null;  // the result whose colours are on the grains
function animateMode(now) {
  const r = modeResult();
  if (!modeShown || !r) return;
  if (modeColoured !== r) { modeColoured = r; modeColours(r); }
  const s = Number($('mode-scale').value) * Math.sin(2 * PI * (now / 1000) / MODE_PERIOD_S);
  const pos = grains.geometry.attributes.position.array;
  for (let k = 0; k < pos.length; k++) pos[k] = r.positions[k] + s * r.shape[k];
  grains.geometry.attributes.position.needsUpdate = true;
  const g = geometry, tp = topPts.geometry.attributes.position.array;
  const c = r.plate_position.map((p, a) => p + s * r.plate_shape[a]);
  g.top_offsets.forEach((o, k) => {
    let x = (c[0] + o[0]) % g.lx; if (x < 0) x += g.lx;
    let y = (c[1] + o[1]) % g.ly; if (y < 0) y += g.ly;
    tp[3 * k] = x; tp[3 * k + 1] = y; tp[3 * k + 2] = c[2] + o[2];
  });
  topPts.geometry.attributes.position.needsUpdate = true;
  lab.modeFrames += 1;
  needsRender = true;
}
function showModeStatus() {
  const m = modeStatus, on = modeAnimating();
  $('mode-cancel').disabled = !(m && m.running && !m.cancelling);
  $('mode-which').disabled = !!(m && m.running);
  for (const el of document.querySelectorAll('.key-run')) el.classList.toggle('hidden', on);
  for (const el of document.querySelectorAll('.key-mode')) el.classList.toggle('hidden', !on);
  const r = modeResult();
  $('mode-banner').classList.toggle('hidden', !on);
  if (on) {
    $('mode-banner').textContent = `the mode at ω = ${(r.mode.omega / PI).toFixed(3)}π of the state at t = ${r.t.toFixed(1)}, ` +
      `one period shown in ${MODE_PERIOD_S} s, displacements exaggerated to ${$('mode-scale').value} d at most`;
  }
  if (!on && modeColoured) { modeColoured = null; if (lastFrame) drawFrame(lastFrame); }
  if (!m) { $('mode-status').textContent = 'no mode yet'; return; }
  if (m.running) {
    const p = m.phase;
    const what = !p ? 'starting' : p.name === 'finding_stick' ? 'following the copy to the end of its slip (modes are those of a stuck network)' : p.name === 'solving' ? `solving the network's ${p.dofs} degrees of freedom (a dense eigensolve: it cannot be interrupted)` : p.name === 'network' ? 'linearising the contact network' : 'projecting a tap of the top plate on the modes';
    $('mode-status').textContent = `mode ${m.id}: ${m.cancelling ? 'cancelling, once the eigensolve returns — ' : ''}${what}… ${m.elapsed_s.toFixed(0)} s`;
    return;
  }
  if (!r) {
    $('mode-status').textContent = m.result ? `mode ${m.id} was of an earlier state: show the mode again` : `mode ${m.id}: ${m.ended}`;
    return;
  }
  const f = r.mode;
  // a figure the server could not compute comes as null: shown as —, never as 0
  const pct = (v) => (v == null ? '—' : (100 * v).toFixed(0));
  const grainsIn = f.participation_ratio == null ? '—' : String(Math.round(f.participation_ratio * geometry.n_grains));
  $('mode-status').innerHTML = `mode ${m.id}: <b>ω = ${(f.omega / PI).toFixed(3)}π</b>, Q = ${r.q == null ? '∞' : r.q.toFixed(1)}` +
    (m.request.which === 'excited' ? `, ${pct(f.excitation)} % of a tap's response` : '') +
    `; ${pct(f.plate_participation)} % of its energy in the top plate, ${pct(f.z_polarisation)} % of the grains' motion along z, ` +
    `about ${grainsIn} grains take part (the state at t = ${r.t.toFixed(1)}, ${r.dofs_solved} degrees of freedom solved in ${r.solve_s.toFixed(1)} s)`;
}
let modeTimer = null;
// a reply older than what the page holds (an event came first) is dropped
function takeMode(m) {
  if (!m || !modeStatus || m.id > modeStatus.id || (m.id === modeStatus.id && modeStatus.running)) modeStatus = m;
}
async function fetchMode() {
  try { takeMode(await api('GET', 'mode')); } catch (e) { showError(e); }
  showModeStatus();
}
function pollMode() {
  // the phases come as events; a slow poll keeps the elapsed time moving between them
  clearInterval(modeTimer);
  modeTimer = setInterval(() => { if (modeStatus && modeStatus.running) fetchMode(); else clearInterval(modeTimer); }, 2000);
}
$('mode-toggle').onclick = async () => {
  if (modeShown) { setModeShown(false); return; }
  setModeShown(true);
  // a mode of this run and of the chosen kind is shown at once; otherwise it is computed now
  const m = modeStatus;
  if (m && m.running) { pollMode(); return; }
  if (modeResult() && m.request.which === $('mode-which').value) return;
  try {
    takeMode(await api('POST', 'mode', { which: $('mode-which').value }));
  } catch (e) {
    setModeShown(false);
    $('mode-status').textContent = e.message;
    return;
  }
  showModeStatus();
  pollMode();
};
$('mode-cancel').onclick = async () => {
  let error = null;
  try { takeMode(await api('DELETE', 'mode')); } catch (e) { error = e.message; }
  setModeShown(false);
  if (error) $('mode-status').textContent = error;
};
$('mode-scale').oninput = (e) => { $('mode-scale-val').textContent = Number(e.target.value).toFixed(2); showModeStatus(); };

// ---------------------------------------------------------------- hear it
// The last 50 time units of the seismogram, its mean removed, as a loop of sound: 100 samples
// a time unit played at 22 050 a second (220.5 time units a second; ω = π, 0.5 cycles a time
// unit, sounds at 110 Hz). 1 % of the mean force is full scale. Refreshed every second with
// a short fade, so the sound follows the run. No audio graph until the switch is turned on.
const SOUND_RATE = 22050;
function refreshSound() {
  if (!audio.ctx || seis.f.length < 100) return;
  const n = seis.f.length;
  const mean = seis.f.reduce((a, b) => a + b, 0) / n;
  const buf = audio.ctx.createBuffer(1, n, SOUND_RATE);
  const ch = buf.getChannelData(0);
  const fade = Math.min(200, n >> 2);
  for (let i = 0; i < n; i++) {
    let v = (seis.f[i] / mean - 1) / 0.01;
    v = Math.max(-1, Math.min(1, v));
    const edge = Math.min(1, i / fade, (n - 1 - i) / fade);
    ch[i] = v * edge;
  }
  const src = audio.ctx.createBufferSource();
  src.buffer = buf; src.loop = true; src.connect(audio.gain);
  src.start();
  if (audio.source) { try { audio.source.stop(audio.ctx.currentTime + 0.02); } catch { /* stopped */ } }
  audio.source = src;
  audio.loops += 1;
}
let soundTimer = null;
function ensureAudio() {
  if (!audio.ctx) {
    audio.ctx = new AudioContext();
    audio.gain = audio.ctx.createGain();
    audio.gain.connect(audio.ctx.destination);
  }
}
// The knock's ring, once, at the seismogram's time compression (220.5 time units a second: its
// samples every ring_every played at 220.5 / ring_every a second), its largest swing full scale.
$('knock-hear').onclick = async () => {
  const r = thisRunsKnock() || knockRing();
  if (!r || !r.ring.length) return;
  ensureAudio();
  audio.gain.gain.value = Number($('sound-volume').value);
  await audio.ctx.resume();
  const rate = Math.min(384000, Math.max(3000, Math.round(SOUND_RATE * 0.01 / r.ring_every)));
  const top = Math.max(1e-30, ...r.ring.map(Math.abs));
  const buf = audio.ctx.createBuffer(1, r.ring.length, rate);
  const ch = buf.getChannelData(0);
  const fade = Math.min(200, r.ring.length >> 2);
  for (let i = 0; i < r.ring.length; i++) ch[i] = (r.ring[i] / top) * Math.min(1, (r.ring.length - 1 - i) / fade);
  const src = audio.ctx.createBufferSource();
  src.buffer = buf; src.connect(audio.gain); src.start();
  audio.rings += 1;
  // a ring played with the live sound off leaves the context running until it ends
  src.onended = () => { if (!$('sound-on').checked && audio.ctx) audio.ctx.suspend(); };
};
$('sound-on').onchange = async (e) => {
  if (e.target.checked) {
    ensureAudio();
    audio.gain.gain.value = Number($('sound-volume').value);
    await audio.ctx.resume();
    refreshSound();
    soundTimer = setInterval(refreshSound, 1000);
  } else {
    clearInterval(soundTimer); soundTimer = null;
    if (audio.source) { try { audio.source.stop(); } catch { /* stopped */ } audio.source = null; }
    if (audio.ctx) await audio.ctx.suspend();
  }
};
$('sound-volume').oninput = (e) => { if (audio.gain) audio.gain.gain.value = Number(e.target.value); };
// ---------------------------------------------------------------- the teacher's guide
// The steps of docs/teaching.md, each pointing at the panels it is about (outlined).
const GUIDE = [
  { title: '1. Start the fault', focus: ['preset', 'start', 'plot-x', 'plot-mu'],
    text: '<p>For a class, choose the <b>light-plate</b> preset (Simulation panel): it slips about 30 times in 1000 time units, while the default <i>spec-default</i> slips once in about 500. Press <b>Start</b>. The top plate is pressed down and pulled to the right by a soft spring (yellow, right of the box) whose far end, the green block, moves at constant speed. Watch <b>top-plate x</b>: it barely moves (stick) while the spring stretches and <b>μ<sub>eff</sub></b> rises. <b>Classroom view</b> (key C) shows the fault large for a projector.</p>' },
  { title: '2. Stick and slip', focus: ['plot-x', 'plot-mu', 'slip-list', 'status-slip'],
    text: '<p>Then it slips: x jumps, μ<sub>eff</sub> drops, the spring shortens, the red <b>SLIP</b> label shows. A laboratory earthquake. Each slip is shaded red in the plots and listed with its duration, its jump Δx and its fastest speed.</p>' },
  { title: '3. Knock the fault and hear it ring', focus: ['knock-panel', 'plot-knock', 'plot-knock-spec'],
    text: '<p>Wait for a stick phase (no SLIP label), then press <b>Knock the fault</b>: a copy of the running fault is tapped and listened to, beside the run. The <b>Knock</b> tab shows the bottom plate\'s force ringing and dying away; its fitted frequency is <b>ω<sub>ring</sub></b>, the fault\'s own. Compare it with Eq. (1)\'s ω<sub>AF</sub> (red): the paper\'s first guess, a wave between two walls. Switch on <b>Hear it</b> to hear the seismogram (the live fault, its ring included, played 220 times faster).</p>' },
  { title: '4. Does it sing by itself?', focus: ['plot-seis', 'plot-sgram', 'plot-share'],
    text: '<p>The <b>seismogram</b> is the bottom plate\'s force as the run goes; its <b>spectrogram</b> shows which ω it carries, with ω<sub>ring</sub> dashed. The <b>song share</b> is the part of its power near ω<sub>ring</sub>: above 0.5 the fault sings at its own frequency. Watch it after a slip, and late in a stick phase.</p>' },
  { title: '5. Perturb on and off resonance', focus: ['omega-ring', 'omega-off', 'perturb-on', 'amp'],
    text: '<p>Click <b>ω<sub>ring</sub> (measured)</b> and tick <b>on</b>: the pressure now oscillates at the fault\'s own frequency (the yellow strip under x and μ<sub>eff</sub> marks when). Does the next slip come sooner? Compare the start times in the slip list with the perturbation on and off. Then try <b>off resonance</b> (ω<sub>ring</sub>/2) and <b>ω<sub>AF</sub></b>. One run cannot tell chance from effect: the <b>resonance scan</b> answers the question on copies, with error bars, and draws the bottom plate\'s normal-stress gain, largest near ω<sub>ring</sub>.</p>' },
  { title: '6. See the mode', focus: ['mode-panel', 'view'],
    text: '<p>Press <b>Show the mode</b>: the fault\'s contact network, taken as springs, is solved for its normal modes beside the run, and the mode a tap of the top plate sets ringing most is animated on the grains, its displacement exaggerated (the slider) and the grains coloured by how much they move. Do the grains that move most (red) belong to the backbone or are they loose rattlers? Press again for the run (backbone blue, rattlers orange) and compare.</p>' },
  { title: '7. Save the session for the class', focus: ['recording-download', 'snapshot-download'],
    text: '<p>A server started with <code>--record session.rrd</code> records everything: plate signals, the seismogram and its spectrogram, the knocks, the modes shown, the grains. <b>⤓ recording</b> downloads it; open it in the Rerun viewer, or <b>continue a recording</b> from any of its checkpoints. <b>⤓ snapshot</b> saves the state now.</p>' },
];
let guideStep = 0;
function showGuide() {
  document.querySelectorAll('.guide-focus').forEach((e) => e.classList.remove('guide-focus'));
  const g = GUIDE[guideStep];
  $('guide-title').textContent = g.title;
  $('guide-text').innerHTML = g.text;
  $('guide-step').textContent = `step ${guideStep + 1} of ${GUIDE.length}`;
  $('guide-prev').disabled = guideStep === 0;
  $('guide-next').textContent = guideStep === GUIDE.length - 1 ? 'done' : 'next ›';
  const fig = g.focus.map((id) => $(id) && $(id).closest('#plots figure')).find((f) => f);
  if (fig && !document.body.classList.contains('classroom')) showGroup(fig.dataset.group);
  for (const id of g.focus) {
    const e = $(id);
    if (!e) continue;
    const box = e.closest('fieldset, figure') || e;
    box.classList.add('guide-focus');
  }
  const first = $(g.focus[0]);
  if (first) (first.closest('fieldset, figure') || first).scrollIntoView({ block: 'nearest' });
  lab.guide = { open: true, step: guideStep };
}
function closeGuide() {
  $('guide').classList.add('hidden');
  document.querySelectorAll('.guide-focus').forEach((e) => e.classList.remove('guide-focus'));
  lab.guide = { open: false, step: guideStep };
}
$('guide-open').onclick = () => { $('guide').classList.remove('hidden'); showGuide(); };
$('guide-prev').onclick = () => { if (guideStep > 0) { guideStep -= 1; showGuide(); } };
$('guide-next').onclick = () => { if (guideStep < GUIDE.length - 1) { guideStep += 1; showGuide(); } else closeGuide(); };
$('guide-close').onclick = closeGuide;
lab.guide = { open: false, step: 0 };
lab.guideSteps = GUIDE.length;

main();
