// Verification on an independent rotation (POST /verify): the newest stored calibration, applied
// unchanged to the current session's samples — calibrate, turn again, verify. Shows the
// verification sphere, the residuals, the coverage of these samples and the acceptance result.
import { acceptanceBadge, acceptanceChecks } from './acceptance.js';
import { $, escapeHtml, fmt, unitName } from './format.js';

// reply: the verification JSON; calibratedBy / verifiedOn: session ids.
export function renderVerification(reply, calibratedBy, verifiedOn) {
  const card = $('verify-result');
  card.hidden = false;
  card.dataset.session = verifiedOn || '';
  const v = reply.verification || {};
  const r = reply.residuals || {};
  const c = reply.coverage || {};
  const unit = unitName(reply.units);
  const acceptance = reply.acceptance;
  card.dataset.pass = acceptance ? String(Boolean(acceptance.pass)) : '';
  // The calibrated samples are in units of the calibration's target field (Fit's `field`, 1
  // unless set): the radius is judged against it and the residuals read as a part of it.
  const target = typeof (reply.calibration || {}).target_field === 'number' ? reply.calibration.target_field : 1;
  const ofField = (x) => (typeof x === 'number' && Number.isFinite(x) && target > 0
    ? ` (${fmt(100 * x / target, 2)} % of the field)` : '');
  card.innerHTML =
      `<h3>Verification ${acceptanceBadge(acceptance)}</h3>` +
      `<p class="muted">The calibration of session ${escapeHtml(calibratedBy || '?')} applied unchanged to the ` +
      `${Number((reply.samples || {}).total) || 0} samples of session ${escapeHtml(verifiedOn || '?')}.</p>` +
      '<dl class="facts">' +
      `<dt>sphere radius</dt><dd><span id="verify-radius">${fmt(v.radius, 4)}</span> (target <span id="verify-target">${fmt(target, 4)}</span>)</dd>` +
      `<dt>radius std</dt><dd><span id="verify-radius_std">${fmt(v.radius_std, 3)}</span>${ofField(v.radius_std)}</dd>` +
      `<dt>residual rms</dt><dd><span id="verify-rms">${fmt(r.rms, 3)}</span>${ofField(r.rms)}</dd>` +
      `<dt>residual p95</dt><dd><span id="verify-p95">${fmt(r.p95_abs, 3)}</span>${ofField(r.p95_abs)}</dd>` +
      `<dt>coverage</dt><dd><span id="verify-coverage">${typeof c.fraction === 'number' ? (100 * c.fraction).toFixed(0) : '—'}</span> %</dd>` +
      `${unit ? `<dt>sample units</dt><dd>${escapeHtml(unit)}</dd>` : ''}` +
      '</dl>' +
      acceptanceChecks(acceptance);
}

// On every status: a verification is of the session it verified; once another session is on
// screen (the next Start) it no longer says anything of these samples, so it goes.
export function onStatus(status) {
  const card = $('verify-result');
  if (card.hidden || (status.session && status.session.id === card.dataset.session)) return;
  card.hidden = true;
  card.innerHTML = '';
  delete card.dataset.session;
  delete card.dataset.pass;
}
