// layout.js — where the plots are and when they redraw: the tabs (one group of plots at a
// time below the 3D view; a result the user asked for brings its group forward unless the
// user picked a tab in the last 10 s), the classroom view (key C: the fault large, x and
// μ_eff below it, the main buttons on a bar above the view), full screen, and the redraw —
// 4 times a second, the panels of the group shown, when the model has changed. Imports
// model.js and dom.js.
import { model, lab, emit } from './model.js';
import { $ } from './dom.js';

const panels = new Map();   // group → [draw]
export function registerPanel(group, draw) {
  if (!panels.has(group)) panels.set(group, []);
  panels.get(group).push(draw);
}

export const isClassroom = () => document.body.classList.contains('classroom');
export const shownGroup = () => (isClassroom() ? 'slip' : $('plots').dataset.group);

let tabPicked = -1e9;
export function showGroup(group, auto) {
  if (auto && performance.now() - tabPicked < 10000) return;
  $('plots').dataset.group = group;
  for (const b of document.querySelectorAll('#plot-tabs button')) b.setAttribute('aria-selected', String(b.dataset.group === group));
  // the classroom view keeps x and μ_eff: the group chosen shows when it is left
  if (!isClassroom()) {
    for (const f of document.querySelectorAll('#plots figure')) f.classList.toggle('shown', f.dataset.group === group);
  }
  lab.group = group;
  model.dirty = true;
}

export function setClassroom(on) {
  document.body.classList.toggle('classroom', on);
  $('classroom-toggle').setAttribute('aria-pressed', String(on));
  $('class-bar').classList.toggle('hidden', !on);
  for (const f of document.querySelectorAll('#plots figure')) f.classList.toggle('shown', on ? f.dataset.group === 'slip' : f.dataset.group === $('plots').dataset.group);
  lab.classroom = on;
  emit('layout');
}

function drawPlots() {
  if (!model.dirty) return;
  model.dirty = false;
  lab.plotDraws += 1;
  for (const draw of panels.get(shownGroup()) || []) {
    // one panel that fails does not stop the others; the failure is the page's error
    try { draw(); } catch (e) { console.error(e); lab.errors.push(String((e && e.message) || e)); if (lab.errors.length > 100) lab.errors.shift(); }
  }
}

export function init() {
  for (const b of document.querySelectorAll('#plot-tabs button')) {
    b.onclick = () => { tabPicked = performance.now(); showGroup(b.dataset.group); };
  }
  $('classroom-toggle').onclick = () => setClassroom(!isClassroom());
  $('class-exit').onclick = () => setClassroom(false);
  document.addEventListener('keydown', (e) => {
    const typing = e.target && /^(INPUT|SELECT|TEXTAREA)$/.test(e.target.tagName);
    if (!typing && !e.ctrlKey && !e.metaKey && !e.altKey && (e.key === 'c' || e.key === 'C')) setClassroom(!isClassroom());
  });
  // the classroom bar's buttons press the panel's
  for (const b of document.querySelectorAll('#class-bar [data-click]')) b.onclick = () => $(b.dataset.click).click();
  $('fullscreen').onclick = () => {
    const el = $('view-wrap');
    if (document.fullscreenElement) document.exitFullscreen().catch(() => {});
    else if (el.requestFullscreen) el.requestFullscreen().catch((e) => $('file-status').textContent = String(e.message || e));
  };
  document.addEventListener('fullscreenchange', () => {
    $('fullscreen').textContent = document.fullscreenElement ? '✕ leave full screen' : '⤢ full screen';
    emit('layout');
  });
  window.addEventListener('resize', () => { model.dirty = true; });
  setInterval(() => { const t0 = performance.now(); drawPlots(); lab.ms.plot += performance.now() - t0; }, 250);
}
