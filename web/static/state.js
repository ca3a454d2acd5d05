// What the page says about the daemon and its session: the state, the device, the counters, the
// connection, and which buttons may be pressed. While the daemon is unreachable nothing here may
// look live: every live figure is marked stale (greyed, data-stale), the device is unknown, the
// banner says since when, and the buttons are disabled.
import { $, clockTime, escapeHtml, setText, unitName, unitSpellings } from './format.js';
import { stopReasonWords } from './stop_reasons.js';

export function wireCounters() {
  $('counters').parentElement.addEventListener('toggle', () => renderCounters(lastCounters));
}

export function renderStatus(status) {
  setText('version', status.version ? `v${status.version}` : '');
  renderDevice(status.device || {});
  const session = status.session;
  setText('state', status.state || '—');
  setText('session-id', session ? `${session.id}${session.label ? ` (${session.label})` : ''}` : '—');
  setText('samples', session ? String(session.samples) : '—');
  setText('rate', session && typeof session.rate_hz === 'number' ? session.rate_hz.toFixed(1) : '—');
  setText('stop-reason', session && session.stop_reason ? stopReasonWords(session.stop_reason) : '—');
  renderCounters(status.counters || {});
  renderUnitChoice(status.units);
}

// The fit-units choice: the daemon's own unit (/status units) first, by name, then every unit.
function renderUnitChoice(units) {
  const select = $('units');
  if (select.options.length === 1) {
    for (const spelling of unitSpellings()) select.add(new Option(unitName(spelling), spelling));
  }
  const label = units ? `daemon's (${unitName(units)})` : "daemon's";
  if (select.options[0].text !== label) select.options[0].text = label;
}

// A bridge that answers (heartbeats, protocol/FORMAT.md) while no sensor does, in the device
// panel's words for the self-test's NO_SENSOR too.
export const NO_SENSOR = { gone: 'The bridge answers but no sensor does', act: 'check the sensor\'s wiring' };

// The device as the page speaks of it: connected ('true'), open but sending no samples ('stale':
// `why` says which of silent, no sensor or every line refused), or not connected ('false'), with
// the badge's words, and while no sample comes what the operator sees (`gone`, in the daemon's
// words when /status device.error has them), what to do about it (`act`) and, short, why the
// sensor's direction is not current (`short`). The badge, the guidance and the live fit read it
// from here. `sensor` is read before `stale`: a bridge sending heartbeats is not silent, stale or not.
export function deviceCondition(device) {
  const d = device || {};
  if (!d.connected) {
    return { state: 'false', why: 'disconnected', badge: `device disconnected${d.error ? `: ${d.error}` : ''}`,
             gone: `The device is disconnected${d.error ? ` (${d.error})` : ''}`, act: 'replug it',
             short: 'the device is disconnected' };
  }
  if (d.sensor === 'none') {
    return { state: 'stale', why: 'no-sensor', badge: `device ${d.path || '?'}: no sensor`, ...NO_SENSOR,
             short: 'no sensor answers' };
  }
  // Connected with an error: lines come and are refused (another sketch's lines, the wrong
  // --format, MotionCal's lines under --units counts), so replugging changes nothing.
  if (d.error) {
    return { state: 'stale', why: 'refused', badge: `device ${d.path || '?'}: lines refused`,
             gone: `The device's lines are refused (${d.error})`,
             act: 'check the sketch on the bridge and the --format and --units magcald reads it with',
             short: 'its lines are refused' };
  }
  if (d.stale) {
    return { state: 'stale', why: 'silent', badge: `device stale (${d.path || '?'})`,
             gone: `The device sends nothing (${d.path || '?'} is open, no frames come)`, act: 'replug it',
             short: 'the device sends nothing' };
  }
  return { state: 'true', why: '', badge: `device ${d.path || ''}${d.chip ? ` · ${d.chip}` : ''}`, gone: null,
           act: null, short: null };
}

function renderDevice(device) {
  const el = $('device');
  const { state, why, badge: text } = deviceCondition(device);
  el.dataset.connected = state;
  el.dataset.why = why;
  if (el.textContent !== text) el.textContent = text;
  const age = device.last_frame_age_s;
  setText('frame-age', frameAge(age));
}

// The last frame's age as an operator needs it: fresh, or how long ago to a tenth of a second.
// (At 160 Hz the age in ms changes with every status; text that changes four times a second
// costs a layout each time and says nothing more than "fresh".)
const FRESH_S = 0.1;
function frameAge(age) {
  if (typeof age !== 'number' || !Number.isFinite(age)) return '—';
  return age < FRESH_S ? `under ${FRESH_S} s ago` : `${age.toFixed(1)} s ago`;
}

// Rebuilt only while its <details> is open (the counters change with every status; a closed
// list is brought up to date when it is opened).
let lastCounters = {};
function renderCounters(counters) {
  lastCounters = counters;
  const list = $('counters');
  if (!list.parentElement.open) return;
  const html = Object.entries(counters)
                   .map(([name, value]) => `<dt>${escapeHtml(name.replaceAll('_', ' '))}</dt><dd id="counter-${escapeHtml(name)}">${Number(value)}</dd>`)
                   .join('');
  if (list.dataset.html !== html) {
    list.innerHTML = html;
    list.dataset.html = html;
  }
}

let countdown = 0;  // interval updating "retry in N s"
let countdownEnd = 0;  // timeout saying "trying now" once the retry is due

// What the pill says until the next try: the seconds left, then "trying now" while the attempt
// runs (it may hang for seconds on a held network).
function retryWords(retryAt) {
  const seconds = Math.ceil((retryAt - Date.now()) / 1000);
  return seconds > 0 ? `retry in ${seconds} s` : 'trying now';
}

function startCountdown(prefix, retryAt) {
  const tell = () => setText('stream', `${prefix} · ${retryWords(retryAt)}`);
  tell();
  countdown = setInterval(tell, 1000);
  countdownEnd = setTimeout(tell, Math.max(0, retryAt - Date.now()) + 1);
}

// conn: {state: 'live'}, {state: 'full', message, retryAt} (the daemon answers, but refused
// this page a stream: too many are open) or {state: 'down', since: Date, retryAt: Date}.
export function renderConnection(conn) {
  const down = conn.state === 'down';
  document.body.dataset.connection = conn.state;
  for (const el of document.querySelectorAll('.live')) {
    if (down) el.dataset.stale = 'true';
    else delete el.dataset.stale;
  }
  const stream = $('stream');
  const banner = $('conn-banner');
  clearInterval(countdown);
  clearTimeout(countdownEnd);
  if (conn.state === 'live') {
    stream.dataset.state = 'live';
    stream.textContent = 'live';
    banner.hidden = true;
    banner.textContent = '';
    delete banner.dataset.since;
    return;
  }
  if (conn.state === 'full') {
    // Reachable: the figures are /status's, read once per retry, and the buttons work.
    stream.dataset.state = 'full';
    banner.textContent = `Too many pages are open on this daemon (${conn.message}): this one reads ` +
                         'the status every few seconds instead of live, and retries the live stream. Close ' +
                         'another page of it to make room.';
    delete banner.dataset.since;
    banner.hidden = false;
    startCountdown('too many pages', conn.retryAt);
    return;
  }
  stream.dataset.state = 'down';
  // What the daemon last said about the device may no longer be true.
  const device = $('device');
  device.dataset.connected = 'unknown';
  device.dataset.why = '';
  device.textContent = 'device ?';
  setText('frame-age', '—');
  const since = `Daemon unreachable since ${clockTime(conn.since)}`;
  if (banner.hidden || !banner.textContent.startsWith(since)) {
    banner.textContent = `${since}; the figures below are as they were then.`;
  }
  banner.dataset.since = conn.since.toISOString();
  banner.hidden = false;
  startCountdown('unreachable', conn.retryAt);
}

// Buttons that act on the daemon: enabled only while it is reachable, nothing is in flight, and
// the state allows the action.
export function renderButtons(status, reachable, busy) {
  const session = status ? status.session : null;
  const collecting = status && status.state === 'collecting';
  const blocked = !reachable || busy || !status;
  $('start').disabled = blocked || collecting;
  $('stop').disabled = blocked || !collecting;
  $('fit').disabled = blocked || !session;
  $('verify').disabled = blocked || !session || !status.latest_result;
  for (const link of document.querySelectorAll('a.download')) {
    if (blocked) link.setAttribute('aria-disabled', 'true');
    else link.removeAttribute('aria-disabled');
  }
}
