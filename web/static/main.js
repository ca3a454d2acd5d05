// magcal browser page, the entry module: wires the live stream to the modules that show it and
// the buttons to the daemon. Plain DOM and canvas code, no libraries; every request goes to the
// daemon that served the page (CSP 'self').
//   stream.js  /events and whether the daemon is reachable    state.js   status, connection, buttons
//   map.js     the coverage map                               plots.js   Figure 1.1
//   result.js  the result, bound to its session               exports.js downloads
//   samples.js the samples for the plots                      api.js     requests, token, errors
import { api, clearError, errorText, reviewError, showError } from './api.js';
import { $ } from './format.js';
import { drawCoverage, renderCoverage } from './map.js';
import { initPlots } from './plots.js';
import * as result from './result.js';
import * as samples from './samples.js';
import { wireDownloads } from './exports.js';
import { renderButtons, renderConnection, renderStatus } from './state.js';
import { runEvents } from './stream.js';

let lastStatus = null;
let reachable = false;
let busy = false;  // a POST is in flight: buttons stay disabled
let statusCount = 0;
let reconnectedPending = false;  // the next status is the first after the stream came back

function onStatus(status) {
  lastStatus = status;
  statusCount += 1;
  document.body.dataset.statusCount = String(statusCount);
  document.body.dataset.state = status.state || '';
  renderStatus(status);
  renderCoverage(status.session ? status.session.coverage : null);
  renderButtons(status, reachable, busy);
  reviewError(status.state, reconnectedPending);
  reconnectedPending = false;
  result.onStatus(status);
  samples.onStatus(status);
}

function onConnection(conn) {
  reachable = conn.state === 'live';
  if (conn.reconnected) reconnectedPending = true;
  renderConnection(conn);
  renderButtons(lastStatus, reachable, busy);
}

async function post(path, body) {
  busy = true;
  renderButtons(lastStatus, reachable, busy);
  const state = lastStatus ? lastStatus.state : undefined;
  const what = path.slice(1);
  try {
    const response = await api(path, { method: 'POST', body });
    if (!response.ok) {
      const text = await errorText(response);
      showError(`${what}: ${text}`, text.split(':')[0], state);
      return;
    }
    clearError();
    samples.loadSamples();
  } catch (error) {
    showError(`${what}: ${error.message}`, 'NETWORK', state);
  } finally {
    busy = false;
    renderButtons(lastStatus, reachable, busy);
  }
}

// Focus stays where it was: a button disabled while its request runs would otherwise drop the
// focus to the page body.
function keepFocus(button, action) {
  return async (event) => {
    event.preventDefault();
    await action();
    if (document.activeElement === document.body && !button.disabled) button.focus();
  };
}

function wireButtons() {
  $('start-form').addEventListener('submit', keepFocus($('start'), () => {
    const label = $('label').value.trim();
    return post('/start', label ? { label } : {});
  }));
  $('stop').addEventListener('click', keepFocus($('stop'), () => post('/stop', {})));
  $('fit-form').addEventListener('submit', keepFocus($('fit'), () =>
    post('/fit', { model: $('model').value, form: $('form').value })));
  wireDownloads(() => (lastStatus ? lastStatus.state : undefined));
}

wireButtons();
initPlots(drawCoverage);
drawCoverage();
renderButtons(null, false, false);
runEvents(onStatus, onConnection);
