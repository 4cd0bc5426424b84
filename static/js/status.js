// status.js — the header's status line: running or paused, t, μ_eff, L_z, ω_AF, ω_ring, the
// failures and micro-slips counted since the start state, FAILURE lit while a failure is under
// way (a small "slipping" mark while a slip has not passed the failure thresholds), the
// perturbation, the connection. Imports model.js, format.js and dom.js.
import { model, on, failureTotal } from './model.js';
import { fixed } from './format.js';
import { $ } from './dom.js';

const PI = Math.PI;

function showCounts() {
  $('status-failures').textContent = String(failureTotal());
  $('status-micro').textContent = String(model.slips.microCount);
}

export function init() {
  on('frame', (f) => {
    const h = f.header;
    $('status-run').textContent = h.running ? 'running' : 'paused';
    $('status-run').className = 'pill ' + (h.running ? 'running' : 'paused');
    $('status-t').textContent = fixed(h.t, 1);
    $('status-mu').textContent = fixed(h.plate.mu_eff, 4);
    $('status-lz').textContent = fixed(h.plate.lz, 3);
    $('status-waf').textContent = fixed(h.omega_af / PI, 3);
    const failing = !!h.failing;
    $('status-failing').classList.toggle('hidden', !failing);
    $('status-slipping').classList.toggle('hidden', failing || !h.slipping);
    $('status-pert').classList.toggle('hidden', !h.perturbation.enabled);
  });
  on('slips', showCounts);
  on('run', showCounts);
  on('ring', () => {
    const w = model.ring.omega;
    $('status-wring').textContent = w == null ? 'not measured' : `${fixed(w / PI, 3)}π`;
  });
  on('connection', (up) => {
    $('status-conn').textContent = up ? 'live' : 'disconnected';
    $('status-conn').className = 'pill ' + (up ? 'on' : 'off');
  });
}
