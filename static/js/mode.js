// mode.js — the "See the mode" panel: compute the normal mode of a copy of the fault (the mode
// a tap excites most, or the top plate's), follow its phases, show it animated on the grains
// (view3d.js draws it) and return to the run's view; its figures and the colour key of the
// amplitude. Imports model.js, wire.js, view3d.js, format.js and dom.js.
import { model, on, takeMode, modeResult, modeAnimating } from './model.js';
import { api, fetchMode } from './wire.js';
import { modeOff, MODE_PERIOD_S } from './view3d.js';
import { fixed } from './format.js';
import { $ } from './dom.js';

const PI = Math.PI;

function setShown(on_) {
  model.modeShown = on_;
  $('mode-toggle').setAttribute('aria-pressed', String(on_));
  $('mode-toggle').textContent = on_ ? 'Back to the run' : 'Show the mode';
  showStatus();
}

function showStatus() {
  const m = model.mode, shown = modeAnimating();
  $('mode-cancel').disabled = !(m && m.running && !m.cancelling);
  $('mode-which').disabled = !!(m && m.running);
  for (const el of document.querySelectorAll('.key-run')) el.classList.toggle('hidden', shown);
  for (const el of document.querySelectorAll('.key-mode')) el.classList.toggle('hidden', !shown);
  const r = modeResult();
  $('mode-banner').classList.toggle('hidden', !shown);
  if (shown) {
    $('mode-banner').textContent = `the mode at ω = ${fixed(r.mode.omega / PI, 3)}π of the state at t = ${fixed(r.t, 1)}, ` +
      `one period shown in ${MODE_PERIOD_S} s, displacements exaggerated to ${$('mode-scale').value} d at most`;
  }
  modeOff();
  if (!m) { $('mode-status').textContent = 'no mode yet'; return; }
  if (m.running) {
    const p = m.phase;
    const what = !p ? 'starting' : p.name === 'finding_stick' ? 'following the copy to the end of its slip (modes are those of a stuck network)' : p.name === 'solving' ? `solving the network's ${p.dofs} degrees of freedom (a dense eigensolve: it cannot be interrupted)` : p.name === 'network' ? 'linearising the contact network' : 'projecting a tap of the top plate on the modes';
    $('mode-status').textContent = `mode ${m.id}: ${m.cancelling ? 'cancelling, once the eigensolve returns — ' : ''}${what}… ${fixed(m.elapsed_s, 0)} s`;
    return;
  }
  if (!r) {
    $('mode-status').textContent = m.result ? `mode ${m.id} was of an earlier state: show the mode again` : `mode ${m.id}: ${m.ended}`;
    return;
  }
  const f = r.mode;
  // a figure the server could not compute comes as null: shown as —, never as 0
  const pct = (v) => (v == null ? '—' : fixed(100 * v, 0));
  const grainsIn = f.participation_ratio == null ? '—' : String(Math.round(f.participation_ratio * model.geometry.n_grains));
  $('mode-status').innerHTML = `mode ${m.id}: <b>ω = ${fixed(f.omega / PI, 3)}π</b>, Q = ${r.q == null ? '∞' : fixed(r.q, 1)}` +
    (m.request.which === 'excited' ? `, ${pct(f.excitation)} % of a tap's response` : '') +
    `; ${pct(f.plate_participation)} % of its energy in the top plate, ${pct(f.z_polarisation)} % of the grains' motion along z, ` +
    `about ${grainsIn} grains take part (the state at t = ${fixed(r.t, 1)}, ${r.dofs_solved} degrees of freedom solved in ${fixed(r.solve_s, 1)} s)` +
    `. ${besideRing(f, r.q)}`;
}

// The mode beside the fault's measured ring, in words: whether it is the motion that rings
// (within 10 % of ω_ring), and, if not, what it is (overdamped, hardly excited by a tap).
export function besideRing(f, q) {
  const ring = model.ring.omega;
  if (ring == null) return 'Knock the fault to compare it with the fault\'s own ring (ω<sub>ring</sub>).';
  const ratio = f.omega / ring;
  const ringText = `ω<sub>ring</sub> = ${fixed(ring / PI, 3)}π`;
  if (Math.abs(ratio - 1) <= 0.1) return `It is the fault's ring: within ${fixed(100 * Math.abs(ratio - 1), 0)} % of ${ringText}.`;
  const why = [];
  if (q != null && q < 2) why.push(`it is overdamped (Q = ${fixed(q, 1)}: it dies within a period, nothing a class can see ring)`);
  if (f.excitation != null && f.excitation < 0.05) why.push(`a tap hardly sets it moving (${fixed(100 * f.excitation, 0)} % of its response)`);
  return `It is not the fault's ring: ${fixed(ratio, 2)} × ${ringText}` + (why.length ? `; ${why.join(', and ')}` : '') +
    ': this mode does not stand for the ring the knock measured.';
}

let pollTimer = null;
function poll() {
  // the phases come as events; a slow poll keeps the elapsed time moving between them
  clearInterval(pollTimer);
  pollTimer = setInterval(() => { if (model.mode && model.mode.running) fetchMode(); else clearInterval(pollTimer); }, 2000);
}

export function init() {
  $('mode-toggle').onclick = async () => {
    if (model.modeShown) { setShown(false); return; }
    setShown(true);
    // a mode of this run and of the chosen kind is shown at once; otherwise it is computed now
    const m = model.mode;
    if (m && m.running) { poll(); return; }
    if (modeResult() && m.request.which === $('mode-which').value) return;
    try {
      takeMode(await api('POST', 'mode', { which: $('mode-which').value }));
    } catch (e) {
      setShown(false);
      $('mode-status').textContent = e.message;
      return;
    }
    showStatus();
    poll();
  };
  $('mode-cancel').onclick = async () => {
    let error = null;
    try { takeMode(await api('DELETE', 'mode')); } catch (e) { error = e.message; }
    setShown(false);
    if (error) $('mode-status').textContent = error;
  };
  $('mode-scale').oninput = (e) => { $('mode-scale-val').textContent = fixed(Number(e.target.value), 2); showStatus(); };
  on('mode', showStatus);
  // a mode that ended without a result is not shown; a new run's state is another
  on('mode-ended', () => { if (!model.mode.result) setShown(false); });
  on('mode-stale', () => setShown(false));
}
