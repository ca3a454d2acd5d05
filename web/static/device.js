// The device panel: what the bridge says about itself (GET /device: firmware, chip, id, rate,
// range), controls for the rate and the range offering only the values the daemon says the chip
// has (`supported`), and the chip's self-test (POST /selftest) with its readings, limits, pass or
// fail and the reasons. The rate and range change only between sessions (the daemon answers 409
// while one collects), so the controls are disabled then and say why. A self-test run between
// sessions waits for the next one (/device `pending_self_tests`): the panel says so until a
// session takes it, then names the session that keeps it; one the daemon will let no session
// take (`not_taken`: the unit may have changed since) is said so, with the daemon's reason.
// A self-test another client runs shows too, while it runs and then its readings, as /status
// `device.self_test` reports it: the panel always shows the newest self-test the daemon has.
import { api } from './api.js';
import { $, clockTime, escapeHtml, keepFocus, setText } from './format.js';
import { NO_SENSOR } from './state.js';

let device = null;    // the last GET /device (or /device/config) answer
let bridgeKey = null; // what /status said about the bridge when `device` was fetched
let busy = false;     // a device request is in flight
let loading = false;  // a GET /device is in flight
let sessionKey = null; // the session /status named when `device` was fetched
let healthKey = null;  // /status device stale and sensor when `device` was fetched
let loadedAt = 0;      // Date.now() when the last GET /device ended
let selfTestKey = null; // `at` of /status device.self_test.latest when `device` was fetched
let shownTest = null;   // the self-test whose readings the panel shows (a /selftest reply)
let view = { reachable: false, collecting: false, connected: false, session: null, noCommands: null };

// Plain words for the daemon's error codes (web/API.md "Device"), the first row whose code and
// message (when given) match; the daemon's own message follows them.
const PLAIN = [
  ['NOT_SUPPORTED', null, 'Not supported by this device.'],
  ['BRIDGE_TIMEOUT', null, 'The bridge did not answer in time: check its USB cable and power, then try again.'],
  // A stop of magcald closes the device and answers every command with this code.
  ['DEVICE_UNAVAILABLE', /stopping/, 'The daemon is stopping and has closed the device: try again once it is back.'],
  ['DEVICE_UNAVAILABLE', null, 'The device is not connected.'],
  ['NO_SENSOR', null, `${NO_SENSOR.gone}: ${NO_SENSOR.act}.`],
  ['COLLECTING', null, 'A session is collecting: the rate and range change only between sessions. Stop it first.'],
  ['UNSUPPORTED_VALUE', null, 'The chip does not have that value.'],
  ['BRIDGE_ERROR', null, 'The bridge refused the command.'],
  ['NETWORK', null, 'The daemon did not answer.'],
];

// The plain sentence for {code, message}, or the code itself for one the table lacks.
export function plainError({ code, message }) {
  const row = PLAIN.find(([c, words]) => c === code && (!words || words.test(message || '')));
  return row ? row[2] : code;
}

// {code, message} of a failed reply.
async function failure(response) {
  try {
    const body = await response.json();
    if (body && body.error) return { code: body.error.code, message: body.error.message };
  } catch (_) {
    // not JSON
  }
  return { code: `HTTP ${response.status}`, message: response.statusText };
}

// The panel's message line: a plain sentence, the daemon's words after it.
function say(what, error) {
  const el = $('device-message');
  if (!error) {
    el.hidden = true;
    el.textContent = '';
    el.dataset.code = '';
    el.dataset.what = '';
    return;
  }
  el.hidden = false;
  el.dataset.code = error.code;
  el.dataset.what = what;
  el.textContent = `${what}: ${plainError(error)}${error.message ? ` (${error.message})` : ''}`;
}

// On every status: refetch /device when the bridge's identity changed (a connect, a change from
// here or elsewhere), a session started (it takes the pending self-tests of its bridge), the
// bridge came back from silence or lost or found its sensor (the daemon may then refuse a
// pending self-test to every session: `not_taken`), and between sessions every few seconds, as
// /status says nothing of self-tests (one run by curl or another page). A device that takes no
// commands (/status `commands_unavailable`) is not asked: the panel says why it has no controls.
// Keeps the controls in step with the state.
export function onStatus(status) {
  const d = status.device || {};
  view.collecting = status.state === 'collecting';
  view.connected = Boolean(d.connected);
  view.session = status.session || null;
  view.noCommands = d.connected && d.commands_unavailable ? d.commands_unavailable : null;
  const key = `${d.connected ? 'on' : 'off'} ${JSON.stringify(d.bridge ?? null)} ${view.noCommands}`;
  const session = status.session ? status.session.id : '';
  const health = `${d.stale} ${d.sensor}`;
  const selfTest = d.self_test || {};
  const latestTest = selfTest.latest ? selfTest.latest.at : null;
  // A silent bridge would only time out (504): it is asked again once it sends. One sending
  // heartbeats answers (its sensor is missing, not its bridge).
  const silent = d.stale && d.sensor !== 'none';
  const asks = d.connected && !view.noCommands && !silent;
  if (!asks && key === bridgeKey) healthKey = health;
  if (key !== bridgeKey && !busy) {
    bridgeKey = key;
    sessionKey = session;
    healthKey = health;
    selfTestKey = latestTest;
    if (asks) load();
    else if (d.connected && !view.noCommands) bridgeKey = null;  // silent: asked once it sends
    else {
      device = null;
      render();
      if ($('device-message').dataset.what === 'device') say('', null);
    }
  } else if (asks && !busy && !loading &&
             (session !== sessionKey || health !== healthKey || latestTest !== selfTestKey || takesPending() ||
              reloadDue())) {
    sessionKey = session;
    healthKey = health;
    selfTestKey = latestTest;
    load(false);
  }
  runningElsewhere = Boolean(selfTest.running) && !runningHere;
  renderVerdict();
  // "A session is collecting" stops being true when it stops.
  if (!view.collecting && $('device-message').dataset.code === 'COLLECTING') say('', null);
  renderControls();
}

// The verdict beside the button: this page's self-test while it runs, else another client's
// while /status says one runs, else the verdict of the test shown below.
let runningHere = false;
let runningElsewhere = false;
function renderVerdict() {
  const verdict = $('selftest-verdict');
  const test = runningHere || runningElsewhere ? null : shownTest;
  setText('selftest-verdict', runningHere ? 'running…' : runningElsewhere ? 'running… (asked by another client)'
                                : test ? (test.pass ? 'pass' : 'FAIL') : '');
  verdict.dataset.pass = test ? String(test.pass) : '';
}

// Between sessions, in a tab that is seen: a GET /device is one command round trip to the bridge.
const RELOAD_EVERY_MS = 5000;
function reloadDue() {
  return !view.collecting && !document.hidden && Date.now() - loadedAt >= RELOAD_EVERY_MS;
}

export function onConnection(reachable) {
  view.reachable = reachable;
  renderControls();
}

// The collecting session's bridge has self-tests pending, which its start takes: /status can
// name the session before the daemon has moved them, so /device is asked again until it has.
function takesPending() {
  if (!view.collecting || !device || !view.session || !Array.isArray(device.pending_self_tests)) return false;
  const bridge = JSON.stringify(view.session.bridge ?? null);
  return device.pending_self_tests.some((test) => !test.not_taken && JSON.stringify(test.bridge ?? null) === bridge);
}

// `clear`: a good answer ends the message shown; a refetch ends only an earlier /device failure
// (a bridge that did not answer while it was silent) and leaves one about something else.
async function load(clear = true) {
  loading = true;
  try {
    const response = await api('/device');
    if (!response.ok) {
      device = null;
      render();
      say('device', await failure(response));
      return;
    }
    device = await response.json();
    render();
    showNewest();
    if (clear || $('device-message').dataset.what === 'device') say('', null);
  } catch (_) {
    // the connection state says the daemon is unreachable; the next status retries
    bridgeKey = null;
  } finally {
    loading = false;
    loadedAt = Date.now();
  }
}

function render() {
  const panel = $('device-card');
  panel.dataset.chip = device ? device.chip : '';
  renderKept();
  if (!device) {
    $('device-facts').innerHTML = '';
    fillSelect($('device-rate'), [], null);
    fillSelect($('device-range'), [], null);
    renderControls();
    return;
  }
  const range = typeof device.range_ga === 'number' ? `±${device.range_ga} G (code ${device.range}` +
                    `${typeof device.lsb_per_gauss === 'number' ? `, ${device.lsb_per_gauss} LSB/G` : ''})`
                                                    : `code ${device.range}`;
  // A simulator paced at a rate the chip has not (GET /device's simulated_rate) says so, so the
  // panel never passes it off as the chip's.
  const rateText = device.simulated_rate ? `${device.rate_hz} Hz (simulated; the chip has no such rate)`
                                         : `${device.rate_hz} Hz`;
  const facts = [
    ['firmware', 'device-firmware', device.firmware],
    ['chip', 'device-chip', device.chip],
    ['chip id', 'device-chip-id', device.chip_id],
    ['rate', 'device-rate-hz', rateText],
    ['range', 'device-range-now', range],
    ['streaming', 'device-streaming', device.streaming ? 'yes' : 'no'],
    ['round trip', 'device-round-trip', typeof device.round_trip_ms === 'number' ? `${device.round_trip_ms} ms` : '—'],
  ];
  $('device-facts').innerHTML = facts.map(([name, id, value]) =>
    `<dt>${name}</dt><dd id="${id}">${escapeHtml(String(value))}</dd>`).join('');
  const supported = device.supported || { rates_hz: [], ranges: [] };
  // A setting the chip's tables lack (a simulator paced at another rate) is shown as it is, so
  // the control never claims one the bridge is not at; choosing it changes nothing.
  const rates = supported.rates_hz.map((hz) => [String(hz), `${hz} Hz`]);
  if (!supported.rates_hz.includes(device.rate_hz)) {
    // Short in the control: the facts above say why in full, and the long text widened the
    // page past a phone's width.
    rates.unshift([String(device.rate_hz), `${device.rate_hz} Hz (${device.simulated_rate ? 'simulated' : 'now'})`]);
  }
  fillSelect($('device-rate'), rates, String(device.rate_hz));
  const ranges = supported.ranges.map((r) =>
    [String(r.range), typeof r.range_ga === 'number' ? `±${r.range_ga} G (code ${r.range})` : `code ${r.range}`]);
  if (!supported.ranges.some((r) => r.range === device.range)) ranges.unshift([String(device.range), `code ${device.range} (now)`]);
  fillSelect($('device-range'), ranges, String(device.range));
  renderControls();
}

function fillSelect(select, options, selected) {
  const html = options.map(([value, label]) => `<option value="${escapeHtml(value)}">${escapeHtml(label)}</option>`).join('');
  if (select.dataset.html !== html) {
    select.innerHTML = html;
    select.dataset.html = html;
  }
  if (selected !== null && select.value !== selected && !select.matches(':focus')) select.value = selected;
}

// Enabled only when the daemon is reachable, nothing is in flight, the bridge has identified
// itself and (for the rate and range) no session collects.
function renderControls() {
  const blocked = !view.reachable || busy || !view.connected || !device;
  const canConfigure = !blocked && !view.collecting && device.supported;
  $('device-rate').disabled = !canConfigure;
  $('device-range').disabled = !canConfigure;
  $('device-apply').disabled = !canConfigure;
  $('selftest').disabled = blocked;
  let note = '';
  if (!view.reachable) note = '';
  else if (!view.connected) note = 'No device connected.';
  else if (view.noCommands) note = `No rate, range or self-test controls: ${view.noCommands}.`;
  else if (!device) note = 'The bridge has not identified itself (a text device or firmware without commands has no controls).';
  else if (view.collecting) note = 'A session is collecting: the rate and range are fixed until it stops.';
  setText('device-note', note);
  $('device-card').dataset.collecting = String(view.collecting);
}

async function request(what, path, body, onOk) {
  busy = true;
  renderControls();
  try {
    const response = await api(path, { method: 'POST', body });
    if (!response.ok) {
      say(what, await failure(response));
      return;
    }
    say('', null);
    onOk(await response.json());
  } catch (error) {
    say(what, { code: 'NETWORK', message: error.message });
  } finally {
    busy = false;
    renderControls();
  }
}

// POST /device/config with what the operator changed; the answer is the new /device object.
function apply() {
  if (!device) return Promise.resolve();
  const body = {};
  const rate = Number($('device-rate').value);
  const range = Number($('device-range').value);
  if ($('device-rate').value !== '' && rate !== device.rate_hz) body.rate_hz = rate;
  if ($('device-range').value !== '' && range !== device.range) body.range = range;
  if (Object.keys(body).length === 0) return Promise.resolve();
  return request('change', '/device/config', body, (reply) => {
    device = reply;
    render();
  });
}

// "pass at 17:48:12" for each test.
function testsText(tests) {
  return tests.map((t) => `${t.pass ? 'pass' : 'FAIL'} at ${clockTime(new Date(t.at))}`).join(', ');
}

// Where the self-tests are kept: those waiting for the next session (per bridge, as the daemon
// hands them to a session of that bridge only), else the session that keeps them.
function renderKept() {
  const el = $('selftest-kept');
  const listed = device && Array.isArray(device.pending_self_tests) ? device.pending_self_tests : [];
  const pending = listed.filter((test) => !test.not_taken);
  const kept = device && Array.isArray(device.self_tests) ? device.self_tests : [];
  el.dataset.pending = String(pending.length);
  el.dataset.notTaken = String(listed.length - pending.length);
  el.dataset.kept = String(kept.length);
  const byBridge = new Map();
  for (const test of pending) {
    const name = test.bridge ? test.bridge.by_id || test.bridge.path : 'an unknown bridge';
    byBridge.set(name, [...(byBridge.get(name) || []), test]);
  }
  const sentences = [...byBridge].map(([name, tests]) =>
    `${tests.length === 1 ? 'A self-test is' : `${tests.length} self-tests are`} waiting for the next ` +
    `session on ${name}, which will keep ${tests.length === 1 ? 'it' : 'them'} (${testsText(tests)}).`);
  const byReason = new Map();
  for (const test of listed.filter((t) => t.not_taken))
    byReason.set(test.not_taken, [...(byReason.get(test.not_taken) || []), test]);
  for (const [reason, tests] of byReason)
    sentences.push(`${tests.length === 1 ? 'A self-test is' : `${tests.length} self-tests are`} kept by no ` +
                   `session (${testsText(tests)}): ${reason}.`);
  if (pending.length === 0 && kept.length > 0) {
    const session = kept[kept.length - 1].session_id;
    sentences.push(`Session ${session} keeps ${kept.length === 1 ? 'a self-test' : `${kept.length} self-tests`} ` +
                   `(${testsText(kept)}).`);
  }
  setText('selftest-kept', sentences.join(' '));
}

// The newest self-test GET /device lists (kept or pending, another client's too), when it is
// newer than the one shown.
function showNewest() {
  const at = (test) => Date.parse(test.at) || 0;
  const tests = [...(device.self_tests || []), ...(device.pending_self_tests || [])];
  const newest = tests.reduce((a, t) => (!a || at(t) > at(a) ? t : a), null);
  if (newest && newest.positive_bias && (!shownTest || at(newest) > at(shownTest))) renderSelfTest(newest);
}

function selfTest() {
  runningHere = true;
  renderVerdict();
  return request('self-test', '/selftest', undefined, (reply) => {
    selfTestKey = reply.at;  // this page's own: no GET /device for it
    renderSelfTest(reply);
    // Kept as the daemon keeps it: pending between sessions, else with the collecting session.
    if (device) {
      const list = reply.session_id ? 'self_tests' : 'pending_self_tests';
      device[list] = [...(device[list] || []), reply];
      renderKept();
    }
  }).finally(() => {
    runningHere = false;
    renderVerdict();
  });
}

// The self-test's readings per axis under both biases, beside the limits it was judged by.
function renderSelfTest(reply) {
  const out = $('selftest-result');
  out.hidden = false;
  shownTest = reply;
  const { low, high, units } = reply.limits;
  renderVerdict();
  const inside = (v, sign) => sign * v >= low && sign * v <= high;
  const rows = ['x', 'y', 'z'].map((axis) => {
    const p = reply.positive_bias[axis];
    const n = reply.negative_bias[axis];
    return `<tr><th scope="row">${axis}</th>` +
           `<td id="selftest-pos-${axis}" data-inside="${inside(p, 1)}">${p}${inside(p, 1) ? '' : ' ✗'}</td>` +
           `<td id="selftest-neg-${axis}" data-inside="${inside(n, -1)}">${n}${inside(n, -1) ? '' : ' ✗'}</td></tr>`;
  }).join('');
  $('selftest-table').innerHTML =
      `<caption>readings in ${escapeHtml(units)} at gain code ${reply.gain_code}; pass: ${low}..${high} under + bias, ` +
      `−${high}..−${low} under − bias</caption>` +
      `<tr><th scope="col">axis</th><th scope="col">+ bias</th><th scope="col">− bias</th></tr>${rows}`;
  $('selftest-limits').textContent = `Limits: ${reply.limits.source}. Run at ${reply.at}` +
                                     `${reply.session_id ? `, kept with session ${reply.session_id}`
                                                        : ', waiting for the next session'}; ` +
                                     `round trip ${reply.round_trip_ms} ms.`;
  $('selftest-reasons').innerHTML = reply.reasons.map((r) => `<li>${escapeHtml(r)}</li>`).join('');
}

export function wireDevice() {
  $('device-form').addEventListener('submit', keepFocus($('device-apply'), apply));
  $('selftest').addEventListener('click', keepFocus($('selftest'), selfTest));
  renderControls();
}
