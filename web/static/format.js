// Small DOM and number helpers shared by the page's modules.

export const $ = (id) => document.getElementById(id);

// Six significant digits (three for ± values): the browser test compares these strings with
// /result, to the precision printed.
export function fmt(value, digits = 6) {
  if (typeof value !== 'number' || !Number.isFinite(value)) return '—';
  if (value === 0) return '0';
  const magnitude = Math.abs(value);
  if (magnitude >= 1e-3 && magnitude < 1e6) return value.toPrecision(digits);
  return value.toExponential(digits - 1);
}

// A value with its standard deviation: the value to the digit of the ± value's second
// significant digit, e.g. fmtPm(-12.34567, 0.0321) = "-12.346 ± 0.032".
export function fmtPm(value, sd) {
  if (typeof value !== 'number' || !Number.isFinite(value)) return '—';
  if (typeof sd !== 'number' || !Number.isFinite(sd) || sd <= 0) return fmt(value, 4);
  const decimals = Math.max(0, Math.min(12, 1 - Math.floor(Math.log10(sd))));
  return `${value.toFixed(decimals)} ± ${sd.toFixed(decimals)}`;
}

// The JSON's unit spellings as the daemon's table has them (/status unit_table, magcal/units.hpp
// in its order): the symbol an operator reads, and how many make one gauss (0: not a field
// unit). Empty until the first status; the fit-units choice is built from it.
let units = new Map();
export function setUnitTable(rows) {
  if (!Array.isArray(rows)) return;
  units = new Map(rows.map((row) => [row.name, { symbol: row.symbol, perGauss: row.per_gauss }]));
}
export const unitName = (spelling) => (units.has(spelling) ? units.get(spelling).symbol : spelling || '');
export const unitSpellings = () => [...units.keys()];
// A field in µT as a number of `spelling`; null when it is not a field unit (or not known yet).
export function fromMicrotesla(valueUt, spelling) {
  const unit = units.get(spelling);
  const microtesla = units.get('uT');
  if (!unit || !(unit.perGauss > 0) || !microtesla) return null;
  return (valueUt / microtesla.perGauss) * unit.perGauss;
}

// The value alone to the precision its ± value carries (as fmtPm), and the ± value to two
// significant digits; for values shown in one place and their ± in another.
export function fmtTo(value, sd) {
  return fmtPm(value, sd).split(' ± ')[0];
}
export function fmtSd(sd) {
  if (typeof sd !== 'number' || !Number.isFinite(sd)) return '—';
  if (sd === 0) return '0';
  return sd >= 1e-3 && sd < 1e6 ? sd.toPrecision(2) : sd.toExponential(1);
}

// Two or three significant digits, for axis scales.
export function fmtShort(value) {
  const magnitude = Math.abs(value);
  if (magnitude >= 100) return value.toFixed(0);
  if (magnitude >= 1) return value.toPrecision(3);
  return value.toPrecision(2);
}

// "hh:mm:ss" of a Date, local time (what the operator's clock shows).
export function clockTime(date) {
  return date.toLocaleTimeString('en-GB', { hour12: false });
}

export function setText(id, text) {
  const el = $(id);
  if (el && el.textContent !== text) el.textContent = text;
}

export function escapeHtml(text) {
  return String(text).replace(/[&<>"']/g, (c) => `&#${c.charCodeAt(0)};`);
}

// First defined value among the dotted paths (tolerates small differences in the JSON).
export function pick(object, ...paths) {
  for (const path of paths) {
    let node = object;
    for (const key of path.split('.')) {
      node = node == null ? undefined : node[key];
    }
    if (node !== undefined && node !== null) return node;
  }
  return undefined;
}

// A submit or click handler that runs `action` and keeps the focus where it was: a button
// disabled while its request runs would otherwise drop the focus to the page body.
export function keepFocus(button, action) {
  return async (event) => {
    event.preventDefault();
    await action();
    if (document.activeElement === document.body && !button.disabled) button.focus();
  };
}

export function sleep(ms) {
  return new Promise((resolve) => setTimeout(resolve, ms));
}
