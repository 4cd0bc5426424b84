// guide.js — the teacher's guide on the page: the steps of docs/teaching.md, each bringing its
// plots' tab forward and outlining the panels it is about. Imports model.js, layout.js and
// dom.js.
import { lab } from './model.js';
import { showGroup, isClassroom } from './layout.js';
import { $ } from './dom.js';

const GUIDE = [
  { title: '1. Start the fault', focus: ['start', 'preset', 'plot-x', 'plot-mu'],
    text: '<p>For a class, choose the <b>light-plate</b> preset (Simulation panel): its plate <b>fails</b> — a large slip, a laboratory earthquake — a few times in 1000 time units, with many small micro-slips between, while the default <i>spec-default</i> fails about once in 500. Press <b>Start</b>. The top plate is pressed down and pulled to the right by a soft spring (yellow, right of the box) whose far end, the green block, moves at constant speed. Watch <b>top-plate x</b>: it barely moves (stick) while the spring stretches and <b>μ<sub>eff</sub></b> rises. <b>Classroom view</b> (key C) shows the fault large for a projector.</p>' },
  { title: '2. Stick and slip', focus: ['plot-x', 'plot-mu', 'slip-list', 'status-failing'],
    text: '<p>Then it fails: x jumps, μ<sub>eff</sub> drops, the spring shortens, the red <b>FAILURE</b> label lights. A laboratory earthquake. Each failure is shaded red in the plots and listed with its duration, its jump Δx and its fastest speed. Between failures the plate may jerk a little: <b>micro-slips</b>, ticked lightly along the top of the plots and counted apart in the header (a grey <i>slipping</i> mark shows while a slip is under way that has not become a failure).</p>' },
  { title: '3. Knock the fault and hear it ring', focus: ['knock-panel', 'plot-knock', 'plot-knock-spec'],
    text: '<p>Wait for a stick phase (no FAILURE label), then press <b>Knock the fault</b>: a copy of the running fault is tapped and listened to, beside the run. The <b>Knock</b> tab shows the bottom plate\'s force ringing and dying away; its fitted frequency is <b>ω<sub>ring</sub></b>, the fault\'s own. Compare it with Eq. (1)\'s ω<sub>AF</sub> (red): the paper\'s first guess, a wave between two walls. <b>▶ hear the ring</b> plays it; switch on <b>Hear it</b> to hear the seismogram (the live fault, its ring included, played 220 times faster).</p>' },
  { title: '4. Tune ω across the resonance', focus: ['meter', 'omega-ring', 'omega-off', 'omega-af', 'perturb-on', 'plot-seis'],
    text: '<p>Click <b>ω<sub>ring</sub> (measured)</b> and tick <b>on</b>: the pressure oscillates by 5 % at the fault\'s own frequency. The <b>response meter</b> reads how strongly the bottom plate\'s normal stress answers at that ω: its <b>gain</b> (1 = the load carried as a slow push would be), with the unperturbed floor. Each ω tried leaves a point on its curve: try <b>off resonance</b> (ω<sub>ring</sub>/2), <b>ω<sub>AF</sub></b> and the ω slider, and the class draws the resonance curve. The seismogram keeps a fixed scale meanwhile.</p>' },
  { title: '5. Shake it — or leave it?', focus: ['twins-panel', 'plot-twins-x', 'plot-twins-mu', 'twins-result'],
    text: '<p>Does shaking at the right frequency bring the earthquake sooner? Chance moves every failure, so one run cannot tell. <b>Shake one, leave one</b> forks the fault into copies run to their next failure: one shaken at the panel\'s ω and A, one left alone, and null twins nudged by 10⁻⁹, whose spread is what chance alone does. The <b>Twin faults</b> tab draws them and gives the answer. Try ω<sub>ring</sub>, then ω<sub>ring</sub>/2.</p>' },
  { title: '6. Does it sing by itself?', focus: ['plot-seis', 'plot-sgram', 'plot-share'],
    text: '<p>Switch the perturbation off. The <b>seismogram</b> is the bottom plate\'s force as the run goes; its <b>spectrogram</b> shows which ω it carries, with ω<sub>ring</sub> dashed. The <b>song share</b> is the part of its power near ω<sub>ring</sub>: above 0.5 the fault sings at its own frequency. Watch it after a failure, and late in a stick phase. (While a perturbation is on, the share shows the response at the drive instead: forced power is not singing.)</p>' },
  { title: '7. See the mode', focus: ['mode-panel', 'view'],
    text: '<p>Press <b>Show the mode</b>: the fault\'s contact network, taken as springs, is solved for its normal modes beside the run, and the mode a tap of the top plate sets ringing most is animated on the grains, its displacement exaggerated (the slider) and the grains coloured by how much they move. Do the grains that move most (red) belong to the backbone or are they loose rattlers? Press again for the run (backbone blue, rattlers orange) and compare.</p>' },
  { title: '8. Save the session for the class', focus: ['recording-download', 'snapshot-download'],
    text: '<p>A server started with <code>--record session.rrd</code> records everything: plate signals, the seismogram and its spectrogram, the knocks, the twin faults, the modes shown, the grains. <b>⤓ recording</b> downloads it; open it in the Rerun viewer, or <b>continue a recording</b> from any of its checkpoints. <b>⤓ snapshot</b> saves the state now.</p>' },
];

let step = 0;
function show() {
  document.querySelectorAll('.guide-focus').forEach((e) => e.classList.remove('guide-focus'));
  const g = GUIDE[step];
  $('guide-title').textContent = g.title;
  $('guide-text').innerHTML = g.text;
  $('guide-step').textContent = `step ${step + 1} of ${GUIDE.length}`;
  $('guide-prev').disabled = step === 0;
  $('guide-next').textContent = step === GUIDE.length - 1 ? 'done' : 'next ›';
  const fig = g.focus.map((id) => $(id) && $(id).closest('#plots figure')).find((f) => f);
  if (fig && !isClassroom()) showGroup(fig.dataset.group);
  for (const id of g.focus) {
    const e = $(id);
    if (!e) continue;
    const box = e.closest('fieldset, figure') || e;
    box.classList.add('guide-focus');
  }
  const first = $(g.focus[0]);
  // the step's first control itself in view (its panel may be taller than the column)
  if (first) first.scrollIntoView({ block: 'nearest' });
  lab.guide = { open: true, step };
  lab.guideFirst = g.focus[0];
  place();
}

// The box goes where it covers least of what its step outlines: of nine places on the
// window (its corners, the middles of its edges, its centre) and the top corners of the 3D
// view, the one whose overlap with the outlined panels and plots is smallest (ties: the
// first, bottom left).
function place() {
  const box = $('guide');
  if (box.classList.contains('hidden')) return;
  const outlined = [...document.querySelectorAll('.guide-focus')]
    .map((e) => e.getBoundingClientRect()).filter((r) => r.width > 0 && r.height > 0);
  const w = box.offsetWidth, h = box.offsetHeight, m = 16;
  const top = (document.querySelector('header') || { offsetHeight: 0 }).offsetHeight + m;
  const xs = [m, Math.max(m, innerWidth - w - m), Math.max(m, (innerWidth - w) / 2)];
  const ys = [Math.max(top, innerHeight - h - m), top, Math.max(top, (innerHeight - h) / 2)];
  const spots = ys.flatMap((y) => xs.map((x) => [x, y]));
  const view = $('view-wrap') && $('view-wrap').getBoundingClientRect();
  if (view && view.width > 0) spots.push([view.left + 8, view.top + 8], [Math.max(m, view.right - w - 8), view.top + 8]);
  let best = null;
  for (const [x, y] of spots) {
    let covered = 0;
    for (const r of outlined) {
      const ox = Math.min(x + w, r.right) - Math.max(x, r.left);
      const oy = Math.min(y + h, r.bottom) - Math.max(y, r.top);
      if (ox > 0 && oy > 0) covered += ox * oy;
    }
    if (!best || covered < best.covered - 1) best = { x, y, covered };
  }
  box.style.left = `${Math.round(best.x)}px`;
  box.style.top = `${Math.round(best.y)}px`;
  box.style.bottom = 'auto';
}
function close() {
  $('guide').classList.add('hidden');
  document.querySelectorAll('.guide-focus').forEach((e) => e.classList.remove('guide-focus'));
  lab.guide = { open: false, step };
}

export function init() {
  $('guide-open').onclick = () => { $('guide').classList.remove('hidden'); show(); };
  $('guide-prev').onclick = () => { if (step > 0) { step -= 1; show(); } };
  // "done" on the last step closes the guide; opened again, it starts from the first
  $('guide-next').onclick = () => { if (step < GUIDE.length - 1) { step += 1; show(); } else { close(); step = 0; } };
  $('guide-close').onclick = close;
  lab.guide = { open: false, step: 0 };
  lab.guideSteps = GUIDE.length;
  window.addEventListener('resize', place);
}
