// controls.js — the panels on the right and the buttons on the view: start, pause, reset; the
// colour of the grains; the pressure perturbation (form, A, ω, one click to ω_ring, ω_AF or
// off resonance; the server's state shown); the simulation (preset, speed, replica spectra);
// the files (snapshot, recording, continue a recording); the classroom bar's perturbation
// switch; the panel's ω, A and form for the panels that use them (`panelPerturbation`, told
// as 'sliders'). Imports model.js, wire.js, view3d.js, layout.js, format.js and dom.js.
import { model, on, emit } from './model.js';
import { api, withToken, fetchAlong } from './wire.js';
import { setColourBy } from './view3d.js';
import { showGroup } from './layout.js';
import { fixed } from './format.js';
import { $, showError } from './dom.js';

const PI = Math.PI;

function showColourKeys(c) {
  for (const el of document.querySelectorAll('.key-class')) el.classList.toggle('off-key', c !== 'class');
  for (const el of document.querySelectorAll('.key-speed')) el.classList.toggle('off-key', c !== 'speed');
}

// The perturbation the panel is set to (on or not): ω [rad/time], A (a share of p₀), form.
export const panelPerturbation = () => ({ omega: Number($('omega').value) * PI, amplitude: Number($('amp').value) / 100, form: $('form').value });

export function showSliders() {
  $('amp-val').textContent = fixed(Number($('amp').value), 1);
  $('omega-val').textContent = fixed(Number($('omega').value), 2);
  $('class-omega').textContent = `ω = ${fixed(Number($('omega').value), 2)}π, A = ${fixed(Number($('amp').value), 1)} %`;
  emit('sliders');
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
function setOmega(omega) {
  $('omega').value = Math.min(4, Math.max(0.2, omega / PI)).toFixed(2);
  showSliders();
  if ($('perturb-on').checked) sendPerturbation();
}

function showPreset(name, modelName) {
  const m = model.presets.find((q) => q.name === modelName);
  const other = $('preset').querySelector('option[value=""]');
  if (other) other.textContent = name || !m ? '(another state)' : `(a restored state of ${m.name}'s model)`;
  $('preset').value = name || '';
  const p = model.presets.find((q) => q.name === name);
  $('preset-summary').textContent = p ? p.summary
    : m ? `A state of the ${m.name} preset's model, not its shipped state (restored, or prepared from another seed; the ring and slip rate shown are the model's, measured on the shipped state): ${m.summary}`
      : 'a state that is not of a preset\'s model (its own parameters)';
}

function showSpectrumStatus() {
  const s = model.spectrum;
  if (!s) { $('spectrum-status').textContent = 'no spectrum yet'; return; }
  $('spectrum-status').textContent =
    `t = ${fixed(s.t, 1)}: ω* = ${fixed(s.omega_star / PI, 2)}π, ω_AF = ${fixed(s.omega_af / PI, 2)}π, peak ${fixed(s.peak, 3)}, Σ = ${fixed(s.bin_sum, 3)}`;
}

function onFrame(f) {
  const h = f.header, p = h.perturbation;
  $('sim-rate').textContent = h.running ? fixed(h.sim_rate, 2) : '0 (paused)';
  const limited = h.running && h.real_time_factor != null && h.sim_rate > 0 && h.sim_rate < 0.8 * h.real_time_factor;
  $('rate-note').textContent = limited ? ` — below the ${h.real_time_factor} asked: this is as fast as this machine steps ${model.geometry ? model.geometry.n_grains : ''} grains` : '';
  // follow a speed set elsewhere (another browser, the REST API) unless the user is choosing
  const want = h.real_time_factor == null ? '' : String(h.real_time_factor);
  const sel = $('speed');
  if (document.activeElement !== sel && sel.value !== want) {
    // a speed not in the list (set through the API) gets its own entry
    if (![...sel.options].some((o) => o.value === want)) sel.add(new Option(`${want} time units / s`, want));
    sel.value = want;
  }
  $('class-perturb').setAttribute('aria-pressed', String(p.enabled));
  $('class-perturb').textContent = p.enabled ? `perturbation on (ω = ${fixed(p.omega_over_pi, 2)}π)` : 'perturbation off';
  $('pert-server').textContent = p.enabled
    ? `${p.form}, A = ${fixed(100 * p.amplitude, 1)} %, ω = ${fixed(p.omega_over_pi, 3)}π, p/p₀ = ${fixed(p.pressure_factor, 4)}`
    : (p.amplitude_now > 0 ? 'ramping off' : 'off');
  $('pert-server').dataset.amplitude = p.enabled ? p.amplitude : 0;
  $('pert-server').dataset.omega = p.omega;
}

// ω_ring anew: the buttons that use it, and what they say it is (`k`: the knock it is of)
function onRing({ knock: k }) {
  const w = model.ring.omega, g = model.ring;
  for (const id of ['omega-ring', 'omega-off', 'knock-perturb']) $(id).disabled = w == null;
  const what = k
    ? `the knock at t = ${fixed(k.t, 1)}: ω_ring = ${fixed(k.omega_ring / PI, 3)}π, Q = ${k.q == null ? '∞' : fixed(k.q, 1)}`
    : (g.preset ? `the preset's ring-down: ω_ring = ${fixed(g.preset.omega / PI, 3)}π ± ${fixed(g.preset.se / PI, 3)}π` : null);
  $('omega-ring').title = what || 'no measured ω_ring yet: knock the fault';
  $('omega-off').title = w == null ? 'knock the fault first' : `ω_ring/2 = ${fixed(w / 2 / PI, 3)}π: an octave below the fault's own frequency`;
}

export function init() {
  for (const id of ['snapshot-download', 'recording-download']) {
    const a = $(id);
    if (a) a.href = withToken(a.getAttribute('href'));
  }
  $('start').onclick = () => api('POST', 'start').catch(showError);
  $('pause').onclick = () => api('POST', 'pause').catch(showError);
  $('reset').onclick = () => api('POST', 'reset').catch(showError);
  $('colour-by').onchange = (e) => { showColourKeys(e.target.value); setColourBy(e.target.value); };
  showColourKeys('class');

  for (const id of ['amp', 'omega']) $(id).addEventListener('input', () => { showSliders(); if ($('perturb-on').checked) sendPerturbation(); });
  $('form').onchange = () => { emit('sliders'); if ($('perturb-on').checked) sendPerturbation(); };
  $('perturb-on').onchange = sendPerturbation;
  $('class-perturb').onclick = () => { $('perturb-on').checked = !$('perturb-on').checked; sendPerturbation(); };
  $('omega-ring').onclick = () => { if (model.ring.omega != null) setOmega(model.ring.omega); };
  $('omega-off').onclick = () => { if (model.ring.omega != null) setOmega(model.ring.omega / 2); };
  $('knock-perturb').onclick = () => {
    if (model.ring.omega == null) return;
    $('perturb-on').checked = true;
    setOmega(model.ring.omega);
    sendPerturbation();
  };
  $('omega-af').onclick = () => {
    if (!model.lastFrame) return;
    $('omega').value = (model.lastFrame.header.omega_af / PI).toFixed(2);
    showSliders();
    if ($('perturb-on').checked) sendPerturbation();
  };
  showSliders();

  $('speed').onchange = (e) => {
    const v = e.target.value;
    api('POST', 'speed', { real_time_factor: v === '' ? null : Number(v) }).catch(showError);
  };
  $('preset').onchange = async (e) => {
    if (!e.target.value) return;
    try { const st = await api('POST', 'reset', { preset: e.target.value }); showPreset(st.preset, st.preset_model === undefined ? st.preset : st.preset_model); } catch (err) { showError(err); }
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
      $('spectrum-status').textContent = `replica #${r.id} from t = ${fixed(r.t, 1)} running (window ${r.window} time units)…`;
    } catch (e) { $('spectrum-status').textContent = e.message; }
  };

  $('snapshot-upload').onchange = async (e) => {
    const file = e.target.files[0];
    if (!file) return;
    try {
      const buf = await file.arrayBuffer();
      const st = await api('POST', 'snapshot', buf, true);
      $('file-status').textContent = `restored ${file.name}: t = ${fixed(st.t, 1)}` + (st.preset_model ? `, ${st.preset_model}'s model` : ', a model of its own');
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
      $('file-status').textContent = `continuing ${file.name} from its checkpoint at t = ${fixed(st.t, 2)} (paused)`;
    } catch (err) { showError(err); }
    e.target.value = '';
  };
  $('snapshot-download').addEventListener('click', () => {
    const t = model.lastFrame ? fixed(model.lastFrame.header.t, 1) : '?';
    $('file-status').textContent = `snapshot of the state at t = ${t} downloading as fault-lab.flstate (the browser's downloads list has it); ⤒ restore loads it back`;
  });
  $('recording-download').onclick = (e) => {
    // a server started without --record has no recording: say so instead of a broken download
    if (!model.recording) { e.preventDefault(); $('file-status').textContent = 'not recording: start the server with --record FILE.rrd'; }
  };

  on('frame', onFrame);
  on('ring', onRing);
  on('spectrum', showSpectrumStatus);
  on('presets', () => {
    const sel = $('preset');
    for (const p of model.presets) sel.add(new Option(p.name, p.name));
    sel.add(new Option('(another state)', ''));
  });
  on('first-state', (st) => {
    $('recording-download').title = st.recording ? `download ${st.recording}` : 'not recording (start with --record FILE.rrd)';
    $('omega').value = Math.min(4, Math.max(0.2, st.omega_af / PI)).toFixed(2);
    showSliders();
  });
  on('run', (st) => {
    $('spectrum-status').textContent = 'no spectrum yet';
    $('along-on').checked = st.spectra_along_every != null;
    showPreset(st.preset, model.presetModel);
  });
}
