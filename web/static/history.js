// Session history (GET /sessions, newest first): each session's state, samples (with its CSV,
// GET /sessions/{id}/samples) and coverage, and for those with a result its acceptance and
// downloads. Refetched when a session starts, stops or is fitted; in between, the collecting
// session's row follows /status (its samples and coverage). The newest NEWEST_ROWS are
// shown, and a button shows all of them once asked (a station keeps hundreds).
import { api } from './api.js';
import { acceptanceBadge, acceptanceChecks } from './acceptance.js';
import { $, escapeHtml } from './format.js';
import { stopReasonWords } from './stop_reasons.js';

const NEWEST_ROWS = 20;

let key = '';
let sessionsNow = [];
let showAll = false;

export function wireHistory() {
  $('history-all').addEventListener('click', () => {
    showAll = true;
    render(sessionsNow);
  });
}

export function onStatus(status) {
  const session = status.session;
  const next = `${session ? `${session.id} ${session.state}` : ''} ${status.latest_result ? status.latest_result.result_seq : ''}`;
  if (next === key) {
    follow(session);
    return;
  }
  key = next;
  load();
}

// The collecting session's row brought to /status's samples and coverage, in place: the list
// is not refetched for a count that changes with every status.
function follow(session) {
  if (!session || session.state !== 'collecting') return;
  const listed = sessionsNow.find((s) => s.id === session.id);
  if (!listed) return;
  listed.samples = session.samples;
  listed.coverage = session.coverage;
  const row = [...$('history').querySelectorAll('tr[data-session]')].find((tr) => tr.dataset.session === session.id);
  if (!row) return;
  const count = row.querySelector('[data-col="samples"]');
  const coverage = row.querySelector('[data-col="coverage"]');
  if (count && count.textContent !== samplesText(listed)) count.textContent = samplesText(listed);
  if (coverage && coverage.textContent !== coverageText(listed)) coverage.textContent = coverageText(listed);
}

const samplesText = (s) => String(Number(s.samples));
// The session's coverage as the daemon has it (one fit's), and said when it is only the estimate.
const coverageText = (s) => {
  if (!s.coverage || typeof s.coverage.fraction !== 'number') return '—';
  const estimate = s.coverage.source === 'estimate' ? ' (estimate)' : '';
  return `${(100 * s.coverage.fraction).toFixed(0)} %${estimate}`;
};

async function load() {
  try {
    const response = await api('/sessions');
    if (!response.ok) return;
    render((await response.json()).sessions || []);
  } catch (_) {
    // shown again at the next change
  }
}

function render(sessions) {
  sessionsNow = sessions;
  const shown = showAll ? sessions : sessions.slice(0, NEWEST_ROWS);
  const rows = shown.map((s) => {
    const id = escapeHtml(s.id);
    const links = s.has_result
      ? ['json', 'c', 'ardupilot', 'px4'].map((f) =>
        `<a class="download" href="/sessions/${id}/result" data-format="${f}" data-session="${id}">${f === 'json' ? 'JSON' : f === 'c' ? 'C' : f === 'ardupilot' ? 'ArduPilot' : 'PX4'}</a>`).join(' ')
      : 'no result';
    return `<tr data-session="${id}"><td>${id}${s.label ? ` <span class="muted">${escapeHtml(s.label)}</span>` : ''}</td>` +
           `<td>${escapeHtml(s.state)}${s.stop_reason ? `: ${escapeHtml(stopReasonWords(s.stop_reason))}` : ''}</td>` +
           `<td><span data-col="samples">${samplesText(s)}</span> <a class="download" href="/sessions/${id}/samples" data-format="samples" data-session="${id}">CSV</a></td>` +
           `<td data-col="coverage">${coverageText(s)}</td><td>${acceptance(s)}</td><td>${links}</td></tr>`;
  }).join('');
  $('history').innerHTML = '<tr><th scope="col">session</th><th scope="col">state</th><th scope="col">samples</th>' +
                           '<th scope="col">coverage</th><th scope="col">acceptance</th>' +
                           `<th scope="col">result</th></tr>${rows}`;
  const count = sessions.length === 1 ? '1 session' : `${sessions.length} sessions`;
  $('history-count').textContent = shown.length < sessions.length
    ? `the newest ${shown.length} of ${count}` : count;
  $('history-all').hidden = shown.length === sessions.length;
  $('history-all').textContent = `show all (${sessions.length})`;
}

// The latest fit's acceptance (the session's result_acceptance) with its failing checks.
function acceptance(s) {
  if (!s.has_result) return '—';
  return acceptanceBadge(s.result_acceptance, 'not judged') + acceptanceChecks(s.result_acceptance, true);
}
