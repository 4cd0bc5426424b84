// main.js — the page assembled: the error log, the modules' panels and listeners, the first
// requests, the 3D view's loop and the live connection; window.faultLab, what end-to-end
// tests (and curious users, in the console) read. Imports every module of the page.
import { model, lab, failureSpans, microSpans, modeAnimating } from './model.js';
import * as wire from './wire.js';
import * as view3d from './view3d.js';
import * as layout from './layout.js';
import * as status from './status.js';
import * as controls from './controls.js';
import * as slip from './panels/slip.js';
import * as vibrations from './panels/vibrations.js';
import * as seismogram from './panels/seismogram.js';
import * as knock from './panels/knock.js';
import * as scan from './panels/scan.js';
import * as meter from './panels/meter.js';
import * as twins from './panels/twins.js';
import * as mode from './mode.js';
import * as sound from './sound.js';
import * as guide from './guide.js';
import { showError } from './dom.js';
import { plotsById } from './plots.js';

// the page's errors, the latest 100 (a test reads them; a drawing that fails every frame
// must not grow them without end)
const noteError = (m) => { lab.errors.push(m); if (lab.errors.length > 100) lab.errors.shift(); };
window.addEventListener('error', (e) => noteError(String(e.message || e.type)), true);
window.addEventListener('unhandledrejection', (e) => noteError(String(e.reason)));

Object.assign(lab, {
  samples: model.samples, sigmaSeries: model.sigma, seis: model.seis,
  along: () => model.along, scan: () => model.scan, knock: () => model.knock, song: () => model.song,
  twins: () => model.twins, meter: meter.meterState,
  mode: () => ({ status: model.mode, shown: model.modeShown, animating: modeAnimating() }),
  ring: () => model.ring.omega,
  drawn: view3d.drawn,
  lastFrame: () => model.lastFrame,
  spectrum: () => model.spectrum,
  spring: view3d.spring,
  slipSpans: failureSpans,
  failures: () => model.slips.failures,
  microSlips: microSpans,
  slips: () => ({ failures: model.slips.failureCount, micro: model.slips.microCount, open: model.slips.open }),
  plot: (id) => (plotsById.has(id) ? plotsById.get(id).state() : null),
  audio: () => ({ state: sound.audio.ctx ? sound.audio.ctx.state : 'none', playing: !!sound.audio.source, loops: sound.audio.loops, rings: sound.audio.rings }),
});
window.faultLab = lab;

for (const m of [view3d, layout, status, controls, slip, vibrations, seismogram, knock, scan, meter, twins, mode, sound, guide]) m.init();
layout.showGroup('slip');

async function main() {
  try {
    await wire.start();
  } catch (e) { showError(e); }
  view3d.start();
  wire.connect();
}
main();
