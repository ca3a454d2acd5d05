// Requests to the daemon that served the page, with its bearer token (asked for once, kept for
// the tab in sessionStorage), and the error line under the buttons.
import { $ } from './format.js';

const TOKEN_KEY = 'magcal.token';

let token = sessionStorage.getItem(TOKEN_KEY);
let tokenGeneration = 0;  // bumps whenever the token changes, so racing 401s prompt once
let tokenPrompt = null;   // pending promise while the token form is shown

export const tokenPending = () => tokenPrompt !== null;

function askToken(reason) {
  if (tokenPrompt) return tokenPrompt;
  tokenPrompt = new Promise((resolve) => {
    const overlay = $('token-overlay');
    const form = $('token-form');
    const input = $('token');
    $('token-why').textContent = reason;
    overlay.hidden = false;
    document.body.dataset.tokenPrompts = String(Number(document.body.dataset.tokenPrompts || 0) + 1);
    input.value = '';
    input.focus();
    const onSubmit = (event) => {
      event.preventDefault();
      const value = input.value.trim();
      if (!value) return;
      form.removeEventListener('submit', onSubmit);
      token = value;
      tokenGeneration += 1;
      sessionStorage.setItem(TOKEN_KEY, token);
      overlay.hidden = true;
      tokenPrompt = null;
      resolve();
    };
    form.addEventListener('submit', onSubmit);
  });
  return tokenPrompt;
}

// fetch() with the bearer token; on 401 asks for the token (once for all callers) and retries.
export async function api(path, { method = 'GET', body, signal } = {}) {
  for (;;) {
    const generation = tokenGeneration;
    const headers = {};
    if (token) headers.Authorization = `Bearer ${token}`;
    if (body !== undefined) headers['Content-Type'] = 'application/json';
    const response = await fetch(path, {
      method,
      headers,
      body: body === undefined ? undefined : JSON.stringify(body),
      signal,
      cache: 'no-store',
    });
    if (response.status !== 401) return response;
    if (generation === tokenGeneration) {
      await askToken(token ? 'The daemon refused that token; enter it again.'
                           : 'This daemon needs its access token.');
    }
  }
}

// "CODE: message" from {"error": {"code", "message"}}, or the HTTP status.
export async function errorText(response) {
  try {
    const body = await response.json();
    if (body && body.error) return `${body.error.code}: ${body.error.message}`;
  } catch (_) {
    // not JSON: fall through
  }
  return `HTTP ${response.status} ${response.statusText}`;
}

// The error line. An error stays only while it is true: a network error until the daemon is
// reachable again, one given a state until that state changes, and any until the next action
// replaces it (one given no state, as a refusal that describes the state to come, stays so).
let shownError = null;  // {code, state} of the error shown

export function showError(text, code, state) {
  const el = $('error');
  el.textContent = text;
  el.dataset.code = code || '';
  el.hidden = false;
  shownError = { code, state };
}

export function clearError() {
  const el = $('error');
  el.hidden = true;
  el.textContent = '';
  el.dataset.code = '';
  shownError = null;
}

// Called on every status from the daemon: `reconnected` after the stream was down.
export function reviewError(state, reconnected) {
  if (!shownError) return;
  if (shownError.code === 'NETWORK' ? reconnected : shownError.state !== undefined && shownError.state !== state) {
    clearError();
  }
}
