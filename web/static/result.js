// The fit result, bound to the session it was fitted on. A result is fetched by its session
// (/sessions/{id}/result), so it can never be mistaken for another session's; it is applied to
// the plotted samples only when they are that session's, and labelled:
//   current      the session's final result (fitted after it stopped, on all its samples)
//   preliminary  fitted while collecting, or on fewer samples than the session now holds
//   other        from an earlier session: shown for reference, never applied to these samples
import { acceptanceBadge, acceptanceChecks } from './acceptance.js';
import { api, errorText, showError } from './api.js';
import { $, escapeHtml, fmt, fmtSd, fmtTo, pick, setText, unitName } from './format.js';
import { liveFit } from './live.js';
import { setCalibration } from './plots.js';

let shown = null;  // {result, sessionId, seq, fittedAt} on the page
let loadingSeq = null;

export const shownResult = () => shown;

// The result shown when it is the session's own final one (bound 'current'), else null.
export const finalResult = () => (shown && $('result-card').dataset.binding === 'current' ? shown : null);

// On every status: fetch a new result when the daemon has one, then (re)bind it.
export function onStatus(status) {
  const latest = status.latest_result;
  if (latest && (!shown || shown.seq !== latest.result_seq) && loadingSeq !== latest.result_seq) {
    loadResult(latest, status);
  }
  bind(status);
}

async function loadResult(latest, status) {
  loadingSeq = latest.result_seq;
  try {
    const response = await api(`/sessions/${encodeURIComponent(latest.session_id)}/result`);
    if (response.status === 404) return;
    if (!response.ok) {
      showError(`result: ${await errorText(response)}`, 'RESULT', status.state);
      return;
    }
    const result = await response.json();
    shown = { result, sessionId: latest.session_id, seq: latest.result_seq, fittedAt: latest.fitted_at };
    renderResult(shown);
    bind(status);
  } catch (error) {
    showError(`result: ${error.message}`, 'NETWORK', status.state);
  } finally {
    loadingSeq = null;
  }
}

let calibrationKey = '';  // which calibration the plots use now

// How the shown result relates to the status's session, and which calibration the plots apply:
// the session's own final result; else its live fit when newer than its preliminary result;
// else that preliminary result; else none (another session's result is never applied).
function bind(status) {
  const card = $('result-card');
  const session = status.session;
  const live = liveFit();
  let next = 'none';
  let fittedOn = null;
  if (shown) {
    fittedOn = pick(shown.result, 'samples.total');
    if (!session || session.id !== shown.sessionId) next = 'other';
    else if (session.state === 'collecting' || (typeof fittedOn === 'number' && fittedOn < session.samples)) next = 'preliminary';
    else next = 'current';
    // With a prior, K is that session's: say so wherever the fit is described.
    const priorId = pick(shown.result, 'prior.session_id');
    const kept = priorId ? ` with the prior of session ${priorId}: its K kept, only b and the field scale fitted` : '';
    const note = {
      current: `Fitted on all ${fittedOn} samples of this session${kept}.`,
      preliminary: `Preliminary: fitted on ${fittedOn} of ${session ? session.samples : '?'} samples` +
                       `${session && session.state === 'collecting' ? ' while collecting' : ''}${kept}; fit again when done.`,
      other: `From session ${shown.sessionId}, not the session shown (${session ? session.id : 'none'}): ` +
                 'not applied to its samples. Fit to calibrate this session.',
    }[next];
    setText('result-binding', note);
  }
  card.dataset.binding = next;

  let choice = { key: 'none', parts: null, why: 'no fit yet' };
  const useLive = live && !live.refusal && next !== 'current' && (next !== 'preliminary' || live.samples > fittedOn);
  if (next === 'current' || (next === 'preliminary' && !useLive)) {
    choice = { key: `result ${shown.sessionId} ${shown.seq}`, parts: resultParts(shown.result) };
  } else if (useLive) {
    choice = { key: `live ${live.session_id} ${live.samples}`, parts: resultParts(live) };
  } else if (next === 'other') {
    choice = { key: 'none', parts: null, why: `the result is from session ${shown.sessionId}` };
  }
  if (choice.key === calibrationKey && choice.key !== 'none') return;
  calibrationKey = choice.key;
  $('figure-card').dataset.calibration = choice.key;
  setCalibration(choice.parts, choice.why);
}

// The result JSON's fields (report/README.md): calibration.{K, b, K_stddev, b_stddev},
// verification and uncalibrated sphere fits, noise, coverage, samples, quality.
function resultParts(result) {
  return {
    K: pick(result, 'calibration.K', 'K'),
    b: pick(result, 'calibration.b', 'b'),
    K_stddev: pick(result, 'calibration.K_stddev', 'K_stddev'),
    b_stddev: pick(result, 'calibration.b_stddev', 'b_stddev'),
    target: pick(result, 'calibration.target_field', 'target_field') ?? 1,
    units: pick(result, 'units') || '',
  };
}

function renderResult({ result, sessionId, fittedAt }) {
  const parts = resultParts(result);
  const verdict = pick(result, 'quality.verdict', 'verdict') || 'unknown';
  const badge = $('verdict');
  badge.textContent = verdict;
  badge.dataset.verdict = verdict;
  // Beside the verdict: a good fit can still fail the station's limits.
  const acceptance = pick(result, 'acceptance');
  $('result-acceptance').innerHTML = acceptanceBadge(acceptance, '');
  $('result-acceptance-checks').innerHTML = acceptanceChecks(acceptance);
  $('result').hidden = false;
  $('result-card').dataset.session = sessionId;
  const unit = unitName(pick(result, 'units'));

  const model = pick(result, 'calibration.model', 'model');
  const form = pick(result, 'calibration.form', 'form');
  const prior = pick(result, 'prior.session_id');
  setText('result-meta', [model && `model ${model}`, form && `form ${form}`, `session ${sessionId}`,
                          prior && `K kept from the prior, session ${prior}`,
                          fittedAt && `fitted ${fittedAt}`].filter(Boolean).join(' · '));

  const issues = pick(result, 'quality.issues', 'issues') || [];
  $('issues').innerHTML = '';
  for (const issue of issues) {
    const li = document.createElement('li');
    li.dataset.code = issue.code;
    li.append(`${issue.message} `);
    const code = document.createElement('code');
    code.textContent = issue.code;
    li.append(code);
    $('issues').append(li);
  }

  const K = parts.K || [];
  const Ksd = parts.K_stddev || [];
  let rows = '';
  for (let i = 0; i < 3; i++) {
    rows += '<tr>';
    for (let j = 0; j < 3; j++) {
      // Digits that the ± value supports, no more.
      const sd = Ksd[i] && Ksd[i][j];
      rows += `<td><span id="K-${i}-${j}">${fmtTo(K[i] && K[i][j], sd)}</span>` +
              `<span class="sd">± <span id="K_stddev-${i}-${j}">${fmtSd(sd)}</span></span></td>`;
    }
    rows += '</tr>';
  }
  $('K').innerHTML = rows;
  const b = parts.b || [];
  const bsd = parts.b_stddev || [];
  const u = escapeHtml(unit);
  rows = '';
  for (let i = 0; i < 3; i++) {
    rows += `<tr><td>${'xyz'[i]}</td><td><span id="b-${i}">${fmtTo(b[i], bsd[i])}</span> ${u}` +
            `<span class="sd">± <span id="b_stddev-${i}">${fmtSd(bsd[i])}</span> ${u}</span></td></tr>`;
  }
  $('b').innerHTML = rows;

  renderSphere('verification', pick(result, 'verification') || {}, '');
  renderSphere('uncalibrated', pick(result, 'uncalibrated') || {}, unit);

  const facts = [
    ['units', 'result-units', unit || undefined, ''],
    ['noise σ', 'noise-sigma', pick(result, 'noise.sigma', 'noise.noise_sigma', 'noise_sigma'), unit],
    ['field radius', 'field-radius', pick(result, 'calibration.field_radius', 'field_radius'), unit],
    ['target field', 'target-field', parts.target, ''],
    ['coverage', 'result-coverage', pick(result, 'coverage.fraction'), ''],
    ['regions hit', 'result-regions-hit', pick(result, 'coverage.regions_hit'), ''],
    ['samples', 'samples-total', pick(result, 'samples.total', 'samples_total'), ''],
    ['used', 'samples-used', pick(result, 'samples.used', 'samples_used'), ''],
    ['outliers', 'samples-outliers', pick(result, 'samples.outliers', 'outliers'), ''],
  ];
  $('data-facts').innerHTML = facts
      .filter(([, , value]) => value !== undefined)
      .map(([name, id, value, suffix]) =>
        `<dt>${name}</dt><dd><span id="${id}">${typeof value === 'string' ? escapeHtml(value) : Number.isInteger(value) ? value : fmt(value)}</span>` +
        `${suffix ? ` ${escapeHtml(suffix)}` : ''}</dd>`)
      .join('');
  calibrationKey = '';  // re-applied by bind()
}

// A sphere fit; the verification sphere is in units of the target field (1 = on target).
function renderSphere(prefix, sphere, unit) {
  const center = sphere.center || [];
  const u = unit ? ` ${escapeHtml(unit)}` : '';
  $(prefix).innerHTML =
      `<dt>center</dt><dd>(<span id="${prefix}-center-0">${fmt(center[0])}</span>, ` +
      `<span id="${prefix}-center-1">${fmt(center[1])}</span>, ` +
      `<span id="${prefix}-center-2">${fmt(center[2])}</span>)${u}</dd>` +
      `<dt>radius</dt><dd><span id="${prefix}-radius">${fmt(sphere.radius)}</span>${u}</dd>` +
      `<dt>radius std</dt><dd><span id="${prefix}-radius_std">${fmt(sphere.radius_std)}</span>${u}</dd>`;
}
