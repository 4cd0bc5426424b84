// wire.js — the client of the server: REST requests (with the token of a lab served off
// loopback), the WebSocket /api/ws (binary frames "FLF1": JSON header + Float32 positions,
// Float32 speeds, Uint8 classes; JSON text events), and the fetches that follow them (the
// plate history, the song, the spectra along the run, the latest spectrum, the twin faults'
// signals, a new run's state and geometry). Everything it receives goes into the model (model.js), which tells the
// views. Imports model.js and dom.js only.
import {
  model, lab, emit, touch, addSamples, addSigma, addSong, takeFrame, clearSeries, newRun,
  slipStarted, failureStarted, slipEnded, takeScan, takeKnock, takeMode, takeTwins, updateRing,
} from './model.js';
import { $, showError } from './dom.js';

// A lab served off loopback needs its token: the address it prints carries it in the
// fragment (#token=…), which the browser never sends to the server; every request carries it.
const token = new URLSearchParams(location.hash.slice(1)).get('token');
export const withToken = (url) => (token ? `${url}${url.includes('?') ? '&' : '?'}token=${encodeURIComponent(token)}` : url);

export async function api(method, path, body, raw) {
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

// ---------------------------------------------------------------- fetches
// One history fetch per run at a time; a page that arrives after another run has started
// (two quick resets) is dropped, and that run fetches its own.
let restartGen = 0;
let fetchingHistory = null;
async function fetchHistory(since, gen = restartGen) {
  if (fetchingHistory === gen) return;
  fetchingHistory = gen;
  try {
    for (;;) {
      // pages of at most 20 000 samples (the server's page size)
      const h = await api('GET', `history?since=${since}&max=20000`);
      if (gen !== restartGen) break;
      takeSamples(h.from, h.samples);
      addSigma(h.sigma || []);
      if (h.samples.length < 20000) break;
      since = h.from + h.samples.length;
    }
  } catch (e) { showError(e); }
  if (fetchingHistory === gen) fetchingHistory = null;
}
function takeSamples(from, list) {
  if (!addSamples(from, list)) fetchHistory(model.nextSample);
}

// At most one fetch every `every` ms (a second), and always one after the latest request.
function throttled(get, every = 1000) {
  let last = 0, timer = null;
  return () => {
    if (timer) return;
    const wait = Math.max(0, every - (performance.now() - last));
    timer = setTimeout(async () => {
      timer = null; last = performance.now();
      try { await get(); } catch (e) { showError(e); }
    }, wait);
  };
}
// the spectra along the run
export const fetchAlong = throttled(async () => { model.along = await api('GET', 'spectra/along'); emit('along'); });
// the song: each fetch asks only for the windows after the last one held; a page asked for
// before a new run started (a reset while it was on its way) is of the earlier run: dropped
const fetchSong = throttled(async () => {
  const gen = restartGen;
  const page = await api('GET', 'song' + (model.songSince == null ? '' : `?since=${model.songSince}`));
  if (gen === restartGen) addSong(page);
});

async function loadSpectrum() {
  try {
    model.spectrum = await api('GET', 'spectrum/latest');
    emit('spectrum');
  } catch (e) { showError(e); }
}

export async function fetchScan() {
  try { takeScan(await api('GET', 'scan')); } catch (e) { showError(e); }
  emit('scan');
}
export async function fetchKnock() {
  try { takeKnock(await api('GET', 'knock')); } catch (e) { showError(e); }
  emit('knock');
  updateRing(null);
}
export async function fetchTwins() {
  try { takeTwins(await api('GET', 'twins')); } catch (e) { showError(e); }
  emit('twins');
}
// the running twins' signals so far, at most every 2 s (the status holds them all)
export const fetchTwinsSoon = throttled(fetchTwins, 2000);
export async function fetchMode() {
  try { takeMode(await api('GET', 'mode')); } catch (e) { showError(e); }
  emit('mode');
}

// ---------------------------------------------------------------- frames and events
export function decodeFrame(buf) {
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
  const h = f.header;
  takeSamples(h.recent_from, h.recent);
  takeFrame(f);
  if ((h.seismogram || []).length) fetchSong();
  if (h.spectrum_id > model.shownSpectrum) { model.shownSpectrum = h.spectrum_id; loadSpectrum(); }
}

function onEvent(ev) {
  switch (ev.event) {
    case 'slip_start': slipStarted(ev.t); break;
    case 'failure_start': failureStarted(ev.t_start, ev.t); break;
    case 'slip_end': slipEnded(ev.slip); break;
    case 'spectrum_done':
      if (ev.id > model.shownSpectrum) { model.shownSpectrum = ev.id; model.spectrum = ev.spectrum; emit('spectrum'); }
      fetchAlong();
      break;
    case 'error': showError(new Error(ev.message)); break;
    case 'scan_progress':
      if (model.scan && model.scan.id === ev.id) { model.scan.done = ev.done; model.scan.total = ev.total; emit('scan'); }
      break;
    case 'scan_ended': model.scan = ev.status; emit('scan'); break;
    case 'knock_progress':
      if (model.knock && model.knock.id === ev.id) { model.knock.followed = ev.followed; emit('knock'); }
      break;
    case 'knock_ended':
      model.knock = ev.status; emit('knock'); updateRing(null);
      if (ev.status.result) emit('knock-result');
      break;
    case 'twins_progress':
      if (model.twins && model.twins.id === ev.id && model.twins.running) { model.twins.followed = ev.followed; emit('twins'); }
      break;
    case 'twins_ended':
      // the event says how they ended; their signals come with the status
      takeTwins(ev.status); emit('twins'); fetchTwins();
      break;
    case 'mode_progress':
      if (model.mode && model.mode.id === ev.id && model.mode.running) { model.mode.phase = ev.phase; model.mode.elapsed_s = ev.elapsed_s; emit('mode'); }
      break;
    case 'mode_ended':
      if (!model.mode || ev.status.id >= model.mode.id) {
        model.mode = ev.status;
        emit('mode-ended');
        emit('mode');
      }
      break;
    case 'state':
      // a new run: reset (to the start state, a preset or a prepared seed) or a restore
      if (/^reset(:|$)/.test(String(ev.what)) || String(ev.what).endsWith(' restored')) restart().catch(showError);
      break;
    default: break;
  }
}

function connect() {
  const url = `${location.protocol === 'https:' ? 'wss' : 'ws'}://${location.host}${location.pathname.replace(/[^/]*$/, '')}api/ws`;
  const ws = new WebSocket(withToken(url));
  ws.binaryType = 'arraybuffer';
  ws.onopen = () => emit('connection', true);
  ws.onclose = () => { emit('connection', false); setTimeout(connect, 1500); };
  ws.onerror = () => {};
  ws.onmessage = (m) => {
    if (typeof m.data === 'string') {
      let ev = null;
      try { ev = JSON.parse(m.data); } catch { /* not an event */ }
      if (ev) onEvent(ev);
    } else {
      const t0 = performance.now();
      const f = decodeFrame(m.data);
      if (f) onFrame(f);
      lab.ms.frame += performance.now() - t0;
    }
  };
}

// ---------------------------------------------------------------- a new run
export async function restart() {
  const gen = ++restartGen;
  // a mode of the earlier state says nothing of this one
  if (model.mode) model.mode.current_run = false;
  emit('mode-stale');
  const g = await api('GET', 'geometry');
  if (gen !== restartGen) return;
  if (!model.geometry || JSON.stringify(g) !== JSON.stringify(model.geometry)) {
    model.geometry = g;
    emit('geometry', g);
  }
  clearSeries();
  const st = await api('GET', 'state');
  if (gen !== restartGen) return;
  newRun(st);
  fetchScan();
  fetchAlong();
  await fetchHistory(0, gen);
  touch();
}

// The page's first requests, then the live connection.
export async function start() {
  model.presets = await api('GET', 'presets');
  emit('presets');
  const st = await api('GET', 'state');
  model.recording = st.recording;
  emit('first-state', st);
  await restart();
  await fetchScan();
  await fetchKnock();
  await fetchMode();
  await fetchTwins();
}
export { connect };
