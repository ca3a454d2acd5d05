// The session's samples for the plots, fetched incrementally: GET /samples?from=N sends only
// rows N, N+1, ... and says which session they belong to (X-Magcal-Session) and where the next
// fetch starts (X-Magcal-Samples-Next). So the network and the CSV parsing grow with the new
// samples, not with the session. A reply from another session starts the buffer over.
import { api } from './api.js';
import { setSamples } from './plots.js';

// Fetch period while collecting (each fetch: the new rows only, drawn onto the plots as they
// are); 2 s matches the live fit's period.
const SAMPLES_REFRESH_MS = 2000;

let buffer = new Float64Array(3 * 1024);  // x y z interleaved; grows by doubling
let count = 0;
let sum = [0, 0, 0];  // of the samples held, for their mean
let sessionId = null;  // whose samples the buffer holds
let generation = 0;    // bumped whenever the buffer starts over (the plots redraw from scratch)
let units;             // the samples' unit, from the CSV header ("x_uT,y_uT,z_uT")
let lastFetch = 0;
let inFlight = false;
let again = false;      // a fetch was asked for while one was in flight
let previous = null;    // {sessionId, state} of the last status seen

export function onStatus(status) {
  const session = status.session;
  const key = { sessionId: session ? session.id : null, state: status.state };
  const changed = !previous || previous.sessionId !== key.sessionId || previous.state !== key.state;
  previous = key;
  const due = status.state === 'collecting' && Date.now() - lastFetch >= SAMPLES_REFRESH_MS;
  if (session && session.id !== sessionId) reset(session.id);  // never ask a new session from an old index
  const behind = session && session.id === sessionId && session.samples > count;
  // Fewer than held: a status older than the last fetch (the stream lags it), or a restarted
  // daemon that kept less of its last session on disk. Only the daemon can tell them apart: a
  // fetch from `count` lines up in the first case and makes loadSamples start over in the second.
  const fewer = session && session.id === sessionId && session.samples < count;
  if (session && (changed || due || fewer || (behind && status.state !== 'collecting'))) loadSamples();
}

export async function loadSamples() {
  if (inFlight) {
    again = true;
    return;
  }
  inFlight = true;
  lastFetch = Date.now();
  try {
    for (let tries = 0; tries < 2; tries++) {
      const from = count;
      const response = await api(`/samples?from=${from}`);
      if (response.status === 404) {
        reset(null);
        return;
      }
      if (!response.ok) return;
      const replySession = response.headers.get('X-Magcal-Session');
      const text = await response.text();
      if (replySession !== sessionId) {
        // Another session: these rows are from its index `from`; start over from 0.
        reset(replySession);
        if (from !== 0) continue;
      }
      const added = append(text);
      const next = Number(response.headers.get('X-Magcal-Samples-Next'));
      if (Number.isFinite(next) && next !== from + added) {
        reset(replySession, true);  // the rows do not line up with what is held: start over
        continue;
      }
      break;
    }
    setSamples(buffer, count, generation, units);
  } catch (_) {
    // try again on the next status tick
  } finally {
    inFlight = false;
    lastFetch = Date.now();
    if (again) {
      again = false;
      loadSamples();
    }
  }
}

// The newest sample held and the mean of all, or null with none; sessionId says whose.
export function latest() {
  if (count === 0) return null;
  const k = 3 * (count - 1);
  return { sessionId, sample: [buffer[k], buffer[k + 1], buffer[k + 2]], mean: sum.map((v) => v / count) };
}

function reset(id, resync = false) {
  if (resync) document.body.dataset.samplesResyncs = String(Number(document.body.dataset.samplesResyncs || 0) + 1);
  sessionId = id;
  generation += 1;
  count = 0;
  sum = [0, 0, 0];
  buffer = new Float64Array(3 * 1024);
  document.body.dataset.samplesSession = id || '';
}

// CSV "x,y,z" rows after a comment and a header line (non-numeric lines are skipped); returns the rows added.
function append(text) {
  const before = count;
  const lines = text.split('\n');
  if (3 * (count + lines.length) > buffer.length) {
    let size = buffer.length;
    while (size < 3 * (count + lines.length)) size *= 2;
    const grown = new Float64Array(size);
    grown.set(buffer.subarray(0, 3 * count));
    buffer = grown;
  }
  // The header follows the "# chip: ..." line.
  const header = /^x_([A-Za-z]+),/.exec(lines.find((line) => !line.startsWith('#')) || '');
  if (header) units = header[1];
  for (const line of lines) {
    const fields = line.split(',');
    if (fields.length < 3 || fields[0].trim() === '') continue;
    const x = Number(fields[0]);
    const y = Number(fields[1]);
    const z = Number(fields[2]);
    if (!Number.isFinite(x) || !Number.isFinite(y) || !Number.isFinite(z)) continue;
    buffer[3 * count] = x;
    buffer[3 * count + 1] = y;
    buffer[3 * count + 2] = z;
    sum[0] += x;
    sum[1] += y;
    sum[2] += z;
    count += 1;
  }
  return count - before;
}
