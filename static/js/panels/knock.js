// panels/knock.js — knocking the fault: the "Knock the fault" panel (start, cancel, its
// status with the fitted ω_ring beside Eq. (1)'s ω_AF) and the "Knock" tab (the ring: the
// bottom plate's normal force after the knock, and its spectrum with ω_ring and ω_AF marked).
// A knock's result brings its tab forward. Imports model.js, wire.js, plots.js, format.js,
// layout.js and dom.js.
import { model, on, takeKnock, shownKnock } from '../model.js';
import { api } from '../wire.js';
import { LivePlot, robustRange } from '../plots.js';
import { fixed, num } from '../format.js';
import { registerPanel, showGroup, isClassroom } from '../layout.js';
import { $ } from '../dom.js';

const PI = Math.PI;
let ringPlot, specPlot;
// the time the page showed when the knock was asked for, and the knock's number
let pressedAt = null;

// How the ring decays, in words: e^(−γt) with γ written properly (a ring that grows over the
// fit says so).
function decay(gamma) {
  if (gamma == null || !Number.isFinite(gamma)) return '';
  if (gamma > 0) return ` (its amplitude decays as e<sup>−γt</sup>, γ = ${num(gamma, 2)} per time unit)`;
  return ` (its amplitude does not decay over the fit: γ = ${num(gamma, 2)} per time unit)`;
}

// The knock's status in the panel and, in the classroom view, large on the 3D view (a knock
// of this run, listening or done).
function showStatus() {
  setStatus();
  const k = model.knock;
  const mine = k && k.current_run !== false && k.id >= model.ring.knockRun;
  $('class-knock').innerHTML = classText(k);
  $('class-knock').classList.toggle('hidden', !(isClassroom() && mine));
}

// The knock for a projector: its ring in one line, and what to know of it (the panel's
// status says it in full).
function classText(k) {
  const r = k && k.result;
  if (!r || r.omega_ring == null) return $('knock-status').innerHTML;
  const notes = [r.slipping ? 'knocked during a slip' : '', r.perturbation_removed != null ? 'perturbation off in the copy' : '',
    r.clean ? '' : `not a clean ring: ω<sub>ring</sub> stays ${model.ring.omega == null ? 'unmeasured' : `${fixed(model.ring.omega / PI, 3)}π`}`].filter(Boolean);
  return `knock ${k.id} at t = ${fixed(r.t, 1)}: it rings at <b>ω<sub>ring</sub> = ${fixed(r.omega_ring / PI, 3)}π</b>, Q = ${r.q == null ? '∞' : fixed(r.q, 1)}` +
    ` (Eq. (1): ω<sub>AF</sub> = ${fixed(r.omega_af / PI, 3)}π)` + (notes.length ? `<br><span class="small">${notes.join('; ')}</span>` : '');
}

function setStatus() {
  const k = model.knock;
  $('knock-cancel').disabled = !(k && k.running);
  $('knock-start').disabled = !!(k && k.running);
  const heard = shownKnock();
  $('knock-hear').disabled = !(heard && heard.ring.length);
  if (!k) { $('knock-status').textContent = 'no knock yet'; return; }
  // a knock of an earlier run (before a reset, a preset or a restore) says nothing of this one
  if (k.current_run === false || k.id < model.ring.knockRun) {
    $('knock-status').textContent = k.running ? `knock ${k.id} of the earlier run: stopping…` : 'no knock of this run yet';
    return;
  }
  if (k.running) { $('knock-status').textContent = `knock ${k.id}: listening… ${fixed(k.followed, 0)} / ${k.horizon} time units`; return; }
  const r = k.result;
  if (!r) { $('knock-status').textContent = `knock ${k.id}: ${k.ended}`; return; }
  if (r.omega_ring == null) { $('knock-status').textContent = `knock ${k.id} at t = ${fixed(r.t, 1)}: no ring above 0.15π found`; return; }
  // the copy is of the lab's state when the request came, a little after what the page showed
  const seen = pressedAt && pressedAt.id === k.id && Math.abs(r.t - pressedAt.t) >= 0.05 ? ` (the page showed ${fixed(pressedAt.t, 1)})` : '';
  $('knock-status').innerHTML = `knock ${k.id} at t = ${fixed(r.t, 1)}${seen}: it rings at <b>ω<sub>ring</sub> = ${fixed(r.omega_ring / PI, 3)}π</b>, ` +
    `Q = ${r.q == null ? '∞' : fixed(r.q, 1)}${decay(r.gamma)}; Eq. (1) says ω<sub>AF</sub> = ${fixed(r.omega_af / PI, 3)}π, ` +
    `so the measured ring is ${fixed(r.omega_ring / r.omega_af, 2)} × Eq. (1)'s` + (r.slipping ? ' — the state was slipping (a failure or a micro-slip under way): this is the slip\'s ring' : '') +
    (r.perturbation_removed != null ? ' (the perturbation was switched off in the knocked copy, so that its forcing is not taken for the ring)' : '') +
    (r.clean ? '' : `; not a clean ring (the fit leaves ${fixed(100 * r.residual, 0)} % of the signal unexplained, or does not decay): ω<sub>ring</sub> stays ${model.ring.omega == null ? 'unmeasured' : `${fixed(model.ring.omega / PI, 3)}π`}`);
}

function draw() {
  // the latest knock's ring, or, after a knock cancelled or without a ring, the last one found
  const r = shownKnock();
  if (!r) {
    ringPlot.set([[0, 30], [null, null]], { marks: { empty: true } });
    specPlot.set([[0, 4], [null, null]], { marks: { empty: true } });
    $('knock-key').textContent = 'knock the fault in the panel';
    return;
  }
  const xs = r.ring.map((_, i) => i * r.ring_every);
  const ys = r.ring.map((v) => 100 * v);
  ringPlot.set([xs, ys], { marks: { yr: robustRange(ys), fitFrom: r.fit_from } });
  const lines = [];
  if (r.omega_ring != null) lines.push({ x: r.omega_ring / PI, color: '#2a9d8f', label: 'ω_ring (fit)' });
  lines.push({ x: r.omega_af / PI, color: '#d62728', label: 'ω_AF (Eq. 1)' });
  specPlot.set([r.spectrum_omega.map((w) => w / PI), r.spectrum_power], { marks: { lines } });
  $('knock-key').textContent = `${r.knock} at t = ${fixed(r.t, 1)}; the fit from ${fixed(r.fit_from, 1)} on, residual ${fixed(100 * r.residual, 0)} %`;
}

export function init() {
  ringPlot = new LivePlot($('plot-knock'), {
    x: { label: 'time after the knock [time units]', name: 'τ', fmt: (v) => fixed(v, 2) },
    y: { label: 'ΔF [% of load]', range: (lo, hi, pl) => pl.marks.yr || null },
    series: [{ label: 'ΔF', color: '#3d6fb6', unit: '% of the load', width: 1.2, fmt: (v) => num(v, 3) }],
    over: (p, m) => {
      if (m.empty) { p.banner('knock the fault in the “Knock the fault” panel'); return; }
      p.vline(m.fitFrom, '#e8893a', { label: 'fit from here', dash: [4, 3], width: 1 });
    },
  });
  specPlot = new LivePlot($('plot-knock-spec'), {
    x: { label: 'ω [π rad/time unit]', name: 'ω', fmt: (v) => `${fixed(v, 3)}π` },
    y: { label: 'power [largest = 1]', range: () => [0, 1.05] },
    series: [{ label: 'power', color: '#264653', fmt: (v) => fixed(v, 3) }],
    over: (p, m) => {
      if (m.empty) return;
      (m.lines || []).forEach((l, k) => p.vline(l.x, l.color, { label: l.label, row: k }));
    },
  });
  $('knock-start').onclick = async () => {
    const req = { form: $('knock-form').value, size: Number($('knock-size').value), horizon: Number($('knock-horizon').value) };
    const shown = model.lastFrame ? model.lastFrame.header.t : null;
    try {
      const k = await api('POST', 'knock', req);
      pressedAt = shown == null ? null : { id: k.id, t: shown };
      takeKnock(k);
      showStatus();
    } catch (e) { $('knock-status').textContent = e.message; }
  };
  $('knock-cancel').onclick = async () => {
    try { takeKnock(await api('DELETE', 'knock')); showStatus(); } catch (e) { $('knock-status').textContent = e.message; }
  };
  $('knock-form').onchange = (e) => {
    // a sensible size for each form: a velocity of 0.01 d/time, or 5 % of the pressure
    $('knock-size').value = e.target.value.startsWith('plate') ? '0.01' : '0.05';
  };
  on('knock', showStatus);
  on('ring', showStatus);
  on('layout', showStatus);
  on('knock-result', () => showGroup('knock', true));
  registerPanel('knock', draw);
}
