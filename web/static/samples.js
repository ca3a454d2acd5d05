// The session's samples for the plots, fetched from /samples when the session or its state
// changes, and every few seconds while collecting.
import { api } from './api.js';
import { setSamples } from './plots.js';

const SAMPLES_REFRESH_MS = 3000;  // /samples refetch period while collecting

let lastFetch = 0;
let inFlight = false;
let previous = null;  // {sessionId, state} of the last status seen

export function onStatus(status) {
  const session = status.session;
  const key = { sessionId: session ? session.id : null, state: status.state };
  const changed = !previous || previous.sessionId !== key.sessionId || previous.state !== key.state;
  previous = key;
  const due = status.state === 'collecting' && Date.now() - lastFetch >= SAMPLES_REFRESH_MS;
  if (session && (changed || due)) loadSamples();
}

export async function loadSamples() {
  if (inFlight) return;
  inFlight = true;
  lastFetch = Date.now();
  try {
    const response = await api('/samples');
    if (response.status === 404) {
      setSamples(new Float64Array(0), 0);
      return;
    }
    if (!response.ok) return;
    const [values, count] = parseCsv(await response.text());
    setSamples(values, count);
  } catch (_) {
    // try again on the next status tick
  } finally {
    inFlight = false;
    lastFetch = Date.now();
  }
}

// CSV "x,y,z" with a header line; non-numeric lines are skipped.
function parseCsv(text) {
  const lines = text.split('\n');
  const values = new Float64Array(lines.length * 3);
  let count = 0;
  for (const line of lines) {
    const fields = line.split(',');
    if (fields.length < 3) continue;
    const x = Number(fields[0]);
    const y = Number(fields[1]);
    const z = Number(fields[2]);
    if (!Number.isFinite(x) || !Number.isFinite(y) || !Number.isFinite(z) || fields[0].trim() === '') continue;
    values[3 * count] = x;
    values[3 * count + 1] = y;
    values[3 * count + 2] = z;
    count += 1;
  }
  return [values, count];
}
