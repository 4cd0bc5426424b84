// format.js — how the page writes numbers: fixed decimals that never show a negative zero
// ("0.0000", not "-0.0000"), a true minus sign (−), magnitudes too small or too large for
// their decimals as a × 10ⁿ, signed changes, axis tick labels. Imports nothing.

export const MINUS = '\u2212';
const SUP = { '0': '⁰', '1': '¹', '2': '²', '3': '³', '4': '⁴', '5': '⁵', '6': '⁶', '7': '⁷', '8': '⁸', '9': '⁹', '-': '⁻', '+': '' };

// A figure the server could not compute (null, NaN) is shown as a dash, never as 0.
const missing = (v) => v == null || !Number.isFinite(v);

// `d` decimals; a value that rounds to zero is written without a sign.
export function fixed(v, d = 2) {
  if (missing(v)) return '—';
  const s = Math.abs(v).toFixed(d);
  if (Number(s) === 0) return s;
  return (v < 0 ? MINUS : '') + s;
}

// As `fixed`, with a + on positive values (a change, a drop).
export function signed(v, d = 2) {
  const s = fixed(v, d);
  if (s === '—' || s.startsWith(MINUS) || Number(s) === 0) return s;
  return '+' + s;
}

// a × 10ⁿ with `digits` decimals in a.
export function sci(v, digits = 1) {
  if (missing(v)) return '—';
  if (v === 0) return '0';
  const [m, e] = v.toExponential(digits).split('e');
  const mant = fixed(Number(m), digits);
  const exp = [...String(Number(e))].map((c) => SUP[c] ?? c).join('');
  return `${mant} × 10${exp}`;
}

// `sig` significant digits, plain between 10⁻³ and 10⁵, else a × 10ⁿ.
export function num(v, sig = 3) {
  if (missing(v)) return '—';
  const a = Math.abs(v);
  if (a === 0) return '0';
  if (a < 1e-3 || a >= 1e5) return sci(v, Math.max(0, sig - 1));
  const d = Math.max(0, sig - 1 - Math.floor(Math.log10(a)));
  return fixed(v, Math.min(d, 6));
}

// As `num`, with a + on positive values.
export function signedNum(v, sig = 3) {
  const s = num(v, sig);
  if (s === '—' || s.startsWith(MINUS) || s === '0') return s;
  return '+' + s;
}

// A tick label for value `v` on an axis whose ticks are `incr` apart: as many decimals as
// the step needs, 0 as "0", very small or large steps as a × 10ⁿ.
export function tick(v, incr) {
  if (missing(v)) return '';
  const step = Math.abs(incr) || Math.abs(v) || 1;
  if (Math.abs(v) < step * 1e-6) return '0';
  if (step < 1e-4 || Math.abs(v) >= 1e6) return sci(v, Math.max(0, Math.min(3, Math.round(Math.log10(Math.abs(v) / step)))));
  let d = 0;
  while (d < 6 && Math.abs(step * 10 ** d - Math.round(step * 10 ** d)) > 1e-6 * step * 10 ** d) d += 1;
  return fixed(v, d);
}

// ω in units of π, e.g. "1.107π".
export const pi = (omega, d = 3) => `${fixed(omega / Math.PI, d)}π`;
