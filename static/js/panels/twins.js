// panels/twins.js — twin faults, "Shake it — or leave it?": the panel (start them with the
// perturbation panel's ω, A and form, the number of null twins and the horizon; cancel; their
// progress; the answer in words, or the server's error) and the "Twin faults" tab (x and μ_eff
// of every copy against the time since the fork — shaken, left alone and the null twins
// apart, in one legend — each copy's failure dashed in its colour; the server's answer, the
// advance, the null spread and each copy's failure). Twins forked from an earlier run's state
// are neither drawn nor answered for this run. Imports model.js, wire.js, plots.js,
// format.js, layout.js, dom.js and controls.js.
import { model, on, takeTwins, thisRunsTwins } from '../model.js';
import { api, fetchTwinsSoon } from '../wire.js';
import { LivePlot } from '../plots.js';
import { fixed, num, signed } from '../format.js';
import { registerPanel, showGroup, shownGroup } from '../layout.js';
import { $ } from '../dom.js';
import { panelPerturbation } from '../controls.js';

const PI = Math.PI;
const T_AXIS = { label: 'time since the fork [time units]', name: 'τ', fmt: (v) => fixed(v, 1) };
const NULL_COLOURS = ['#8a949e', '#6c7884', '#a7b3bf', '#59636e'];
const FAILURE_KEY = 'failure starts (dashed)';
let xPlot, muPlot, namesShown = null, cache = { key: null };

// How each copy is drawn: the shaken one and the one left alone bold, the null twins grey.
function look(name, k) {
  if (name === 'shaken') return { color: '#e76f51', width: 2 };
  if (name === 'left alone') return { color: '#264653', width: 2 };
  return { color: NULL_COLOURS[(k - 2 + NULL_COLOURS.length) % NULL_COLOURS.length], width: 1, dash: [4, 3] };
}

function spec(names, which) {
  const isX = which === 'x';
  return {
    x: T_AXIS,
    // x over μ_eff on one time axis: their y axes as wide
    y: isX ? { label: 'x − x at the fork [d]', fmt: (v) => num(v, 4), minSize: 4.5 } : { label: 'μ_eff [–]', fmt: (v) => fixed(v, 4), minSize: 4.5 },
    group: 'twins',
    legend: isX,
    series: [
      ...names.map((n, k) => ({ label: n, ...look(n, k), unit: isX ? 'd' : '', fmt: isX ? (v) => num(v, 4) : (v) => fixed(v, 4) })),
      ...(isX ? [{ label: FAILURE_KEY, color: '#59636e', key: true, dash: [4, 3] }] : []),
    ],
    onToggle: isX ? followLegend : undefined,
    over: (p, m) => {
      if (m.empty) { if (isX) p.banner(m.empty); return; }
      if (!xPlot.u || xPlot.u.series.find((s) => s.label === FAILURE_KEY)?.show !== false) {
        // nulls first, then left alone and shaken over them, labelled on x
        const order = m.failures.map((f, k) => ({ ...f, k })).sort((a, b) => b.k - a.k);
        for (const f of order) {
          if (f.at == null) continue;
          const lk = look(f.name, f.k);
          const row = f.k === 0 ? 0 : 1;
          p.vline(f.at, lk.color, { dash: [4, 3], width: f.k < 2 ? 1.5 : 1, label: isX && f.k < 2 ? `${f.name} fails` : null, row });
        }
      }
    },
  };
}

// μ_eff follows the legend of x (it has none of its own).
function followLegend() {
  if (!xPlot.u || !muPlot.u) return;
  xPlot.u.series.forEach((s, k) => {
    if (k > 0 && muPlot.u.series[k] && muPlot.u.series[k].show !== s.show) muPlot.u.setSeries(k, { show: s.show });
  });
  muPlot.u.redraw();
}

// The copies' signals on one time grid since the fork (a copy stops at its failure: null after)
function columns(st) {
  const key = `${st.id}:${st.series.map((s) => s.t.length).join(',')}`;
  if (cache.key === key) return cache;
  const t0 = st.started_at;
  const grid = new Map();
  for (const s of st.series) for (const t of s.t) grid.set(Math.round((t - t0) * 1e6), t - t0);
  const keys = [...grid.keys()].sort((a, b) => a - b);
  const at = new Map(keys.map((k, i) => [k, i]));
  const xs = keys.map((k) => grid.get(k));
  const x0 = st.series.find((s) => s.x.length)?.x[0] ?? 0;
  const xCols = st.series.map(() => new Array(xs.length).fill(null));
  const muCols = st.series.map(() => new Array(xs.length).fill(null));
  st.series.forEach((s, c) => s.t.forEach((t, i) => {
    const j = at.get(Math.round((t - t0) * 1e6));
    xCols[c][j] = s.x[i] - x0; muCols[c][j] = s.mu[i];
  }));
  cache = { key, xs, xCols, muCols };
  return cache;
}

function draw() {
  const st = thisRunsTwins();
  const names = st ? st.series.map((s) => s.name) : ['shaken', 'left alone'];
  if (namesShown !== names.join()) {
    namesShown = names.join();
    xPlot.respec(spec(names, 'x'));
    muPlot.respec(spec(names, 'mu'));
  }
  const blank = names.map(() => [null, null]);
  if (!st || !st.series.some((s) => s.t.length > 1)) {
    const empty = st && st.running ? 'the copies are being followed: their signals come every 2 s' : 'start them in the “Shake it — or leave it?” panel on the right';
    xPlot.set([[0, 1], ...blank], { marks: { empty } });
    muPlot.set([[0, 1], ...blank], { marks: { empty } });
    $('twins-key').textContent = st && st.running ? 'following…' : 'none of this run yet';
    showResult(st);
    return;
  }
  const c = columns(st);
  const failures = st.series.map((s) => ({ name: s.name, at: s.failed_at == null ? null : s.failed_at - st.started_at }));
  const window = [0, Math.max(c.xs[c.xs.length - 1], 1)];
  xPlot.set([c.xs, ...c.xCols], { window, marks: { failures } });
  muPlot.set([c.xs, ...c.muCols], { window, marks: { failures } });
  $('twins-key').textContent = `forked at t = ${fixed(st.started_at, 1)}` + (st.running ? `, followed ${fixed(st.followed, 0)} of ${num(st.horizon, 4)}` : '');
  showResult(st);
}

// A copy's failure: its time since the fork, or the censoring.
function failureText(o) {
  const f = o.failure;
  if (!f) return `none by ${fixed(o.ran, 0)} (censored)`;
  return fixed(f.after_branch, 1);
}

// the page's time when the twins were asked for: the lab forks its own latest state
let pressedAt = null;

// The answer: the server's words, the advance, the null spread, each copy's failure.
function showResult(st) {
  const el = $('twins-result');
  const r = st && st.result;
  // the copies are of the lab's state when the request came, a little after what the page showed
  const seen = st && pressedAt && pressedAt.id === st.id && Math.abs(st.started_at - pressedAt.t) >= 0.05 ? ` (the page showed ${fixed(pressedAt.t, 1)})` : '';
  const what = st ? `<p class="small">forked at t = ${fixed(st.started_at, 1)}${seen}; shaken at ω = ${fixed(st.omega / PI, 3)}π, A = ${fixed(100 * st.request.amplitude, 1)} % ${st.request.form} (${st.request.shape}); ` +
    `${st.request.null_twins} null twin${st.request.null_twins === 1 ? '' : 's'}; horizon ${num(st.horizon, 4)}</p>` : '';
  if (!r) {
    el.innerHTML = st && st.running
      ? `${what}<p class="small">the answer comes when every copy has failed or reached the horizon</p>`
      : (st && st.ended ? `${what}<p>${st.ended}</p>` : '<p class="small">Does shaking the fault bring its next failure sooner? One copy is shaken, one left alone; the null twins, nudged by 10⁻⁹, show how far chance alone moves the failure.</p>');
    return;
  }
  const copies = [r.shaken, r.left_alone, ...r.nulls];
  const names = st.series.map((s) => s.name);
  const rows = copies.map((o, k) => {
    const f = o.failure, lk = look(names[k] || '', k);
    return `<tr><td style="color:${lk.color}">${names[k] || ''}</td><td>${failureText(o)}</td><td>${f ? fixed(f.mu_start, 4) : '—'}</td><td>${f ? num(f.dx, 3) : '—'}</td><td>${f ? f.micro_before : '—'}</td></tr>`;
  }).join('');
  el.innerHTML = `<p><b>${r.text}</b></p>` +
    '<p>' + (r.advance == null ? 'advance: not measured (a copy did not fail within the horizon)' : `advance (left alone − shaken): <b>${signed(r.advance, 1)}</b> time units`) +
    (r.null_spread == null ? '' : ` · null spread ±${fixed(r.null_spread, 1)} (${r.nulls.length} null twin${r.nulls.length === 1 ? '' : 's'})`) +
    (r.advance == null ? '' : ` · ${r.beyond_null ? '<b>beyond chance</b>' : 'within chance'}`) + '</p>' +
    '<table><thead><tr><th>copy</th><th title="its failure\'s start, in time units since the fork">fails at τ</th><th title="μ_eff at its onset">μ<sub>start</sub></th><th title="the top plate\'s jump [d]">Δx</th><th title="micro-slips before it">micro</th></tr></thead>' +
    `<tbody>${rows}</tbody></table>` + what;
}

function showDrive() {
  const p = panelPerturbation();
  $('twins-drive').textContent = `shaken at ω = ${fixed(p.omega / PI, 2)}π, A = ${fixed(100 * p.amplitude, 1)} % ${p.form} (the perturbation panel's)`;
}

function showStatus() {
  const t = model.twins, mine = thisRunsTwins();
  $('twins-cancel').disabled = !(t && t.running);
  $('twins-start').disabled = !!(t && t.running);
  const el = $('twins-status');
  if (!t) { el.textContent = 'no twin faults yet'; return; }
  const copies = t.series.length;
  if (t.running) {
    const failed = t.series.filter((s) => s.failed_at != null).map((s) => `${s.name} failed after ${fixed(s.failed_at - t.started_at, 1)}`);
    el.textContent = `twin faults ${t.id}${mine ? '' : ' (forked from an earlier run: not drawn)'}: following ${copies} copies… ` +
      `${fixed(t.followed, 0)} / ${num(t.horizon, 4)} time units` + (failed.length ? `; ${failed.join(', ')}` : '');
    return;
  }
  if (!mine) { el.textContent = 'no twin faults of this run yet (the last ones were of an earlier run)'; return; }
  if (t.result) {
    el.innerHTML = `twin faults ${t.id} (forked at t = ${fixed(t.started_at, 1)}, ω = ${fixed(t.omega / PI, 2)}π): <b>${t.result.text}</b>`;
  } else {
    el.textContent = `twin faults ${t.id}: ${t.ended || 'ended'}`;
  }
}

export function init() {
  xPlot = new LivePlot($('plot-twins-x'), spec(['shaken', 'left alone'], 'x'));
  muPlot = new LivePlot($('plot-twins-mu'), spec(['shaken', 'left alone'], 'mu'));
  namesShown = 'shaken,left alone';
  $('twins-start').onclick = async () => {
    const p = panelPerturbation();
    const req = { omega: p.omega, amplitude: p.amplitude, form: p.form, null_twins: Number($('twins-nulls').value), horizon: Number($('twins-horizon').value) };
    const shown = model.lastFrame ? model.lastFrame.header.t : null;
    try {
      takeTwins(await api('POST', 'twins', req));
      if (model.twins && shown != null) pressedAt = { id: model.twins.id, t: shown };
      showStatus();
      model.dirty = true;
      showGroup('twins', true);
    } catch (e) { $('twins-status').textContent = e.message; }
  };
  $('twins-cancel').onclick = async () => {
    try { takeTwins(await api('DELETE', 'twins')); showStatus(); } catch (e) { $('twins-status').textContent = e.message; }
  };
  on('twins', () => {
    showStatus();
    // the running copies' signals, while their tab is shown
    const t = thisRunsTwins();
    if (t && t.running && shownGroup() === 'twins') fetchTwinsSoon();
  });
  on('run', () => { cache = { key: null }; showStatus(); });
  on('sliders', showDrive);
  showDrive();
  registerPanel('twins', draw);
}
