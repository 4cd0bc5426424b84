// model.js — the page's state, which the wire client (wire.js) feeds and every view reads:
// the plate history, σ(t), the seismogram, the run's slips by class (failures, micro-slips,
// the slip under way), the latest frame and the geometry, the spectra, the statuses of the
// server's jobs (scan, knock, mode, twin faults), the song, the fault's ω_ring. Views subscribe to a topic
// with on(topic, fn); emit(topic) tells them, and any change marks the plots dirty (they
// redraw 4 times a second when so). Imports nothing.

const listeners = new Map();
export function on(topic, fn) {
  if (!listeners.has(topic)) listeners.set(topic, []);
  listeners.get(topic).push(fn);
}
export function emit(topic, arg) {
  model.dirty = true;
  for (const fn of listeners.get(topic) || []) fn(arg);
}

// What end-to-end tests (and curious users, in the console) read as window.faultLab: the
// counters here, the accessors added by main.js.
export const lab = { errors: [], lag: [], frames: 0, modeFrames: 0, plotDraws: 0, ms: { frame: 0, plot: 0, render: 0 } };

// The latest 2000 of each class are kept for the plots' marks.
const KEEP_SLIPS = 2000;

export const model = {
  samples: { t: [], x: [], mu: [], p: [] },  // plate history, every 0.1 time units
  nextSample: 0,                             // index of the next history sample expected
  sigma: { t: [], s: [] },                   // σ(t) of the backbone
  seis: { t: [], f: [] },                    // the seismogram (bottom plate's normal force), last 50 time units
  song: null,          // GET /api/song: the live spectrogram's windows (the last 50 time units)
  songSince: null,
  along: null,         // GET /api/spectra/along: Ĉ(t, ω_j) of the spectra along the run
  spectrum: null,      // the latest replica spectrum of this run
  shownSpectrum: 0,    // its id (the frame carries the latest finished id)
  scan: null,          // GET /api/scan: the running or last resonance scan
  knock: null,         // GET /api/knock: the running or last knock
  mode: null,          // GET /api/mode: the mode being computed, or the last one
  twins: null,         // GET /api/twins: the twin faults running, or the last ones
  twinsRun: 0,         // the first twins' id of this run (earlier ones are of an earlier run)
  modeShown: false,    // the 3D view animates the mode instead of the run
  presets: [],         // GET /api/presets: [{name, summary, slips_per_1000, failures_per_1000}]
  presetName: null,    // the shipped preset the run started from
  presetModel: null,   // the preset whose model the state has (after a restore too)
  recording: null,     // path of the server's recording, if any
  lastFrame: null,
  geometry: null,
  basePressure: null,  // the state's pressure without perturbation [k_m/d]
  // P(θ) the instant before the perturbation was switched on
  theta: { before: null, beforeAt: null, perturbed: false, prev: null, prevAt: null },
  // The run's slips. A slip is classed at its end: a failure (a macroscopic slip of the
  // stick-slip cycle) or a micro-slip; the one under way is `open`, `failing` once it has
  // passed the failure thresholds. Counts are of all since the start state (the server
  // lists only the latest).
  slips: { failures: [], micro: [], open: null, failureCount: 0, microCount: 0, version: 0 },
  // The fault's own frequency: the latest knock's of this run, else the one `fault-lab
  // ringdown` measured on the preset's shipped state.
  ring: { omega: null, preset: null, knockRun: 0, ringKnock: null },
  dirty: true,
};
export const touch = () => { model.dirty = true; };

// ---------------------------------------------------------------- series
// Plate samples from index `from`; false when they leave a gap (the history is fetched then).
export function addSamples(from, list) {
  if (from > model.nextSample) return false;
  const s = model.samples;
  for (let k = 0; k < list.length; k++) {
    if (from + k < model.nextSample) continue;
    const x = list[k];
    s.t.push(x.t); s.x.push(x.x_top); s.mu.push(x.mu_eff); s.p.push(x.pressure);
  }
  model.nextSample = Math.max(model.nextSample, from + list.length);
  model.dirty = true;
  return true;
}

// σ(t) points the server kept (a page opened or reloaded mid-run), merged in time order with
// those of the frames
export function addSigma(points) {
  if (!points.length) return;
  const merged = new Map();
  model.sigma.t.forEach((t, k) => merged.set(t, model.sigma.s[k]));
  for (const [t, v] of points) merged.set(t, v);
  const ts = [...merged.keys()].sort((a, b) => a - b).slice(-20000);
  model.sigma.t = ts; model.sigma.s = ts.map((t) => merged.get(t));
  model.dirty = true;
}
function addSigmaPoint(t, v) {
  const g = model.sigma;
  if (g.t.length === 0 || t > g.t[g.t.length - 1]) {
    g.t.push(t); g.s.push(v);
    if (g.t.length > 20000) { g.t.shift(); g.s.shift(); }
  }
}

export const SEIS_SPAN = 50;
// The seismogram of a frame (samples every 0.01 since the previous frame), the last 50 kept.
export function addSeismogram(list) {
  const s = model.seis;
  for (const x of list) {
    const n = s.t.length;
    if (n && x.t <= s.t[n - 1]) continue;
    s.t.push(x.t); s.f.push(x.bottom_normal);
  }
  const tEnd = s.t[s.t.length - 1];
  let drop = 0;
  while (drop < s.t.length && s.t[drop] < tEnd - SEIS_SPAN) drop += 1;
  if (drop) { s.t.splice(0, drop); s.f.splice(0, drop); }
}

// A new page of song windows (those after `songSince`), the last span kept.
export function addSong(v) {
  const old = model.song ? model.song.windows : [];
  const windows = old.concat(v.windows);
  const last = windows.length ? windows[windows.length - 1].t : null;
  model.song = { ...v, windows: last == null ? [] : windows.filter((w) => w.t >= last - v.span) };
  model.songSince = last;
  emit('song');
}

// ---------------------------------------------------------------- frames
export function takeFrame(f) {
  model.lastFrame = f;
  lab.frames += 1;
  const h = f.header;
  addSeismogram(h.seismogram || []);
  addSigmaPoint(h.t, h.angles.sigma);
  const th = model.theta, p = h.perturbation;
  if (p.enabled && !th.perturbed && th.prev) { th.before = th.prev.slice(); th.beforeAt = th.prevAt; }
  th.perturbed = p.enabled;
  th.prev = h.angles.p_theta; th.prevAt = h.t;
  emit('frame', f);
}

// ---------------------------------------------------------------- slips by class
const isFailure = (s) => s.class === 'failure';
function keep(list) { if (list.length > KEEP_SLIPS) list.splice(0, list.length - KEEP_SLIPS); }

// The slips of a new run from its state: the latest of either class, the latest failures
// (more of them than `slips` holds when micro-slips are many), the counts, the slip under way.
export function slipsFromState(st) {
  const sl = model.slips;
  const failures = (st.failures || []).slice();
  const seen = new Set(failures.map((s) => s.t_start));
  for (const s of st.slips || []) if (isFailure(s) && !seen.has(s.t_start)) failures.push(s);
  failures.sort((a, b) => a.t_start - b.t_start);
  sl.failures = failures;
  sl.micro = (st.slips || []).filter((s) => !isFailure(s));
  sl.failureCount = st.failure_count ?? failures.length;
  sl.microCount = (st.slip_count ?? 0) - sl.failureCount;
  sl.open = st.slip_in_progress_since == null ? null
    : { t: st.slip_in_progress_since, failing: st.failure_in_progress_since != null, failingAt: st.failure_in_progress_since };
  sl.version += 1;
  emit('slips');
}
export function slipStarted(t) {
  model.slips.open = { t, failing: false, failingAt: null };
  model.slips.version += 1;
  emit('slips');
}
export function failureStarted(tStart, t) {
  const sl = model.slips;
  if (!sl.open || Math.abs(sl.open.t - tStart) > 1e-6) sl.open = { t: tStart, failing: true, failingAt: t };
  else { sl.open.failing = true; sl.open.failingAt = t; }
  sl.version += 1;
  emit('slips');
}
export function slipEnded(slip) {
  const sl = model.slips;
  if (isFailure(slip)) { sl.failures.push(slip); sl.failureCount += 1; keep(sl.failures); } else { sl.micro.push(slip); sl.microCount += 1; keep(sl.micro); }
  if (sl.open && Math.abs(sl.open.t - slip.t_start) < 1e-6) sl.open = null;
  else if (sl.open && sl.open.t < slip.t_end) sl.open = null;
  sl.version += 1;
  emit('slips');
}
// Failures since the start state, the one under way included.
export const failureTotal = () => model.slips.failureCount + (model.slips.open && model.slips.open.failing ? 1 : 0);
// [{a: start, b: end or null while under way}] of the failures
export function failureSpans() {
  const sl = model.slips;
  const out = sl.failures.map((s) => ({ a: s.t_start, b: s.t_end }));
  if (sl.open && sl.open.failing) out.push({ a: sl.open.t, b: null });
  return out;
}
// [{a, b}] of the micro-slips (and of the slip under way while it is not a failure)
export function microSpans() {
  const sl = model.slips;
  const out = sl.micro.map((s) => ({ a: s.t_start, b: s.t_end }));
  if (sl.open && !sl.open.failing) out.push({ a: sl.open.t, b: null });
  return out;
}
// The start times of the failures, the one under way included
export function failureStarts() {
  const sl = model.slips;
  const out = sl.failures.map((s) => s.t_start);
  if (sl.open && sl.open.failing) out.push(sl.open.t);
  return out;
}

// ---------------------------------------------------------------- the server's jobs
// A status older than the one the page holds is dropped: the reply to a cancel (still
// running) can arrive after the event that the job ended.
function newer(held, got) {
  if (!got) return !held;
  return !held || got.id > held.id || (got.id === held.id && held.running);
}
export function takeKnock(k) { if (newer(model.knock, k)) model.knock = k; }
export function takeScan(s) { if (newer(model.scan, s)) model.scan = s; }
// The twins' status. A finished status of the same twins replaces a finished one (the
// event of their end carries no signals, GET /api/twins has them): the signals held stay
// until the fetch brings them.
export function takeTwins(t) {
  const held = model.twins;
  if (!(newer(held, t) || (t && held && t.id === held.id && !t.running))) return;
  if (t && held && t.id === held.id && t.series.every((s) => !s.t.length) && held.series.some((s) => s.t.length)) {
    t = { ...t, series: t.series.map((s, k) => ({ ...(held.series[k] || s), failed_at: s.failed_at })) };
  }
  model.twins = t;
}
// The twins if forked from this run's state (those of an earlier run are not drawn)
export function thisRunsTwins() {
  const t = model.twins;
  return t && t.current_run !== false && t.id >= model.twinsRun ? t : null;
}
export function takeMode(m) {
  if (!m || !model.mode || m.id > model.mode.id || (m.id === model.mode.id && model.mode.running)) model.mode = m;
}

// The latest knock's result if it is of this run (a knock of an earlier run is not drawn)
export function thisRunsKnock() {
  const k = model.knock;
  return k && k.current_run !== false && k.id >= model.ring.knockRun ? k.result : null;
}
// The latest knock of this run that found a clean ring (a decaying fit leaving at most half
// the signal unexplained; a cancelled or failed knock, or one without a clean ring, after it
// leaves it in place, as the server does)
export function knockRing() {
  const r = thisRunsKnock(), g = model.ring;
  if (r && r.omega_ring != null && r.clean && (!g.ringKnock || model.knock.id >= g.ringKnock.id)) g.ringKnock = { id: model.knock.id, result: r };
  return g.ringKnock && g.ringKnock.id >= g.knockRun ? g.ringKnock.result : null;
}
// The knock whose ring is drawn and heard: the latest of this run, else the last that rang.
export const shownKnock = () => thisRunsKnock() || knockRing();
// ω_ring anew (`st`: the state, when it is known anew); tells 'ring' listeners the value before.
export function updateRing(st) {
  const g = model.ring;
  if (st) g.preset = st.omega_ring == null ? null : { omega: st.omega_ring, se: st.omega_ring_se };
  const k = knockRing();
  const before = g.omega;
  g.omega = k ? k.omega_ring : (g.preset ? g.preset.omega : null);
  emit('ring', { before, knock: k });
}

// The mode's result when it is of this run and of the state drawn
export function modeResult() {
  const m = model.mode, r = m && m.result, g = model.geometry;
  return r && m.current_run && g && r.positions.length === 3 * g.n_grains ? r : null;
}
export const modeAnimating = () => model.modeShown && modeResult() != null;

// ---------------------------------------------------------------- a new run
// A reset (to the start state, a preset or a prepared seed) or a restore: the series start
// again; the latest spectrum, the scan and the song were of the earlier run (the server
// dropped them too); a knock or twin faults the page holds now are of the earlier run.
export function clearSeries() {
  const s = model.samples;
  s.t = []; s.x = []; s.mu = []; s.p = [];
  model.nextSample = 0;
  model.sigma.t = []; model.sigma.s = [];
  model.seis.t = []; model.seis.f = [];
  model.song = null; model.songSince = null;
}
export function newRun(st) {
  slipsFromState(st);
  model.basePressure = st.config ? st.config.pressure : null;
  const th = model.theta;
  th.before = null; th.perturbed = !!(st.perturbation && st.perturbation.enabled);
  model.spectrum = null;
  model.scan = null;
  model.along = null;
  model.presetName = st.preset;
  model.presetModel = st.preset_model === undefined ? st.preset : st.preset_model;
  model.ring.knockRun = (model.knock ? model.knock.id : 0) + 1;
  model.twinsRun = (model.twins ? model.twins.id : 0) + 1;
  model.ring.ringKnock = null;
  emit('run', st);
  updateRing(st);
}
