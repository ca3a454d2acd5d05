// Guidance in the device's terms: the largest missing part of the sphere of directions turned
// into the next pose to hold ("turn the sensor so its −Z axis points along the field"), with two
// small glyphs of the sensor turned into its pose now and into the pose wanted (the field as a
// fixed arrow beside it) and, on the map, a marker of the current direction. Directions are those of the coverage shown (the fit's
// calibrated K (m − b) when there is one), in the sensor's axes.
import { acceptanceState } from './acceptance.js';
import { ACCEPTANCE_ADVICE, ISSUE_ADVICE, acceptanceAdvice, issueAdvice, priorRemedyAdvice, refusalAdvice }
  from './issue_advice.js';
import { $, setText } from './format.js';
import { prepare } from './canvas.js';

const BANDS = 10;    // the coverage regions (fit.hpp): bands of equal height in z...
const SECTORS = 10;  // ...times sectors of longitude from atan2(y, x) = -pi
const NEAR_COS = Math.cos(Math.PI / 3);  // a missing region within 60° counts toward a pose

// Unit vector at the center of region `index` (band * SECTORS + sector).
function regionCenter(index) {
  const band = Math.floor(index / SECTORS);
  const sector = index % SECTORS;
  const z = -1 + (band + 0.5) * 2 / BANDS;
  const lon = -Math.PI + (sector + 0.5) * 2 * Math.PI / SECTORS;
  const r = Math.sqrt(1 - z * z);
  return [r * Math.cos(lon), r * Math.sin(lon), z];
}

const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];

// The direction (a region center) with the most missing regions within 60°, and that count.
function wantedDirection(hit) {
  if (typeof hit !== 'string' || hit.length !== BANDS * SECTORS) return null;
  const missing = [];
  for (let i = 0; i < hit.length; i++) if (hit[i] !== '1') missing.push(regionCenter(i));
  if (missing.length === 0) return { done: true };
  let best = null;
  for (let i = 0; i < BANDS * SECTORS; i++) {
    const d = regionCenter(i);
    const near = missing.filter((m) => dot(m, d) >= NEAR_COS).length;
    if (!best || near > best.near) best = { direction: d, near };
  }
  return { done: false, direction: best.direction, near: best.near, missing: missing.length };
}

// "+X", "−Z", ...: the sensor axis closest to a direction.
function axisName(d) {
  let a = 0;
  for (let k = 1; k < 3; k++) if (Math.abs(d[k]) > Math.abs(d[a])) a = k;
  return `${d[a] < 0 ? '−' : '+'}${'XYZ'[a]}`;
}

// What a fit of the stopped session says and what to do next, in the guidance's and the live
// panel's words: {what: "verdict poor (low coverage), acceptance FAIL", next: "Start a new ..."}.
// The advice follows the issues (issue_advice.js): a prior that no longer fits asks for what the
// fit chose (quality.prior_remedy: a fit without the prior, or a full rotation when these samples
// cover too little of the sphere), or says the issue's own message for a result without one; the
// other issues were judged with the prior's K, so they say nothing of these samples' own fit.
// coverage: the session's, whose missed regions are counted (the result's own when not given).
export function afterFit(result, coverage = result && result.coverage) {
  const quality = (result && result.quality) || {};
  const verdict = quality.verdict || 'unknown';
  const codes = (quality.issues || []).map((issue) => String(issue.code));
  const issues = codes.map((code) => code.toLowerCase().replaceAll('_', ' '));
  const acceptance = acceptanceState(result && result.acceptance);
  const failing = acceptance === 'fail' ? result.acceptance.checks.filter((check) => !check.pass) : [];
  const missing = coverage ? (coverage.regions_total || 0) - (coverage.regions_hit || 0) : 0;
  const what = `verdict ${verdict}${issues.length ? ` (${issues.join(', ')})` : ''}` +
               `${acceptance ? `, acceptance ${acceptance === 'fail' ? 'FAIL' : 'pass'}` : ''}` +
               `${failing.length ? ` (${failing.map(failedCheck).join('; ')})` : ''}`;
  if (codes.includes('PRIOR_MISMATCH')) {
    const prior = result.prior && result.prior.session_id ? ` of session ${result.prior.session_id}` : '';
    const remedy = priorRemedyAdvice(quality.prior_remedy);
    const why = quality.prior_remedy === 'give_units' ? '' : ' (the soft iron changed)';
    const message = quality.issues.find((issue) => issue.code === 'PRIOR_MISMATCH').message;
    return { what, next: `Do not use it: the prior's K${prior} no longer fits these samples${why}; ` +
                         `${remedy || message}.` };
  }
  // The verdict's issues first, then what the station's failing checks ask; low coverage and
  // coverage_min both count the regions missed.
  const counted = [ISSUE_ADVICE.LOW_COVERAGE, ACCEPTANCE_ADVICE.coverage_min];
  const steps = [...new Set([...codes.map(issueAdvice), ...failing.map((check) => acceptanceAdvice(check.name))]
                                .filter(Boolean))]
      .filter((advice) => advice !== ISSUE_ADVICE.LOW_COVERAGE || !failing.some((c) => c.name === 'coverage_min'))
      .map((advice) => (counted.includes(advice) && missing > 0
        ? advice.replace('the regions', `the ${missing} regions`) : advice));
  const again = `start a new session${steps.length ? ` and in it ${steps.join('; ')}` : ''}, then Fit again`;
  let next;
  if (verdict === 'good' && acceptance !== 'fail') {
    next = 'Download the calibration from the result below (JSON, C, ArduPilot, PX4), or Start a new session to Verify it.';
  } else if (verdict === 'marginal' && acceptance !== 'fail') {
    next = `Usable with care (the result says why); for a good one, ${again}.`;
  } else {
    next = `Do not use it: ${again}.`;
  }
  return { what, next };
}

// What a refused fit of the stopped session says and asks, in the guidance's and the live card's
// words (refusal: /status fit_refusal, of this session).
export function afterRefusal(refusal) {
  return `its fit was refused (${refusal.code}: ${refusal.message}): ${refusalAdvice(refusal.code)}.`;
}

// A failing acceptance check as the guidance names it: "coverage_min 0.88, limit 0.995".
function failedCheck(check) {
  const show = (v) => (typeof v === 'number' ? String(Number(v.toPrecision(4))) : 'none');
  return `${check.name} ${show(check.value)}, limit ${show(check.limit)}${check.reason ? `: ${check.reason}` : ''}`;
}

// Renders the guidance. coverage: the one the map shows; current: unit direction of the latest
// sample while it is the sensor's now (or null); state: the daemon's (idle, collecting, stopped); device: deviceCondition()
// of /status device; fitted: the stopped session's own result, or null. A pose is asked for only
// while collecting with the device sending: after a stop no turn adds samples, so what is left is
// to fit (or, once fitted, what its verdict says); with the device gone no turn is recorded, and
// the direction last seen is not the sensor's now. refusal: /status fit_refusal when it is of
// the session shown (its fit was refused: Fit again would be refused too).
export function renderGuide({ coverage, current, state, device, fitted, refusal }) {
  const guide = $('guide');
  let want = wantedDirection(coverage ? coverage.hit : null);
  const gone = device && device.gone;
  guide.dataset.state = state || '';
  guide.dataset.device = device ? device.state : '';
  guide.dataset.fitted = fitted ? 'true' : 'false';
  const replug = gone ? ` ${gone}: ${device.act} before a new session.` : '';
  if (gone && state === 'collecting') {
    guide.dataset.axis = '';
    guide.dataset.want = '';
    setText('guide-text', `${gone}: ${device.act} before turning further. No turn is recorded until it is ` +
                              'back; the session goes on collecting then.');
    want = null;
    current = null;
  } else if (want && state === 'stopped') {
    guide.dataset.axis = '';
    guide.dataset.want = '';
    if (fitted) {
      const { what, next } = afterFit(fitted.result, coverage);
      setText('guide-text', `Session fitted: ${what}. ${next}${replug}`);
    } else if (refusal) {
      setText('guide-text', `Session stopped, and ${afterRefusal(refusal)}${replug}`);
    } else {
      const seen = want.done ? 'every region of the sphere seen' : `${want.missing} regions of the sphere not seen`;
      setText('guide-text', `Session stopped (${seen}): Fit to calibrate it, or Start a new session` +
                                `${want.done ? '' : ' and turn the device through the regions it missed'}.${replug}`);
    }
    want = null;
  } else if (!want) {
    guide.dataset.axis = '';
    setText('guide-text', gone ? `${gone}: ${device.act}, then Start a session and turn the device.`
                               : 'Start a session and turn the device: the guidance follows the map.');
  } else if (want.done) {
    guide.dataset.axis = '';
    setText('guide-text', 'Every region of the sphere has been seen.');
  } else {
    const axis = axisName(want.direction);
    guide.dataset.axis = axis.replace('−', '-').toLowerCase();
    guide.dataset.want = want.direction.map((v) => v.toFixed(3)).join(',');
    setText('guide-text',
            `Next: turn the sensor so its ${axis} axis points along the field — down and to the north, north of ` +
                `the equator (south of it: up and to the north). ${want.near} of the ${want.missing} missing ` +
                'regions lie within 60° of that pose.');
  }
  // Samples are fetched only while a session collects: after a stop the sensor may still turn,
  // so the direction last seen is not its pose now.
  const notFed = state === 'stopped' || state === 'idle';
  const nowUnknown = gone && state === 'collecting'
    ? `not current, ${device.short}`
    : notFed ? 'not current, no session collects' : 'not known yet';
  // The caption too: a glyph of the sensor with no arrow would read as "now" otherwise.
  $('glyph-now').dataset.current = current ? 'true' : 'false';
  setText('glyph-now-caption', (gone && state === 'collecting') || notFed ? 'sensor: not current' : 'sensor now');
  drawGlyph($('glyph-now'), current, 'now', nowUnknown);
  drawGlyph($('glyph-want'), want && !want.done ? want.direction : null, 'wanted',
            state === 'stopped' ? 'none, the session stopped'
                                : gone && state === 'collecting' ? 'none until the device is back' : 'not known yet');
}

// The field's direction in the room as the glyphs draw it: down and to the north (into the
// page), about the 60° dip of mid latitudes. Only the drawing uses it; a magnetometer cannot tell
// the turn about the field, so the pose shown is the smallest turn that puts the direction there.
const FIELD_WORLD = [0, 0.5, -Math.sqrt(0.75)];

// The rotation (3×3, rows) that turns unit vector d onto unit vector f by the shortest way
// (Rodrigues: R = I + [v]× + [v]×² / (1 + c), v = d × f, c = d · f).
function turnOnto(d, f) {
  const v = [d[1] * f[2] - d[2] * f[1], d[2] * f[0] - d[0] * f[2], d[0] * f[1] - d[1] * f[0]];
  const c = dot(d, f);
  if (c < -1 + 1e-9) {
    // Opposite: half a turn about any axis perpendicular to d.
    const p = Math.abs(d[0]) < 0.9 ? [1, 0, 0] : [0, 1, 0];
    const q = p.map((x, i) => x - dot(p, d) * d[i]);
    const n = Math.hypot(...q);
    const u = q.map((x) => x / n);
    return [0, 1, 2].map((i) => [0, 1, 2].map((j) => 2 * u[i] * u[j] - (i === j ? 1 : 0)));
  }
  const vx = [[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]];
  const k = 1 / (1 + c);
  return [0, 1, 2].map((i) => [0, 1, 2].map((j) =>
    (i === j ? 1 : 0) + vx[i][j] + k * (vx[i][0] * vx[0][j] + vx[i][1] * vx[1][j] + vx[i][2] * vx[2][j])));
}

const apply = (R, p) => R.map((row) => row[0] * p[0] + row[1] * p[1] + row[2] * p[2]);

// The sensor board turned into the pose in which the field (as it is now, or as wanted) points
// along the room's field: the board, its chip face (+Z side) filled, its X, Y, Z axes labelled,
// and the field as a fixed arrow beside it.
function drawGlyph(canvas, direction, what, unknown = 'not known yet') {
  // Redrawn only when the pose would change visibly (status comes 4 times a second).
  const key = direction ? direction.map((v) => v.toFixed(2)).join(',') : `none ${unknown}`;
  if (canvas.dataset.drawn === key && canvas.width > 0) return;
  canvas.dataset.drawn = key;
  const pose = direction ? turnOnto(direction, FIELD_WORLD) : null;
  const label = direction ? `field ${what}: along the sensor's ${axisName(direction)} axis ` +
                                `(${direction.map((v) => v.toFixed(2)).join(', ')}); the sensor drawn turned so that ` +
                                `axis points along the field (down and to the north), chip face ${dot(apply(pose, [0, 0, 1]), [0, 0, 1]) >= 0 ? 'up' : 'down'}`
                          : `field ${what}: ${unknown}`;
  canvas.setAttribute('aria-label', label);
  canvas.dataset.direction = direction ? direction.map((v) => v.toFixed(3)).join(',') : '';
  canvas.dataset.pose = pose ? pose.map((row) => row.map((v) => v.toFixed(4)).join(' ')).join(';') : '';
  canvas.dataset.field = FIELD_WORLD.map((v) => v.toFixed(4)).join(',');
  const ctx = prepare(canvas);
  if (!ctx) return;
  const { width, height } = canvas.logical;
  const s = Math.min(width, height) * 0.3;
  // Fixed oblique view of the room: x to the right, y (north) into the page (drawn up-right), z up.
  const view = (p) => [width / 2 + s * (p[0] + 0.4 * p[1]), height / 2 - s * (p[2] + 0.3 * p[1])];
  const style = getComputedStyle(document.documentElement);
  const ink = style.getPropertyValue('--ink').trim() || '#1d2330';
  const accent = style.getPropertyValue('--accent').trim() || '#1f6feb';
  const turned = (p) => view(pose ? apply(pose, p) : p);
  // The board: a thin box, half-size 0.7 x 0.5 x 0.08; the chip face (z = +0.08) filled.
  const [bx, by, bz] = [0.7, 0.5, 0.08];
  ctx.fillStyle = accent;
  ctx.globalAlpha = 0.25;
  ctx.beginPath();
  for (const [k, [x, y]] of [[-bx, -by], [bx, -by], [bx, by], [-bx, by]].entries()) {
    const [sx, sy] = turned([x, y, bz]);
    if (k === 0) ctx.moveTo(sx, sy);
    else ctx.lineTo(sx, sy);
  }
  ctx.closePath();
  ctx.fill();
  ctx.globalAlpha = 1;
  const corners = [];
  for (const z of [-bz, bz]) for (const y of [-by, by]) for (const x of [-bx, bx]) corners.push(turned([x, y, z]));
  ctx.strokeStyle = ink;
  ctx.lineWidth = 1;
  ctx.beginPath();
  for (const [a, b] of [[0, 1], [1, 3], [3, 2], [2, 0], [4, 5], [5, 7], [7, 6], [6, 4], [0, 4], [1, 5], [2, 6], [3, 7]]) {
    ctx.moveTo(...corners[a]);
    ctx.lineTo(...corners[b]);
  }
  ctx.stroke();
  ctx.font = '11px system-ui, sans-serif';
  ctx.fillStyle = ink;
  ctx.textAlign = 'center';
  ctx.textBaseline = 'middle';
  for (const [axis, tip] of [['X', [1.0, 0, 0]], ['Y', [0, 0.8, 0]], ['Z', [0, 0, 0.55]]]) {
    const [x0, y0] = turned([0, 0, 0]);
    const [x1, y1] = turned(tip);
    ctx.beginPath();
    ctx.moveTo(x0, y0);
    ctx.lineTo(x1, y1);
    ctx.stroke();
    const [lx, ly] = turned(tip.map((v) => v * 1.25));
    ctx.fillText(axis, lx, ly);
  }
  if (!direction) return;
  // The field: a fixed arrow through the board's middle, along the room's field.
  const [x0, y0] = view(FIELD_WORLD.map((v) => -1.3 * v));
  const [x1, y1] = view(FIELD_WORLD.map((v) => 1.3 * v));
  ctx.strokeStyle = accent;
  ctx.fillStyle = accent;
  ctx.lineWidth = 2.5;
  ctx.beginPath();
  ctx.moveTo(x0, y0);
  ctx.lineTo(x1, y1);
  ctx.stroke();
  const angle = Math.atan2(y1 - y0, x1 - x0);
  ctx.beginPath();
  ctx.moveTo(x1, y1);
  ctx.lineTo(x1 - 8 * Math.cos(angle - 0.4), y1 - 8 * Math.sin(angle - 0.4));
  ctx.lineTo(x1 - 8 * Math.cos(angle + 0.4), y1 - 8 * Math.sin(angle + 0.4));
  ctx.closePath();
  ctx.fill();
}
