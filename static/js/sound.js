// sound.js — "Hear it": the seismogram as sound (the last 50 time units, refreshed every
// second, played 220.5 times faster than simulated time) and "hear the ring" (the latest
// knock's ring, at the same compression, repeated as knocks for a few seconds). No audio
// graph is made until one is asked for. Imports model.js and dom.js.
import { model, shownKnock } from './model.js';
import { $ } from './dom.js';

export const audio = { ctx: null, gain: null, source: null, loops: 0, rings: 0 };

// The last 50 time units of the seismogram, its mean removed, as a loop of sound: 100 samples
// a time unit played at 22 050 a second (220.5 time units a second; ω = π, 0.5 cycles a time
// unit, sounds at 110 Hz). 1 % of the mean force is full scale. Refreshed every second with
// a short fade, so the sound follows the run.
const SOUND_RATE = 22050;
function refreshSound() {
  const s = model.seis;
  if (!audio.ctx || s.f.length < 100) return;
  const n = s.f.length;
  const mean = s.f.reduce((a, b) => a + b, 0) / n;
  const buf = audio.ctx.createBuffer(1, n, SOUND_RATE);
  const ch = buf.getChannelData(0);
  const fade = Math.min(200, n >> 2);
  for (let i = 0; i < n; i++) {
    let v = (s.f[i] / mean - 1) / 0.01;
    v = Math.max(-1, Math.min(1, v));
    const edge = Math.min(1, i / fade, (n - 1 - i) / fade);
    ch[i] = v * edge;
  }
  const src = audio.ctx.createBufferSource();
  src.buffer = buf; src.loop = true; src.connect(audio.gain);
  src.start();
  if (audio.source) { try { audio.source.stop(audio.ctx.currentTime + 0.02); } catch { /* stopped */ } }
  audio.source = src;
  audio.loops += 1;
}
function ensureAudio() {
  if (!audio.ctx) {
    audio.ctx = new AudioContext();
    audio.gain = audio.ctx.createGain();
    audio.gain.connect(audio.ctx.destination);
  }
}

// The knock's ring at the seismogram's time compression (220.5 time units a second: its
// samples every ring_every played at 220.5 / ring_every a second), its largest swing full
// scale. A ring of 30 time units lasts 0.14 s so: it is played as a knock every
// RING_EVERY_S seconds, RING_REPEATS times (about 3 s), each a copy of the ring as recorded.
export const RING_REPEATS = 8;
export const RING_EVERY_S = 0.4;
async function hearRing() {
  const r = shownKnock();
  if (!r || !r.ring.length) return;
  ensureAudio();
  audio.gain.gain.value = Number($('sound-volume').value);
  await audio.ctx.resume();
  const rate = Math.min(384000, Math.max(3000, Math.round(SOUND_RATE * 0.01 / r.ring_every)));
  const n = r.ring.length;
  const every = Math.max(Math.round(RING_EVERY_S * rate), n + Math.round(0.05 * rate));
  const top = Math.max(1e-30, ...r.ring.map(Math.abs));
  const buf = audio.ctx.createBuffer(1, every * (RING_REPEATS - 1) + n, rate);
  const ch = buf.getChannelData(0);
  const fade = Math.min(200, n >> 2);
  for (let k = 0; k < RING_REPEATS; k++) {
    for (let i = 0; i < n; i++) ch[k * every + i] = (r.ring[i] / top) * Math.min(1, (n - 1 - i) / fade);
  }
  const src = audio.ctx.createBufferSource();
  src.buffer = buf; src.connect(audio.gain); src.start();
  audio.rings += 1;
  // a ring played with the live sound off leaves the context running until it ends
  src.onended = () => { if (!$('sound-on').checked && audio.ctx) audio.ctx.suspend(); };
}

let soundTimer = null;
export function init() {
  $('knock-hear').onclick = hearRing;
  $('sound-on').onchange = async (e) => {
    if (e.target.checked) {
      ensureAudio();
      audio.gain.gain.value = Number($('sound-volume').value);
      await audio.ctx.resume();
      refreshSound();
      soundTimer = setInterval(refreshSound, 1000);
    } else {
      clearInterval(soundTimer); soundTimer = null;
      if (audio.source) { try { audio.source.stop(); } catch { /* stopped */ } audio.source = null; }
      if (audio.ctx) await audio.ctx.suspend();
    }
  };
  $('sound-volume').oninput = (e) => { if (audio.gain) audio.gain.gain.value = Number(e.target.value); };
}
