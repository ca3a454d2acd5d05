// magcal browser page, the entry module: wires the live stream to the modules that show it and
// the buttons to the daemon. Plain DOM and canvas code, no libraries; every request goes to the
// daemon that served the page (CSP 'self').
//   stream.js  /events and whether the daemon is reachable    state.js   status, connection, buttons
//   map.js     the coverage map                               plots.js   Figure 1.1
//   result.js  the result, bound to its session               exports.js downloads
//   samples.js the samples for the plots                      api.js     requests, token, errors
//   live.js    the live fit while collecting                guide.js   the next pose to hold
//   verify.js  a verification on a second rotation          history.js the sessions
//   device.js  the bridge: rate, range and the self-test
import { api, clearError, errorText, reviewError, showError } from './api.js';
import { $, keepFocus, setUnitTable } from './format.js';
import { drawCoverage, renderCoverage, setMarker } from './map.js';
import { renderGuide } from './guide.js';
import { initPlots } from './plots.js';
import * as device from './device.js';
import * as history from './history.js';
import * as live from './live.js';
import * as result from './result.js';
import * as samples from './samples.js';
import { wireDownloads } from './exports.js';
import * as verify from './verify.js';
import { deviceCondition, renderButtons, renderConnection, renderStatus, wireCounters } from './state.js';
import { runEvents } from './stream.js';

let lastStatus = null;
let reachable = false;
let busy = false;  // a POST is in flight: buttons stay disabled
let statusCount = 0;
let reconnectedPending = false;  // the next status is the first after the stream came back

// /events sends four statuses a second; the page shows at most two. Each render changes text
// (the sample count at least), and every change costs the browser a frame: style, layout, paint
// and commit, most of the page's CPU once the plots draw only what is new. A change of state,
// session or result is shown at once.
const RENDER_EVERY_MS = 500;
let renderedAt = 0;
let renderedKey = '';
let renderTimer = 0;

const statusKey = (status) => `${status.state} ${status.session ? status.session.id : ''} ` +
                               `${status.latest_result ? status.latest_result.result_seq : ''}`;

function onStatus(status) {
  lastStatus = status;
  statusCount += 1;
  document.body.dataset.statusCount = String(statusCount);
  const key = statusKey(status);
  const wait = renderedAt + RENDER_EVERY_MS - Date.now();
  if (key !== renderedKey || wait <= 0 || reconnectedPending) {
    renderNow(status);
  } else if (!renderTimer) {
    renderTimer = setTimeout(() => {
      renderTimer = 0;
      render(lastStatus);
    }, wait);
  }
}

function renderNow(status) {
  clearTimeout(renderTimer);
  renderTimer = 0;
  lastStatus = status;
  renderedKey = statusKey(status);
  render(status);
}

function render(status) {
  renderedAt = Date.now();
  document.body.dataset.state = status.state || '';
  setUnitTable(status.unit_table);  // before anything names a unit
  renderStatus(status);
  const sensor = deviceCondition(status.device);
  // The session's own result as bound at the last status (a result that just came is bound by
  // result.onStatus below and read at the next render).
  const fitted = status.state === 'stopped' ? result.finalResult() : null;
  // One coverage on screen, the session's (/status session.coverage): one fit's, the figure
  // auto-stop, the history and coverage_min read; coverage.source says whose (live_fit, result,
  // or estimate: raw directions, no fit yet). The page's own copy of a live fit or result may
  // be another fit's, so neither is read for it.
  const coverage = status.session ? status.session.coverage || null : null;
  const source = coverage && coverage.source ? coverage.source : 'estimate';
  live.onStatus(status, { gone: sensor.gone && `${sensor.gone}: ${sensor.act}`, fitted, coverage });
  result.onStatus(status);
  renderCoverage(coverage, source, status.session);
  const calibration = calibrationOf(source, status.session);
  // The newest sample is where the sensor points now only while samples come: with the device
  // gone, or with no session collecting (no sample is fetched then, /status has none), it is not.
  const current = sensor.gone || status.state !== 'collecting' ? null : currentDirection(status, calibration);
  setMarker(current);
  const refused = status.fit_refusal && status.session && status.fit_refusal.session_id === status.session.id;
  renderGuide({ coverage, current, state: status.state, device: sensor, fitted,
                refusal: refused && !fitted ? status.fit_refusal : null });
  renderButtons(status, reachable, busy);
  reviewError(status.state, reconnectedPending);
  reconnectedPending = false;
  samples.onStatus(status);
  history.onStatus(status);
  device.onStatus(status);
  verify.onStatus(status);
}

// The calibration whose directions the session's coverage counts (for the marker), or null.
function calibrationOf(source, session) {
  if (source === 'live_fit') {
    const fit = live.liveFit();
    return fit && fit.calibration ? fit.calibration : null;
  }
  const shown = result.shownResult();
  if (source === 'result' && shown && session && shown.sessionId === session.id) return shown.result.calibration;
  return null;
}

// Direction of the newest sample in the coverage's terms: K (m - b) normalised with the fit's
// calibration, else m minus the mean of the samples (roughly the center early on).
function currentDirection(status, calibration) {
  const held = samples.latest();
  if (!held || !status.session || held.sessionId !== status.session.id) return null;
  const m = held.sample;
  let v;
  if (calibration && Array.isArray(calibration.K) && Array.isArray(calibration.b)) {
    const d = m.map((x, i) => x - calibration.b[i]);
    v = calibration.K.map((row) => row[0] * d[0] + row[1] * d[1] + row[2] * d[2]);
  } else {
    v = m.map((x, i) => x - held.mean[i]);
  }
  const n = Math.hypot(...v);
  return n > 0 && Number.isFinite(n) ? v.map((x) => x / n) : null;
}

function onConnection(conn) {
  // Over the stream limit the daemon still answers: its /status is shown and POSTs work.
  reachable = conn.state !== 'down';
  if (!reachable) {
    clearTimeout(renderTimer);  // nothing from before the drop is shown after it
    renderTimer = 0;
  }
  if (conn.reconnected) reconnectedPending = true;
  renderConnection(conn);
  renderButtons(lastStatus, reachable, busy);
  device.onConnection(reachable);
}

async function post(path, body, onOk = null) {
  busy = true;
  renderButtons(lastStatus, reachable, busy);
  const state = lastStatus ? lastStatus.state : undefined;
  const what = path.slice(1);
  try {
    const response = await api(path, { method: 'POST', body });
    if (!response.ok) {
      const text = await errorText(response);
      const code = text.split(':')[0];
      // Another client's session: the state it describes is the one the next status brings, so
      // it stays until the operator acts, naming the session, lest it be taken for this page's.
      if (code === 'ALREADY_COLLECTING') {
        showError(`${what}: ${await whoCollects()} (${text})`, code);
        return;
      }
      // The daemon refused for its state now, which the page may not have heard of yet (the
      // stream over its limit reads /status every 2 s): read it, so what the page shows beside
      // the error is that state, and the error stays until it changes.
      const now = await statusNow();
      showError(`${what}: ${text}`, code, now ? now.state : state);
      if (now) renderNow(now);
      return;
    }
    clearError();
    if (onOk) onOk(await response.json());
    samples.loadSamples();
  } catch (error) {
    showError(`${what}: ${error.message}`, 'NETWORK', state);
  } finally {
    busy = false;
    renderButtons(lastStatus, reachable, busy);
  }
}

// GET /status, or null when it cannot be read (the error is then shown with the state before).
async function statusNow() {
  try {
    const response = await api('/status');
    return response.ok ? await response.json() : null;
  } catch (_) {
    return null;
  }
}

// Which session collects now, from /status, for a refused Start.
async function whoCollects() {
  const status = await statusNow();
  const session = status ? status.session : null;
  if (session && session.state === 'collecting') {
    return `refused: another client started session ${session.id}${session.label ? ` (${session.label})` : ''}, ` +
           'which is collecting now; this page started none';
  }
  return 'refused: another client started a session, which is collecting now; this page started none';
}

// POST /start's body from the form: only what the operator filled in (web/API.md).
function startBody() {
  const body = {};
  const label = $('label').value.trim();
  if (label) body.label = label;
  const duration = Number($('duration').value);
  if ($('duration').value !== '' && duration > 0) body.duration_s = duration;
  const max = Number($('max-samples').value);
  if ($('max-samples').value !== '' && Number.isInteger(max) && max > 0) body.max_samples = max;
  const auto = Number($('auto-stop').value);
  if ($('auto-stop').value !== '' && auto > 0 && auto <= 100) body.auto_stop_coverage = auto / 100;
  return body;
}

// POST /fit's body: model and form always, field and units when chosen.
function fitBody() {
  const body = { model: $('model').value, form: $('form').value };
  const field = Number($('field').value);
  if ($('field').value !== '' && field > 0) body.field = field;
  if ($('units').value) body.units = $('units').value;
  return body;
}

function wireButtons() {
  $('start-form').addEventListener('submit', keepFocus($('start'), () => post('/start', startBody())));
  $('stop').addEventListener('click', keepFocus($('stop'), () => post('/stop', {})));
  $('fit-form').addEventListener('submit', keepFocus($('fit'), () => post('/fit', fitBody())));
  $('verify').addEventListener('click', keepFocus($('verify'), () => {
    const by = lastStatus && lastStatus.latest_result ? lastStatus.latest_result.session_id : null;
    const on = lastStatus && lastStatus.session ? lastStatus.session.id : null;
    return post('/verify', { calibration: 'latest' }, (reply) => verify.renderVerification(reply, by, on));
  }));
  wireDownloads(() => (lastStatus ? lastStatus.state : undefined));
}

wireButtons();
wireCounters();
device.wireDevice();
history.wireHistory();
initPlots(drawCoverage);
drawCoverage();
renderButtons(null, false, false);
runEvents(onStatus, onConnection);
