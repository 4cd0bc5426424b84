// view3d.js — the 3D view (three.js): the grains as shaded point sprites coloured by class
// or speed, the plates, the periodic box, the spring and its drive block right of the box;
// the camera framed on the layer; rendering on demand; the normal mode animated on the
// grains while it is shown. Listens to the model's geometry and frames. Imports three.js,
// model.js and dom.js.
import * as THREE from 'three';
import { OrbitControls } from '../vendor/three/OrbitControls.js';
import { model, lab, on, modeResult, modeAnimating } from './model.js';
import { $ } from './dom.js';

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
let needsRender = true;
let colourBy = 'class';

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
const SPRING_POINTS = 42;
let cameraFramed = false;

function buildScene(g) {
  // a restored state may have another box or another number of grains: the old scene goes
  for (const o of [grains, bottomPts, topPts, boxEdges, springLine, driveBox, postBox]) {
    if (!o) continue;
    scene.remove(o); o.geometry.dispose(); o.material.dispose();
  }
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

// The spring from the post (x = lx, on the top plate) to the drive block, a zigzag of
// 3 d · stretch / its first stretch (bounded to 0.5–12 d), at the top plate's height `z`.
function drawSpring(plate, z) {
  const g = model.geometry;
  if (!springLine || !g) return;
  const stretch = plate.tether_x - plate.x_top;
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

function placeTopPlate(c) {
  const g = model.geometry, tp = topPts.geometry.attributes.position.array;
  g.top_offsets.forEach((o, k) => {
    let x = (c[0] + o[0]) % g.lx; if (x < 0) x += g.lx;
    let y = (c[1] + o[1]) % g.ly; if (y < 0) y += g.ly;
    tp[3 * k] = x; tp[3 * k + 1] = y; tp[3 * k + 2] = c[2] + o[2];
  });
  topPts.geometry.attributes.position.needsUpdate = true;
}

export function drawFrame(f) {
  // while the mode is shown the view is the mode's; the run's returns when it is switched off
  if (!grains || modeAnimating()) return;
  const n = f.n, g = model.geometry;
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
  placeTopPlate(f.header.top_plate);
  drawSpring(f.header.plate, f.header.top_plate[2]);
  needsRender = true;
}

export function resize() {
  const w = view.clientWidth, h = view.clientHeight;
  renderer.setSize(w, h, false);
  camera.aspect = w / Math.max(h, 1);
  camera.updateProjectionMatrix();
  // point size in pixels = radius · (viewport height) · P₁₁ / depth
  sphereUniforms.scale.value = h * renderer.getPixelRatio() * camera.projectionMatrix.elements[5];
  if (framedFor && !cameraMoved) frameCamera(...framedFor);
  needsRender = true;
}

export function setColourBy(c) {
  colourBy = c;
  if (model.lastFrame) drawFrame(model.lastFrame);
}

// ---------------------------------------------------------------- the mode on the grains
// The mode's shape (each grain's translation, the largest 1) animated about the state it was
// computed for: position + s · sin(2π τ / MODE_PERIOD_S) · shape, s the exaggeration (the
// largest displacement drawn, in d), τ wall-clock seconds; grains coloured by amplitude.
export const MODE_PERIOD_S = 1.5;
let modeColoured = null;  // the result whose colours are on the grains
function modeColours(r) {
  const col = grains.geometry.attributes.color.array;
  for (let i = 0; i < model.geometry.n_grains; i++) {
    const a = Math.hypot(r.shape[3 * i], r.shape[3 * i + 1], r.shape[3 * i + 2]);
    tmpC.setHSL(0.66 * (1 - Math.min(1, a)), 0.85, 0.5).toArray(col, 3 * i);
  }
  grains.geometry.attributes.color.needsUpdate = true;
}
function animateMode(now) {
  const r = modeResult();
  if (!model.modeShown || !r) return;
  if (modeColoured !== r) { modeColoured = r; modeColours(r); }
  const s = Number($('mode-scale').value) * Math.sin(2 * Math.PI * (now / 1000) / MODE_PERIOD_S);
  const pos = grains.geometry.attributes.position.array;
  for (let k = 0; k < pos.length; k++) pos[k] = r.positions[k] + s * r.shape[k];
  grains.geometry.attributes.position.needsUpdate = true;
  placeTopPlate(r.plate_position.map((p, a) => p + s * r.plate_shape[a]));
  lab.modeFrames += 1;
  needsRender = true;
}
// The run's view again once the mode is no longer shown.
export function modeOff() {
  if (!modeAnimating() && modeColoured) { modeColoured = null; if (model.lastFrame) drawFrame(model.lastFrame); }
}

// ---------------------------------------------------------------- rendering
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

// what tests read: the grains' drawn positions, the spring's ends
export const drawn = () => (grains ? grains.geometry.attributes.position.array : null);
export const spring = () => (springLine ? { from: springLine.geometry.attributes.position.array[0], to: driveBox.position.x, ref: springRef } : null);

export function init() {
  new ResizeObserver(resize).observe(view);
  on('geometry', (g) => {
    buildScene(g);
    // the frame of the new state may have come first (a paused lab sends no other)
    if (model.lastFrame && model.lastFrame.n === g.n_grains) drawFrame(model.lastFrame);
  });
  on('frame', (f) => {
    $('class-note').textContent = f.header.classes_provisional ? ' (from the contacts now, until 5 time units have run)' : '';
    drawFrame(f);
  });
}
export function start() { resize(); animate(); }
