// status.js — the header's status line: running or paused, t, μ_eff, L_z, ω_AF, ω_ring, the
// failures and micro-slips counted since the start state, FAILURE lit while a failure is under
// way (a small "slipping" mark while a slip has not passed the failure thresholds), the
// perturbation, how far the page is behind the lab (its clock against the frame shown, every
// 2 s), the connection. Imports model.js, wire.js (the clock), format.js and dom.js.
import { model, lab, on, failureTotal } from './model.js';
import { api } from './wire.js';
import { fixed } from './format.js';
import { $ } from './dom.js';

const PI = Math.PI;

function showCounts() {
  $('status-failures').textContent = String(failureTotal());
  $('status-micro').textContent = String(model.slips.microCount);
}

// The page's lag: the lab's clock (the latest frame its worker published) against the frame
// the page shows when it asks, in time units, and in seconds at the pace the clock moved
// since the last ask. Far behind (over 5 time units) is marked; the latest 300 readings are
// kept for the browser test's figures.
const FAR_BEHIND = 5;
let lastClock = null;
async function measureLag() {
  const f = model.lastFrame;
  if (!f || document.hidden) return;
  const shown = f.header.t;
  let c;
  try { c = await api('GET', 'clock'); } catch { return; }
  const now = performance.now();
  const tu = Math.max(0, c.t - shown);
  const pace = lastClock && c.running && lastClock.running && c.t > lastClock.t ? (c.t - lastClock.t) / ((now - lastClock.at) / 1000) : null;
  lastClock = { t: c.t, at: now, running: c.running };
  const s = tu === 0 ? 0 : pace ? tu / pace : null;
  lab.lag.push({ tu, s, running: c.running });
  if (lab.lag.length > 300) lab.lag.shift();
  $('status-lag').classList.remove('hidden');
  $('status-lag').classList.toggle('far', tu > FAR_BEHIND);
  // narrow windows show the number alone ("lag 0.4"): the title says what it counts
  $('status-lag-tu').innerHTML = `${fixed(tu, 1)}<span class="wide-unit"> t.u.` + (s != null && s >= 0.05 ? ` (${fixed(s, 1)} s)` : '') + '</span>';
}

export function init() {
  setInterval(measureLag, 2000);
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
