// Acceptance against the station's limits (a result's or a verification's "acceptance":
// {pass, checks: [{name, value, limit, pass, reason?}]}), one rendering for the result panel,
// the history and the verification: a good verdict can still fail the limits, so the badge is
// shown beside the verdict, and a failing check beside its limit.
import { escapeHtml } from './format.js';

// 'pass', 'fail', or '' when no limits judged it.
export const acceptanceState = (acceptance) =>
  acceptance && typeof acceptance.pass === 'boolean' ? (acceptance.pass ? 'pass' : 'fail') : '';

// The badge: "acceptance: pass", "acceptance: FAIL", or `none` when not judged.
// An empty `none` gives no badge at all.
export function acceptanceBadge(acceptance, none = 'no acceptance limits set') {
  const state = acceptanceState(acceptance);
  if (!state && !none) return '';
  const text = { pass: 'acceptance: pass', fail: 'acceptance: FAIL', '': none }[state];
  const verdict = { pass: 'good', fail: 'poor', '': 'none' }[state];
  return `<span class="verdict acceptance" data-acceptance="${state || 'none'}" data-verdict="${verdict}">` +
         `${escapeHtml(text)}</span>`;
}

// A value or limit: a number to 4 significant digits (0.007257, 1e-9), else its JSON.
const checkValue = (v) => (typeof v === 'number' ? String(Number(v.toPrecision(4))) : JSON.stringify(v));

// One check: "coverage_min: 0.95 (limit 0.99) ✗", with the reason when the value is missing.
function checkText(check) {
  return `${check.name}: ${checkValue(check.value)} (limit ${checkValue(check.limit)}) ` +
         `${check.pass ? '✓' : '✗'}${check.reason ? ` — ${check.reason}` : ''}`;
}

// The checks as a list; `failingOnly` for where room is short (the history).
export function acceptanceChecks(acceptance, failingOnly = false) {
  if (!acceptance || !Array.isArray(acceptance.checks)) return '';
  const checks = acceptance.checks.filter((check) => !failingOnly || !check.pass);
  if (checks.length === 0) return '';
  return '<ul class="issues acceptance-checks">' +
         checks.map((check) => `<li data-name="${escapeHtml(check.name)}" data-pass="${check.pass}">` +
                               `${escapeHtml(checkText(check))}</li>`).join('') +
         '</ul>';
}
