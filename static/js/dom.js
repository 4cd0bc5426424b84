// dom.js — the page's small DOM helpers: an element by id, an error shown in the Files
// panel's status line. Imports nothing.

export const $ = (id) => document.getElementById(id);

export function showError(e) {
  const el = $('file-status');
  if (el) el.textContent = String((e && e.message) || e);
}
