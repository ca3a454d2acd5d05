// The live fit while collecting (the daemon fits a snapshot every ~2 s; /status "live_fit"):
// b, the field, σ, every quality figure beside its limit, and "ready to stop" once all pass.
// After a stop it is labelled the stopped session's last live fit, with what to do next; once
// the session is fitted it shows that fit's figures instead, labelled so (a final fit counts its
// own inliers, so its coverage differs from the live fit's, and the result, the map and the
// coverage card show the fit's), and what its verdict says. While the device is gone it says so
// first.
// Shown only for the session on screen; its K, b calibrate the plotted cloud until a fit of
// this session's own replaces it (result.js decides which calibration the plots use).
import { $, escapeHtml, fmt, fmtPm, fromMicrotesla, setText, unitName } from './format.js';
import { afterFit, afterRefusal } from './guide.js';
import { stopReasonWords } from './stop_reasons.js';

let live = null;  // the status's live_fit when it belongs to the session shown
let coverage = null;  // the session's (/status session.coverage)
// The station's coverage_min (/status acceptance_limits), or null: the verdict's checks can all
// pass below it, so "ready to stop" waits for it too, and a fit below it fails acceptance.
let coverageMin = null;

// The live fit of `session` (its id), or null.
export const liveFit = () => live;

// Names of the checks as an operator reads them, with how the value is shown.
const CHECKS = {
  LOW_COVERAGE: ['coverage', (v) => `${(100 * v).toFixed(0)} %`],
  NEAR_PLANAR: ['thickness / width', (v) => v.toFixed(2)],
  HIGH_RESIDUAL: ['scatter / field', (v) => v.toFixed(3)],
  WEAK_DETERMINATION: ['uncertainty', (v) => `${(100 * v).toFixed(1)} %`],
  MANY_OUTLIERS: ['outliers', (v) => `${(100 * v).toFixed(1)} %`],
  ILL_CONDITIONED: ['axis ratio', (v) => v.toFixed(2)],
  FIELD_OUT_OF_RANGE: [(units) => `field vs Earth${earthRange(units)}`, (v) => `${v.toFixed(2)}×`],
};

// Earth's field as the fit holds it (/status earth_field_ut, in µT), in the live fit's unit.
let earthUt = null;
function earthRange(units) {
  if (!earthUt) return '';
  const [low, high] = [earthUt.min, earthUt.max].map((ut) => fromMicrotesla(ut, units));
  const short = (v) => String(Number(v.toPrecision(2)));  // 0.22, 22, 220: no exponent
  return low === null ? '' : ` (${short(low)}–${short(high)} ${unitName(units)})`;
}

// A check's name as an operator reads it; some name a figure in the fit's unit.
function checkName(code) {
  const name = (CHECKS[code] || [code])[0];
  return typeof name === 'function' ? name(live.units) : name;
}

// situation: {gone, fitted, coverage}: why the device is gone and what to do, or null,
// the stopped session's own result or null, both of which change what the panel says to do, and
// the session's coverage (/status session.coverage), whose missed regions it counts.
export function onStatus(status, situation = {}) {
  earthUt = status.earth_field_ut || null;
  const limits = status.acceptance_limits || {};
  coverageMin = typeof limits.coverage_min === 'number' ? limits.coverage_min : null;
  const session = status.session;
  const fit = status.live_fit;
  live = fit && session && fit.session_id === session.id ? fit : null;
  const card = $('live-card');
  const collecting = status.state === 'collecting';
  const gone = situation.gone || null;
  const fitted = situation.fitted || null;
  // A refused fit of this session: Fit again asks for the same refusal.
  const refusal = status.fit_refusal && session && status.fit_refusal.session_id === session.id && !fitted
    ? status.fit_refusal : null;
  coverage = situation.coverage || null;
  // After a stop the live fit is the session's last one: nothing is "ready to stop" any more.
  const stopped = Boolean(live) && !collecting;
  card.dataset.state = fitted ? 'fitted' : !live ? 'none' : stopped ? 'stopped' : readyToStop() ? 'ready' : 'not-ready';
  card.dataset.device = gone ? 'gone' : '';
  const key = `${live ? `${live.session_id} ${live.samples}` : 'none'} ${collecting} ${gone} ${fitted ? fitted.seq : ''} ${refusal ? refusal.code : ''} ${coverage ? coverage.regions_hit : ''} ${coverageMin}`;
  if (card.dataset.key === key) return;
  card.dataset.key = key;
  setText('live-title', fitted ? 'Fit of the stopped session' : stopped ? 'Last live fit of the stopped session' : 'Live fit');
  render(collecting, { stopReason: stopped || fitted ? session.stop_reason : null, gone, fitted, refusal });
}

// Whether the live fit reaches the station's coverage_min (true when it sets none).
const coverageMet = () => coverageMin === null || (live.coverage && live.coverage.fraction >= coverageMin);
// Ready to stop: the verdict's checks pass (the daemon's ready_to_stop) and so does coverage_min.
const readyToStop = () => Boolean(live) && !live.refusal && live.ready_to_stop && coverageMet();
const percent = (v) => `${(100 * v).toFixed(Number.isInteger(100 * v) ? 0 : 1)} %`;
// "coverage 88 % below the station's 99.5 %" when the live fit is short of coverage_min, else ''.
const coverageShort = () => (coverageMet() ? ''
  : `coverage ${percent(live.coverage.fraction)} below the station's ${percent(coverageMin)}`);

// What to do once the session stopped (stopReason: the session's, may be null; fitted: its own
// result, whose verdict then says what to do).
function afterStop(stopReason, fitted, refusal) {
  const why = stopReason ? `: ${stopReasonWords(stopReason)}` : '';
  if (refusal) return `Session stopped${why}, and ${afterRefusal(refusal)} This was its last live fit.`;
  if (fitted) {
    const { what, next } = afterFit(fitted.result, coverage || undefined);
    return `Session stopped${why}, then fitted: ${what}. ${next}`;
  }
  return `Session stopped${why}. This was its last live fit: Fit to calibrate it, or Start a new session.`;
}

function render(collecting, { stopReason, gone, fitted, refusal }) {
  const ready = $('live-ready');
  if (fitted) {
    // The live fit's figures and checks are left out: the verdict and acceptance said here are
    // the fit's, and the result has no per-check values.
    const r = fitted.result;
    ready.textContent = afterStop(stopReason, fitted, null);
    renderFacts(r, `${r.samples.total} samples (${escapeHtml(r.calibration.model)}, the session's fit)`);
    $('live-checks').innerHTML = '';
    return;
  }
  const stopped = !collecting && live;
  // While collecting with the device gone no turn is recorded: say so before any advice.
  const away = collecting && gone ? `${gone} before turning further. ` : '';
  if (!live) {
    ready.textContent = collecting ? `${away}Collecting: the first live fit comes after 50 samples.`
      : refusal ? `No live fit (it runs while collecting). The session's ${afterRefusal(refusal)}`
      : 'No live fit (it runs while collecting).';
    $('live-facts').innerHTML = '';
    $('live-checks').innerHTML = '';
    return;
  }
  if (live.refusal) {
    ready.textContent = stopped ? `${afterStop(stopReason, fitted, refusal)} It fitted nothing (${live.refusal.message}).`
                                : `${away || 'Keep turning: '}no fit yet (${live.refusal.message}).`;
    $('live-facts').innerHTML = '';
    $('live-checks').innerHTML = '';
    return;
  }
  const failing = live.quality.checks.filter((c) => !c.pass).map((c) => checkName(c.code));
  if (coverageShort()) failing.push(coverageShort());
  if (stopped) {
    ready.textContent = `${afterStop(stopReason, fitted, refusal)} ${readyToStop() ? 'Its coverage and quality passed.'
      : `Not there: ${failing.join(', ') || 'not all checks pass'}.`}`;
  } else if (away) {
    // What was collected is kept: Stop and Fit need no device.
    ready.textContent = readyToStop() ? `${away}What came before passes coverage and quality: Stop, then Fit.`
                                : `${away}Not there yet: ${failing.join(', ') || 'not all checks pass'}.`;
  } else {
    ready.textContent = readyToStop() ? 'Ready to stop: coverage and quality pass — press Stop, then Fit.'
                                : `Keep turning: ${failing.join(', ') || 'not all checks pass'} not there yet.`;
  }
  renderFacts(live, `<span id="live-samples">${live.samples}</span> samples ` +
                    `(${escapeHtml(live.calibration.model)}, ${live.fit_ms.toFixed(0)} ms)`);
  $('live-checks').innerHTML =
      '<tr><th scope="col">figure</th><th scope="col">now</th><th scope="col">limit</th><th scope="col">status</th></tr>' +
      live.quality.checks.map((check) => {
        const show = (CHECKS[check.code] || [check.code, (v) => fmt(v, 3)])[1];
        const name = checkName(check.code);
        const limit = `${check.smaller_is_worse ? '≥' : '≤'} ${show(check.marginal)}`;
        return `<tr data-code="${escapeHtml(check.code)}" data-pass="${check.pass}"><td>${escapeHtml(name)}</td>` +
               `<td>${show(check.value)}</td><td>${limit}</td><td>${check.pass ? '✓ pass' : stopped ? '✗ fail' : '✗ not yet'}</td></tr>`;
      }).join('') +
      (coverageMin === null ? ''
        : `<tr data-code="coverage_min" data-pass="${coverageMet()}"><td>coverage (station's coverage_min)</td>` +
          `<td>${percent(live.coverage.fraction)}</td><td>≥ ${percent(coverageMin)}</td>` +
          `<td>${coverageMet() ? '✓ pass' : stopped ? '✗ fail' : '✗ not yet'}</td></tr>`);
}

// The card's figures of one fit, the live fit's or the session's result (both have calibration,
// noise, coverage and units as `magcal fit` writes them); fittedOn: the first row's HTML.
function renderFacts(fit, fittedOn) {
  const unit = unitName(fit.units);
  const u = unit ? ` ${escapeHtml(unit)}` : '';
  const c = fit.calibration;
  const b = c.b.map((v, i) => `<span id="live-b-${i}">${fmtPm(v, c.b_stddev[i])}</span>`).join(', ');
  $('live-facts').innerHTML =
      `<dt>fitted on</dt><dd>${fittedOn}</dd>` +
      `<dt>b</dt><dd>(${b})${u}</dd>` +
      `<dt>field</dt><dd><span id="live-field">${fmtPm(c.field_radius, c.field_radius_stddev)}</span>${u}</dd>` +
      `<dt>noise σ</dt><dd><span id="live-sigma">${fmt(fit.noise.sigma, 3)}</span>${u}</dd>` +
      `<dt>coverage</dt><dd><span id="live-coverage">${(100 * fit.coverage.fraction).toFixed(0)}</span> % ` +
      `(${fit.coverage.regions_hit} of ${fit.coverage.regions_total} regions)</dd>`;
}
