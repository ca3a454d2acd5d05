// The live status stream: reads /events as a stream (so the Authorization header can be sent,
// which EventSource cannot), hands each status on, and says whether the daemon is reachable.
// A stream that ends, errs or falls silent marks the daemon unreachable at once; retries back
// off (0.5 s doubling to 5 s, with a little jitter so several pages do not retry in step).
// A daemon that refuses the stream because too many are open (503 TOO_MANY_STREAMS) is
// reachable: the page reads /status once per retry meanwhile, so it stays usable, and tries the
// stream again after the reply's Retry-After.
import { api, errorText, tokenPending } from './api.js';
import { sleep } from './format.js';

const EVENTS_SILENCE_MS = 3000;  // /events sends every 250 ms; this long without data = dead
const RETRY_FIRST_MS = 500;
const RETRY_MAX_MS = 5000;
const RETRY_JITTER = 0.1;  // ± fraction of each wait

// onStatus(status): every status event (or /status reply while the streams are full).
// onConnection({state, since, retryAt, message}): state 'live', 'full' (too many streams; message:
// the daemon's, naming the limit) or 'down' (since: Date the stream was lost); retryAt: Date of
// the next try.
export async function runEvents(onStatus, onConnection) {
  let retryMs = RETRY_FIRST_MS;
  let downSince = null;
  let attempts = 0;
  let wasFull = false;  // the last attempt was refused for the stream limit, /status answered
  for (;;) {
    const controller = new AbortController();
    let watchdog = 0;
    const kick = () => {
      clearTimeout(watchdog);
      watchdog = setTimeout(function check() {
        if (tokenPending()) watchdog = setTimeout(check, EVENTS_SILENCE_MS);
        else controller.abort();
      }, EVENTS_SILENCE_MS);
    };
    let announced = false;  // onConnection('live') said for this connection
    let full = null;  // {message, retryMs} when the daemon refused the stream for the limit
    let statusRead = false;  // ...and answered /status instead
    attempts += 1;
    document.body.dataset.streamAttempts = String(attempts);
    try {
      kick();
      const response = await api('/events', { signal: controller.signal });
      if (response.status === 503) full = await streamsFull(response);
      if (full) {
        const reply = await api('/status', { signal: controller.signal });
        if (!reply.ok) throw new Error(await errorText(reply));
        const status = await reply.json();
        statusRead = true;
        wasFull = true;
        onStatus(status);
        throw new Error(full.message);
      }
      if (!response.ok || !response.body) throw new Error(await errorText(response));
      const reader = response.body.getReader();
      const decoder = new TextDecoder();
      let buffer = '';
      for (;;) {
        const { value, done } = await reader.read();
        if (done) break;
        kick();
        buffer += decoder.decode(value, { stream: true }).replace(/\r\n/g, '\n');
        let end;
        while ((end = buffer.indexOf('\n\n')) >= 0) {
          const status = parseStatusEvent(buffer.slice(0, end));
          buffer = buffer.slice(end + 2);
          if (!status) continue;
          if (!announced) {
            announced = true;
            const reconnected = downSince !== null || wasFull;
            downSince = null;
            wasFull = false;
            retryMs = RETRY_FIRST_MS;
            onConnection({ state: 'live', reconnected });
          }
          onStatus(status);
        }
      }
    } catch (error) {
      document.body.dataset.streamError = String(error && error.message ? error.message : error);
    }
    clearTimeout(watchdog);
    controller.abort();
    if (full && statusRead) {
      // Answered, only not streamed: no back-off, the daemon said when to come back.
      const wait = full.retryMs * (1 + RETRY_JITTER * (2 * Math.random() - 1));
      downSince = null;
      retryMs = RETRY_FIRST_MS;
      onConnection({ state: 'full', message: full.message, retryAt: new Date(Date.now() + wait) });
      await sleep(wait);
      continue;
    }
    wasFull = false;
    if (downSince === null) downSince = new Date();
    const wait = retryMs * (1 + RETRY_JITTER * (2 * Math.random() - 1));
    onConnection({ state: 'down', since: downSince, retryAt: new Date(Date.now() + wait) });
    await sleep(wait);
    retryMs = Math.min(RETRY_MAX_MS, retryMs * 2);
  }
}

// {message, retryMs} of a 503 TOO_MANY_STREAMS (the daemon's message names the limit), or null
// for any other 503 (busy: treated as any failure).
async function streamsFull(response) {
  let body = null;
  try {
    body = await response.clone().json();
  } catch (_) {
    return null;
  }
  if (!body || !body.error || body.error.code !== 'TOO_MANY_STREAMS') return null;
  const after = Number(response.headers.get('Retry-After'));
  return { message: String(body.error.message || 'too many /events streams'),
           retryMs: Number.isFinite(after) && after > 0 ? after * 1000 : RETRY_MAX_MS };
}

// The status JSON of one SSE block, or null (comments, other events, bad JSON).
function parseStatusEvent(block) {
  let name = 'message';
  const data = [];
  for (const line of block.split('\n')) {
    if (line.startsWith(':')) continue;  // SSE comment / keep-alive
    const colon = line.indexOf(':');
    const field = colon < 0 ? line : line.slice(0, colon);
    let value = colon < 0 ? '' : line.slice(colon + 1);
    if (value.startsWith(' ')) value = value.slice(1);
    if (field === 'event') name = value;
    else if (field === 'data') data.push(value);
  }
  if (name !== 'status' || data.length === 0) return null;
  try {
    return JSON.parse(data.join('\n'));
  } catch (error) {
    document.body.dataset.streamError = `bad status event: ${error.message}`;
    return null;
  }
}
