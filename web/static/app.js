// magcal browser page: live status from /events, session buttons, the fit result and the
// thesis's Figure 1.1 (raw and calibrated samples, 3-D and three projections). Plain DOM and
// canvas code, no libraries; every request goes to the daemon that served the page.
'use strict';

(() => {
  const TOKEN_KEY = 'magcal.token';
  const SAMPLES_REFRESH_MS = 3000;  // /samples refetch period while collecting
  const EVENTS_SILENCE_MS = 3000;   // /events sends every 250 ms; this long without data = dead
  const RECONNECT_MS = 1000;
  const BANDS = 10;    // coverage: bands of equal height in z (equal area, Archimedes)...
  const SECTORS = 10;  // ...each split into sectors of longitude; same rule as fit.hpp

  const query = new URLSearchParams(location.search);
  // Drawing cap: large sessions are thinned for drawing only (the fit always uses every sample).
  const PLOT_CAP = parseCap(query.get('max_points'), 4000);

  const $ = (id) => document.getElementById(id);

  function parseCap(text, fallback) {
    const n = Number.parseInt(text ?? '', 10);
    return Number.isFinite(n) && n >= 1 ? Math.min(n, 1000000) : fallback;
  }

  function sleep(ms) {
    return new Promise((resolve) => setTimeout(resolve, ms));
  }

  // ---------------------------------------------------------------- requests and the token

  let token = sessionStorage.getItem(TOKEN_KEY);
  let tokenGeneration = 0;  // bumps whenever the token changes, so racing 401s prompt once
  let tokenPrompt = null;   // pending promise while the token form is shown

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
  async function api(path, { method = 'GET', body, signal } = {}) {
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
  async function errorText(response) {
    try {
      const body = await response.json();
      if (body && body.error) return `${body.error.code}: ${body.error.message}`;
    } catch (_) {
      // not JSON: fall through
    }
    return `HTTP ${response.status} ${response.statusText}`;
  }

  function showError(text, code) {
    const el = $('error');
    el.textContent = text;
    el.dataset.code = code || '';
    el.hidden = false;
  }

  function clearError() {
    const el = $('error');
    el.hidden = true;
    el.textContent = '';
    el.dataset.code = '';
  }

  // ---------------------------------------------------------------- formatting

  // Six significant digits (three for ± values): the test compares these strings with /result.
  function fmt(value, digits = 6) {
    if (typeof value !== 'number' || !Number.isFinite(value)) return '—';
    if (value === 0) return '0';
    const magnitude = Math.abs(value);
    if (magnitude >= 1e-3 && magnitude < 1e6) return value.toPrecision(digits);
    return value.toExponential(digits - 1);
  }

  function setText(id, text) {
    const el = $(id);
    if (el && el.textContent !== text) el.textContent = text;
  }

  function escapeHtml(text) {
    return String(text).replace(/[&<>"']/g, (c) => `&#${c.charCodeAt(0)};`);
  }

  // First defined value among the dotted paths (tolerates small differences in the JSON).
  function pick(object, ...paths) {
    for (const path of paths) {
      let node = object;
      for (const key of path.split('.')) {
        node = node == null ? undefined : node[key];
      }
      if (node !== undefined && node !== null) return node;
    }
    return undefined;
  }

  // ---------------------------------------------------------------- live status

  let lastStatus = null;
  let lastResultSeq = null;
  let lastSamplesFetch = 0;
  let statusCount = 0;
  let busy = false;  // a POST is in flight: buttons stay disabled

  function setStream(state, text) {
    const el = $('stream');
    el.dataset.state = state;
    el.textContent = text;
  }

  function onStatus(status) {
    const previous = lastStatus;
    lastStatus = status;
    statusCount += 1;
    document.body.dataset.statusCount = String(statusCount);
    document.body.dataset.state = status.state || '';

    setText('version', status.version ? `v${status.version}` : '');
    renderDevice(status.device || {});

    const session = status.session;
    setText('state', status.state || '—');
    setText('session-id', session ? `${session.id}${session.label ? ` (${session.label})` : ''}` : '—');
    setText('samples', session ? String(session.samples) : '—');
    setText('rate', session && typeof session.rate_hz === 'number' ? session.rate_hz.toFixed(1) : '—');
    setText('stop-reason', session && session.stop_reason ? session.stop_reason : '—');
    renderCounters(status.counters || {});
    renderCoverage(session ? session.coverage : null);

    const collecting = status.state === 'collecting';
    $('start').disabled = collecting || busy;
    $('stop').disabled = !collecting || busy;
    $('fit').disabled = !session || busy;

    const latest = status.latest_result;
    const seq = latest ? latest.result_seq : null;
    if (seq !== lastResultSeq) {
      lastResultSeq = seq;
      if (latest) loadResult();
    }

    const sessionChanged = !previous || (previous.session ? previous.session.id : null) !==
                                            (session ? session.id : null);
    const stateChanged = !previous || previous.state !== status.state;
    const due = collecting && Date.now() - lastSamplesFetch >= SAMPLES_REFRESH_MS;
    if (session && (sessionChanged || stateChanged || due)) loadSamples();
  }

  function renderDevice(device) {
    const el = $('device');
    let state;
    let text;
    if (!device.connected) {
      state = 'false';
      text = `device disconnected${device.error ? `: ${device.error}` : ''}`;
    } else if (device.stale) {
      state = 'stale';
      text = `device stale (${device.path || '?'})`;
    } else {
      state = 'true';
      text = `device ${device.path || ''}${device.chip ? ` · ${device.chip}` : ''}`;
    }
    el.dataset.connected = state;
    if (el.textContent !== text) el.textContent = text;
    const age = device.last_frame_age_s;
    setText('frame-age', typeof age === 'number' ? `${(age * 1000).toFixed(0)} ms ago` : '—');
  }

  function renderCounters(counters) {
    const list = $('counters');
    const html = Object.entries(counters)
                     .map(([name, value]) => `<dt>${escapeHtml(name.replaceAll('_', ' '))}</dt><dd id="counter-${escapeHtml(name)}">${Number(value)}</dd>`)
                     .join('');
    if (list.dataset.html !== html) {
      list.innerHTML = html;
      list.dataset.html = html;
    }
  }

  // Reads /events as a stream (so the Authorization header can be sent, which EventSource
  // cannot) and reconnects whenever it ends, errs or falls silent.
  async function runEvents() {
    for (;;) {
      const controller = new AbortController();
      let watchdog = 0;
      const kick = () => {
        clearTimeout(watchdog);
        watchdog = setTimeout(function check() {
          if (tokenPrompt) watchdog = setTimeout(check, EVENTS_SILENCE_MS);
          else controller.abort();
        }, EVENTS_SILENCE_MS);
      };
      try {
        kick();
        const response = await api('/events', { signal: controller.signal });
        if (!response.ok || !response.body) throw new Error(await errorText(response));
        setStream('live', 'live');
        const reader = response.body.getReader();
        const decoder = new TextDecoder();
        let buffer = '';
        for (;;) {
          const { value, done } = await reader.read();
          if (done) break;
          kick();
          buffer += decoder.decode(value, { stream: true });
          buffer = buffer.replace(/\r\n/g, '\n');
          let end;
          while ((end = buffer.indexOf('\n\n')) >= 0) {
            handleEventBlock(buffer.slice(0, end));
            buffer = buffer.slice(end + 2);
          }
        }
      } catch (error) {
        document.body.dataset.streamError = String(error && error.message ? error.message : error);
      }
      clearTimeout(watchdog);
      controller.abort();
      setStream('reconnecting', 'reconnecting…');
      await sleep(RECONNECT_MS);
      await pollStatusOnce();  // keep the page current while the stream is down
    }
  }

  function handleEventBlock(block) {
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
    if (name !== 'status' || data.length === 0) return;
    try {
      onStatus(JSON.parse(data.join('\n')));
    } catch (error) {
      document.body.dataset.streamError = `bad status event: ${error.message}`;
    }
  }

  async function pollStatusOnce() {
    try {
      const response = await api('/status');
      if (response.ok) onStatus(await response.json());
    } catch (_) {
      // the daemon is unreachable; the next reconnect tries again
    }
  }

  // ---------------------------------------------------------------- buttons

  async function post(path, body, onOk) {
    busy = true;
    for (const id of ['start', 'stop', 'fit']) $(id).disabled = true;
    try {
      const response = await api(path, { method: 'POST', body });
      if (!response.ok) {
        const text = await errorText(response);
        showError(`${path.slice(1)}: ${text}`, text.split(':')[0]);
        return;
      }
      clearError();
      if (onOk) onOk(await response.json());
    } catch (error) {
      showError(`${path.slice(1)}: ${error.message}`, 'NETWORK');
    } finally {
      busy = false;
      if (lastStatus) onStatus(lastStatus);
      pollStatusOnce();
    }
  }

  function wireButtons() {
    $('start-form').addEventListener('submit', (event) => {
      event.preventDefault();
      const label = $('label').value.trim();
      post('/start', label ? { label } : {}, () => loadSamples());
    });
    $('stop').addEventListener('click', () => post('/stop', {}, () => loadSamples()));
    $('fit-form').addEventListener('submit', (event) => {
      event.preventDefault();
      post('/fit', { model: $('model').value, form: $('form').value }, (result) => {
        renderResult(result);
        loadSamples();
      });
    });
    for (const link of document.querySelectorAll('a.download')) {
      link.addEventListener('click', (event) => {
        event.preventDefault();
        download(link.getAttribute('href'), link.dataset.format);
      });
    }
  }

  // Fetches an export with the token, then saves it from a blob (a plain link could not send
  // the Authorization header).
  async function download(path, format) {
    try {
      const response = await api(path);
      if (!response.ok) {
        showError(`download: ${await errorText(response)}`, 'DOWNLOAD');
        return;
      }
      const blob = await response.blob();
      const id = resultSessionId();
      const stem = `magcal${id ? `-${id}` : ''}`;
      const names = {
        json: `${stem}.json`,
        c: `${stem}.h`,
        ardupilot: `${stem}-ardupilot.parm`,
        px4: `${stem}-px4.params`,
      };
      const url = URL.createObjectURL(blob);
      const anchor = document.createElement('a');
      anchor.href = url;
      anchor.download = names[format] || `${stem}.txt`;
      document.body.append(anchor);
      anchor.click();
      anchor.remove();
      setTimeout(() => URL.revokeObjectURL(url), 10000);
    } catch (error) {
      showError(`download: ${error.message}`, 'NETWORK');
    }
  }

  // ---------------------------------------------------------------- coverage map

  let coverageHit = '';

  function renderCoverage(coverage) {
    const hit = coverage && typeof coverage.hit === 'string' ? coverage.hit : '';
    const total = coverage ? coverage.regions_total || BANDS * SECTORS : BANDS * SECTORS;
    const count = coverage ? coverage.regions_hit || 0 : 0;
    const fraction = coverage ? coverage.fraction || 0 : 0;
    const canvas = $('coverage');
    canvas.dataset.hit = String(count);
    canvas.dataset.total = String(total);
    canvas.setAttribute('aria-label', `coverage map: ${count} of ${total} regions seen`);
    setText('coverage-pct', `${(fraction * 100).toFixed(0)} %`);
    $('coverage-bar').style.width = `${(fraction * 100).toFixed(1)}%`;
    if (hit !== coverageHit) {
      coverageHit = hit;
      drawCoverage();
    }
  }

  // Lambert cylindrical equal-area map: x = longitude (atan2(y, x) from -pi), y = z. The
  // regions are equal-height z bands times equal longitude sectors, so on this map they are
  // equal rectangles; band 0 (z = -1) at the bottom.
  function drawCoverage() {
    const canvas = $('coverage');
    const ctx = prepare(canvas);
    if (!ctx) return;
    const { width, height } = canvas.logical;
    const left = 34;
    const bottom = 20;
    const top = 6;
    const right = 18;
    const cellW = (width - left - right) / SECTORS;
    const cellH = (height - top - bottom) / BANDS;
    canvas.dataset.grid = [left, top, cellW, cellH].join(',');  // cell layout, CSS px (for tests)
    const style = getComputedStyle(document.documentElement);
    const lit = style.getPropertyValue('--lit').trim() || '#2da44e';
    const unlit = style.getPropertyValue('--unlit').trim() || '#e7eaf0';
    for (let band = 0; band < BANDS; band++) {
      for (let sector = 0; sector < SECTORS; sector++) {
        const region = band * SECTORS + sector;
        ctx.fillStyle = coverageHit[region] === '1' ? lit : unlit;
        const x = left + sector * cellW;
        const y = top + (BANDS - 1 - band) * cellH;
        ctx.fillRect(x + 1, y + 1, cellW - 2, cellH - 2);
      }
    }
    ctx.fillStyle = '#667085';
    ctx.font = '11px system-ui, sans-serif';
    ctx.textAlign = 'right';
    ctx.textBaseline = 'middle';
    for (const [z, label] of [[1, 'z +1'], [0, '0'], [-1, '−1']]) {
      ctx.fillText(label, left - 4, top + (1 - z) / 2 * (height - top - bottom));
    }
    ctx.textBaseline = 'top';
    ctx.textAlign = 'center';
    for (const [lon, label] of [[-180, '−180°'], [-90, '−90°'], [0, '0°'], [90, '90°'], [180, '180°']]) {
      ctx.fillText(label, left + (lon + 180) / 360 * (width - left - right), height - bottom + 4);
    }
  }

  // ---------------------------------------------------------------- the result

  let currentResult = null;

  // /result does not name its session; /status's latest_result does.
  function resultSessionId() {
    const fromResult = currentResult ? pick(currentResult, 'session_id', 'session.id') : null;
    return fromResult || pick(lastStatus || {}, 'latest_result.session_id') || null;
  }

  async function loadResult() {
    try {
      const response = await api('/result');
      if (response.status === 404) return;
      if (!response.ok) {
        showError(`result: ${await errorText(response)}`, 'RESULT');
        return;
      }
      renderResult(await response.json());
    } catch (error) {
      showError(`result: ${error.message}`, 'NETWORK');
    }
  }

  // The result JSON's fields (report/README.md): calibration.{K, b, K_stddev, b_stddev},
  // verification and uncalibrated sphere fits, noise, coverage, samples, quality.
  function resultParts(result) {
    return {
      K: pick(result, 'calibration.K', 'K'),
      b: pick(result, 'calibration.b', 'b'),
      K_stddev: pick(result, 'calibration.K_stddev', 'K_stddev'),
      b_stddev: pick(result, 'calibration.b_stddev', 'b_stddev'),
      target: pick(result, 'calibration.target_field', 'target_field') ?? 1,
    };
  }

  function renderResult(result) {
    currentResult = result;
    const parts = resultParts(result);
    const verdict = pick(result, 'quality.verdict', 'verdict') || 'unknown';
    const badge = $('verdict');
    badge.textContent = verdict;
    badge.dataset.verdict = verdict;
    $('result').hidden = false;

    const model = pick(result, 'calibration.model', 'model');
    const form = pick(result, 'calibration.form', 'form');
    const session = resultSessionId();
    const fitted = pick(result, 'fitted_at') || pick(lastStatus || {}, 'latest_result.fitted_at');
    setText('result-meta', [model && `model ${model}`, form && `form ${form}`,
                            session && `session ${session}`, fitted && `fitted ${fitted}`]
                               .filter(Boolean).join(' · '));

    const issues = pick(result, 'quality.issues', 'issues') || [];
    $('issues').innerHTML = '';
    for (const issue of issues) {
      const li = document.createElement('li');
      li.dataset.code = issue.code;
      li.append(`${issue.message} `);
      const code = document.createElement('code');
      code.textContent = issue.code;
      li.append(code);
      $('issues').append(li);
    }

    const K = parts.K || [];
    const Ksd = parts.K_stddev || [];
    let rows = '';
    for (let i = 0; i < 3; i++) {
      rows += '<tr>';
      for (let j = 0; j < 3; j++) {
        rows += `<td><span id="K-${i}-${j}">${fmt(K[i] && K[i][j])}</span>` +
                `<span class="sd">± <span id="K_stddev-${i}-${j}">${fmt(Ksd[i] && Ksd[i][j], 3)}</span></span></td>`;
      }
      rows += '</tr>';
    }
    $('K').innerHTML = rows;
    const b = parts.b || [];
    const bsd = parts.b_stddev || [];
    rows = '';
    for (let i = 0; i < 3; i++) {
      rows += `<tr><td>${'xyz'[i]}</td><td><span id="b-${i}">${fmt(b[i])}</span>` +
              `<span class="sd">± <span id="b_stddev-${i}">${fmt(bsd[i], 3)}</span></span></td></tr>`;
    }
    $('b').innerHTML = rows;

    renderSphere('verification', pick(result, 'verification') || {});
    renderSphere('uncalibrated', pick(result, 'uncalibrated') || {});

    const facts = [
      ['units', 'result-units', pick(result, 'units')],
      ['noise σ', 'noise-sigma', pick(result, 'noise.sigma', 'noise.noise_sigma', 'noise_sigma')],
      ['field radius', 'field-radius', pick(result, 'calibration.field_radius', 'field_radius')],
      ['target field', 'target-field', parts.target],
      ['coverage', 'result-coverage', pick(result, 'coverage.fraction')],
      ['regions hit', 'result-regions-hit', pick(result, 'coverage.regions_hit')],
      ['samples', 'samples-total', pick(result, 'samples.total', 'samples_total')],
      ['used', 'samples-used', pick(result, 'samples.used', 'samples_used')],
      ['outliers', 'samples-outliers', pick(result, 'samples.outliers', 'outliers')],
    ];
    $('data-facts').innerHTML = facts
        .filter(([, , value]) => value !== undefined)
        .map(([name, id, value]) => `<dt>${name}</dt><dd id="${id}">${typeof value === 'string' ? escapeHtml(value) : Number.isInteger(value) ? value : fmt(value)}</dd>`)
        .join('');

    setCalibration(parts);
  }

  function renderSphere(prefix, sphere) {
    const center = sphere.center || [];
    $(prefix).innerHTML =
        `<dt>center</dt><dd>(<span id="${prefix}-center-0">${fmt(center[0])}</span>, ` +
        `<span id="${prefix}-center-1">${fmt(center[1])}</span>, ` +
        `<span id="${prefix}-center-2">${fmt(center[2])}</span>)</dd>` +
        `<dt>radius</dt><dd id="${prefix}-radius">${fmt(sphere.radius)}</dd>` +
        `<dt>radius std</dt><dd id="${prefix}-radius_std">${fmt(sphere.radius_std)}</dd>`;
  }

  // ---------------------------------------------------------------- samples and plots

  let raw = new Float64Array(0);  // every sample of the session, x y z interleaved
  let rawCount = 0;
  let calibration = null;  // {K, b, Kinv, target} of the shown result
  let samplesInFlight = false;

  async function loadSamples() {
    if (samplesInFlight) return;
    samplesInFlight = true;
    lastSamplesFetch = Date.now();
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
      samplesInFlight = false;
      lastSamplesFetch = Date.now();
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

  function setSamples(values, count) {
    raw = values;
    rawCount = count;
    $('figure-card').dataset.samples = String(count);
    drawPlots();
  }

  function setCalibration(parts) {
    const K = parts.K;
    const b = parts.b;
    if (!Array.isArray(K) || K.length !== 3 || !Array.isArray(b) || b.length !== 3) {
      calibration = null;
    } else {
      calibration = { K, b, Kinv: inverse3(K), target: Number(parts.target) || 1 };
    }
    drawPlots();
  }

  // Evenly spread indices: exactly min(count, cap) of them, first sample always included.
  function thinnedIndices(count, cap) {
    const shown = Math.min(count, cap);
    const indices = new Uint32Array(shown);
    for (let k = 0; k < shown; k++) indices[k] = Math.floor(k * count / shown);
    return indices;
  }

  function inverse3(m) {
    const [a, b, c] = m[0];
    const [d, e, f] = m[1];
    const [g, h, i] = m[2];
    const A = e * i - f * h;
    const B = -(d * i - f * g);
    const C = d * h - e * g;
    const det = a * A + b * B + c * C;
    if (!Number.isFinite(det) || Math.abs(det) < 1e-300) return null;
    return [
      [A / det, -(b * i - c * h) / det, (b * f - c * e) / det],
      [B / det, (a * i - c * g) / det, -(a * f - c * d) / det],
      [C / det, -(a * h - b * g) / det, (a * e - b * d) / det],
    ];
  }

  // Points drawn by each panel: thinned raw samples, and the same samples calibrated.
  function panelData() {
    const indices = thinnedIndices(rawCount, PLOT_CAP);
    const n = indices.length;
    const rawPts = new Float64Array(3 * n);
    for (let k = 0; k < n; k++) {
      const s = 3 * indices[k];
      rawPts[3 * k] = raw[s];
      rawPts[3 * k + 1] = raw[s + 1];
      rawPts[3 * k + 2] = raw[s + 2];
    }
    let calPts = new Float64Array(0);
    if (calibration) {
      const { K, b } = calibration;
      calPts = new Float64Array(3 * n);
      for (let k = 0; k < n; k++) {
        const dx = rawPts[3 * k] - b[0];
        const dy = rawPts[3 * k + 1] - b[1];
        const dz = rawPts[3 * k + 2] - b[2];
        for (let r = 0; r < 3; r++) calPts[3 * k + r] = K[r][0] * dx + K[r][1] * dy + K[r][2] * dz;
      }
    }
    // Outline shapes: x = center + M u over unit vectors u. Raw: the fitted ellipsoid
    // {m : |K (m - b)| = R}, i.e. m = b + R K^-1 u. Calibrated: the sphere of radius R.
    let rawShape = null;
    let calShape = null;
    if (calibration) {
      const R = calibration.target;
      calShape = { center: [0, 0, 0], M: [[R, 0, 0], [0, R, 0], [0, 0, R]] };
      if (calibration.Kinv) {
        rawShape = { center: calibration.b, M: calibration.Kinv.map((row) => row.map((v) => v * R)) };
      }
    }
    return {
      raw: { pts: rawPts, shape: rawShape, frame: frameOf(rawPts, rawShape) },
      cal: { pts: calPts, shape: calShape, frame: frameOf(calPts, calShape) },
    };
  }

  // Center (per axis) and one half-range for all axes, so projections keep equal scale and
  // the squash of soft iron stays visible.
  function frameOf(pts, shape) {
    const lo = [Infinity, Infinity, Infinity];
    const hi = [-Infinity, -Infinity, -Infinity];
    for (let k = 0; k < pts.length; k += 3) {
      for (let a = 0; a < 3; a++) {
        if (pts[k + a] < lo[a]) lo[a] = pts[k + a];
        if (pts[k + a] > hi[a]) hi[a] = pts[k + a];
      }
    }
    if (shape) {
      for (let a = 0; a < 3; a++) {
        const reach = Math.hypot(shape.M[a][0], shape.M[a][1], shape.M[a][2]);
        lo[a] = Math.min(lo[a], shape.center[a] - reach);
        hi[a] = Math.max(hi[a], shape.center[a] + reach);
      }
    }
    if (!Number.isFinite(lo[0])) return { center: [0, 0, 0], half: 1, origin: true };
    const centerOf = () => [0, 1, 2].map((a) => (lo[a] + hi[a]) / 2);
    const halfOf = () => Math.max(...[0, 1, 2].map((a) => (hi[a] - lo[a]) / 2)) || 1;
    // Keep the origin in view unless it is far away, so the hard-iron offset shows as the
    // distance between the axes' crossing and the middle of the cloud.
    const origin = Math.hypot(...centerOf()) < 3 * halfOf();
    if (origin) {
      for (let a = 0; a < 3; a++) {
        lo[a] = Math.min(lo[a], 0);
        hi[a] = Math.max(hi[a], 0);
      }
    }
    return { center: centerOf(), half: halfOf() * 1.08, origin };
  }

  const view = { yaw: -0.65, pitch: 0.35 };  // shared by both 3-D views, so they turn together
  let plotData = null;

  function drawPlots() {
    plotData = panelData();
    for (const [key, data] of Object.entries(plotData)) {
      draw3d($(`${key}-3d`), data);
      draw2d($(`${key}-xy`), data, 0, 1);
      draw2d($(`${key}-yz`), data, 1, 2);
      draw2d($(`${key}-xz`), data, 0, 2);
    }
    const shown = plotData.raw.pts.length / 3;
    setText('plot-note', rawCount > shown ? `Showing ${shown} of ${rawCount} samples (thinned for drawing).`
                                           : `${rawCount} samples.`);
  }

  function redraw3d() {
    if (!plotData) return;
    draw3d($('raw-3d'), plotData.raw);
    draw3d($('cal-3d'), plotData.cal);
  }

  // Sizes the canvas backing store to its CSS size times the pixel ratio.
  function prepare(canvas) {
    const width = canvas.clientWidth;
    const height = canvas.clientHeight;
    if (!width || !height) return null;
    const ratio = window.devicePixelRatio || 1;
    const pw = Math.round(width * ratio);
    const ph = Math.round(height * ratio);
    if (canvas.width !== pw || canvas.height !== ph) {
      canvas.width = pw;
      canvas.height = ph;
    }
    const ctx = canvas.getContext('2d');
    ctx.setTransform(ratio, 0, 0, ratio, 0, 0);
    ctx.clearRect(0, 0, width, height);
    canvas.logical = { width, height };
    return ctx;
  }

  function emptyNote(ctx, width, height, text) {
    ctx.fillStyle = '#98a2b3';
    ctx.font = '13px system-ui, sans-serif';
    ctx.textAlign = 'center';
    ctx.textBaseline = 'middle';
    ctx.fillText(text, width / 2, height / 2);
  }

  // Orthographic view: turn about z by yaw, then tilt about x by pitch; screen right = x',
  // screen up = z', depth = y'.
  function rotate(x, y, z) {
    const cy = Math.cos(view.yaw);
    const sy = Math.sin(view.yaw);
    const cp = Math.cos(view.pitch);
    const sp = Math.sin(view.pitch);
    const x1 = cy * x - sy * y;
    const y1 = sy * x + cy * y;
    return [x1, cp * y1 - sp * z, sp * y1 + cp * z];
  }

  const DEPTH_SHADES = 8;

  function draw3d(canvas, data) {
    const ctx = prepare(canvas);
    const n = data.pts.length / 3;
    canvas.dataset.points = String(n);
    canvas.dataset.yaw = view.yaw.toFixed(3);
    canvas.dataset.pitch = view.pitch.toFixed(3);
    if (!ctx) return;
    const { width, height } = canvas.logical;
    if (n === 0) {
      emptyNote(ctx, width, height, canvas.id.startsWith('cal') ? 'no fit yet' : 'no samples yet');
      return;
    }
    const { center, half } = data.frame;
    const scale = (Math.min(width, height) / 2 - 14) / (half * 1.05);
    const toScreen = (x, y, z) => {
      const [u, depth, v] = rotate(x - center[0], y - center[1], z - center[2]);
      return [width / 2 + u * scale, height / 2 - v * scale, depth];
    };

    // axes through the origin (or the frame's center when the origin is far), labelled at
    // their positive ends
    ctx.lineWidth = 1;
    ctx.font = '11px system-ui, sans-serif';
    ctx.textAlign = 'center';
    ctx.textBaseline = 'middle';
    const axisColors = ['#c62828', '#1a7f37', '#1f6feb'];
    const through = data.frame.origin ? [0, 0, 0] : center;
    for (let a = 0; a < 3; a++) {
      const end = [...through];
      const start = [...through];
      end[a] = center[a] + half;  // spans the frame, wherever the axes cross
      start[a] = center[a] - half;
      const [x0, y0] = toScreen(...start);
      const [x1, y1] = toScreen(...end);
      ctx.strokeStyle = axisColors[a];
      ctx.globalAlpha = 0.5;
      ctx.beginPath();
      ctx.moveTo(x0, y0);
      ctx.lineTo(x1, y1);
      ctx.stroke();
      ctx.globalAlpha = 1;
      ctx.fillStyle = axisColors[a];
      const clamp = (v, hi) => Math.max(7, Math.min(hi - 7, v));
      ctx.fillText('xyz'[a], clamp(x1 + (x1 - x0) * 0.04, width), clamp(y1 + (y1 - y0) * 0.04, height));
    }

    if (data.shape) drawWireframe(ctx, data.shape, toScreen);

    // points, batched into a few depth shades (near = dark) instead of sorting
    const buckets = Array.from({ length: DEPTH_SHADES }, () => []);
    for (let k = 0; k < n; k++) {
      const [sx, sy, depth] = toScreen(data.pts[3 * k], data.pts[3 * k + 1], data.pts[3 * k + 2]);
      const t = Math.max(0, Math.min(DEPTH_SHADES - 1,
                                     Math.floor((depth / (half * 1.8) + 0.5) * DEPTH_SHADES)));
      buckets[t].push(sx, sy);
    }
    const dot = n > 2000 ? 1.6 : 2.2;
    for (let t = DEPTH_SHADES - 1; t >= 0; t--) {  // far first
      const light = 25 + 45 * t / (DEPTH_SHADES - 1);
      ctx.fillStyle = `hsl(214, 70%, ${light}%)`;
      const bucket = buckets[t];
      for (let k = 0; k < bucket.length; k += 2) {
        ctx.fillRect(bucket[k] - dot / 2, bucket[k + 1] - dot / 2, dot, dot);
      }
    }
  }

  // Three principal circles and a few parallels of x = center + M u.
  function drawWireframe(ctx, shape, toScreen) {
    ctx.strokeStyle = 'rgba(198, 40, 40, 0.45)';
    ctx.lineWidth = 1;
    const steps = 72;
    const ring = (unit) => {
      ctx.beginPath();
      for (let s = 0; s <= steps; s++) {
        const u = unit(2 * Math.PI * s / steps);
        const p = [0, 1, 2].map((r) =>
          shape.center[r] + shape.M[r][0] * u[0] + shape.M[r][1] * u[1] + shape.M[r][2] * u[2]);
        const [x, y] = toScreen(...p);
        if (s === 0) ctx.moveTo(x, y);
        else ctx.lineTo(x, y);
      }
      ctx.stroke();
    };
    for (const zc of [-0.7, 0, 0.7]) {
      const rc = Math.sqrt(1 - zc * zc);
      ring((t) => [rc * Math.cos(t), rc * Math.sin(t), zc]);
    }
    for (const lon of [0, Math.PI / 3, 2 * Math.PI / 3]) {
      ring((t) => [Math.cos(t) * Math.cos(lon), Math.cos(t) * Math.sin(lon), Math.sin(t)]);
    }
  }

  // One projection (axes a, b) with equal scale on both axes, the origin cross, and the fitted
  // outline: the ellipse bounding the projection of x = c + M u, which is c_ab + L (cos t,
  // sin t) with L L^T = P P^T, P the rows a and b of M.
  function draw2d(canvas, data, a, b) {
    const ctx = prepare(canvas);
    const n = data.pts.length / 3;
    canvas.dataset.points = String(n);
    if (!ctx) return;
    const { width, height } = canvas.logical;
    const names = 'XYZ';
    const pad = 14;
    const { center, half } = data.frame;
    const scale = (Math.min(width, height) / 2 - pad) / half;
    const sx = (value) => width / 2 + (value - center[a]) * scale;
    const sy = (value) => height / 2 - (value - center[b]) * scale;

    ctx.fillStyle = '#667085';
    ctx.font = '11px system-ui, sans-serif';
    ctx.textBaseline = 'top';
    ctx.textAlign = 'left';
    ctx.fillText(`${names[a]}${names[b]}`, 4, 3);
    if (n === 0) return;
    ctx.textAlign = 'right';
    ctx.textBaseline = 'bottom';
    ctx.fillText(`±${fmtShort(half)}`, width - 3, height - 2);

    // origin cross: for raw data its distance from the center is the hard-iron offset
    ctx.strokeStyle = '#c0c6d0';
    ctx.lineWidth = 1;
    ctx.beginPath();
    ctx.moveTo(sx(0), 0);
    ctx.lineTo(sx(0), height);
    ctx.moveTo(0, sy(0));
    ctx.lineTo(width, sy(0));
    ctx.stroke();

    ctx.fillStyle = 'rgba(31, 111, 235, 0.55)';
    const dot = n > 2000 ? 1.2 : 1.8;
    for (let k = 0; k < n; k++) {
      ctx.fillRect(sx(data.pts[3 * k + a]) - dot / 2, sy(data.pts[3 * k + b]) - dot / 2, dot, dot);
    }

    if (data.shape) {
      const M = data.shape.M;
      const s11 = M[a][0] ** 2 + M[a][1] ** 2 + M[a][2] ** 2;
      const s12 = M[a][0] * M[b][0] + M[a][1] * M[b][1] + M[a][2] * M[b][2];
      const s22 = M[b][0] ** 2 + M[b][1] ** 2 + M[b][2] ** 2;
      const l11 = Math.sqrt(s11);
      const l21 = l11 > 0 ? s12 / l11 : 0;
      const l22 = Math.sqrt(Math.max(0, s22 - l21 * l21));
      const c = data.shape.center;
      ctx.strokeStyle = 'rgba(198, 40, 40, 0.9)';
      ctx.lineWidth = 1.5;
      ctx.beginPath();
      for (let s = 0; s <= 96; s++) {
        const t = 2 * Math.PI * s / 96;
        const u = l11 * Math.cos(t);
        const v = l21 * Math.cos(t) + l22 * Math.sin(t);
        if (s === 0) ctx.moveTo(sx(c[a] + u), sy(c[b] + v));
        else ctx.lineTo(sx(c[a] + u), sy(c[b] + v));
      }
      ctx.stroke();
    }
  }

  function fmtShort(value) {
    const magnitude = Math.abs(value);
    if (magnitude >= 100) return value.toFixed(0);
    if (magnitude >= 1) return value.toPrecision(3);
    return value.toPrecision(2);
  }

  // Drag (mouse, pen or touch: pointer events) turns both 3-D views.
  function wireRotation() {
    for (const canvas of [$('raw-3d'), $('cal-3d')]) {
      let last = null;
      canvas.addEventListener('pointerdown', (event) => {
        last = [event.clientX, event.clientY];
        canvas.setPointerCapture(event.pointerId);
        event.preventDefault();
      });
      canvas.addEventListener('pointermove', (event) => {
        if (!last) return;
        view.yaw += (event.clientX - last[0]) * 0.01;
        view.pitch = Math.max(-Math.PI / 2, Math.min(Math.PI / 2, view.pitch + (event.clientY - last[1]) * 0.01));
        last = [event.clientX, event.clientY];
        requestRedraw3d();
      });
      const end = () => {
        last = null;
      };
      canvas.addEventListener('pointerup', end);
      canvas.addEventListener('pointercancel', end);
    }
  }

  let redrawPending = false;
  function requestRedraw3d() {
    if (redrawPending) return;
    redrawPending = true;
    requestAnimationFrame(() => {
      redrawPending = false;
      redraw3d();
    });
  }

  // Canvases follow their CSS size (grid reflow, phone rotation).
  function wireResize() {
    let pending = false;
    const observer = new ResizeObserver(() => {
      if (pending) return;
      pending = true;
      requestAnimationFrame(() => {
        pending = false;
        drawCoverage();
        drawPlots();
      });
    });
    for (const canvas of document.querySelectorAll('canvas')) observer.observe(canvas);
  }

  // ---------------------------------------------------------------- start

  document.body.dataset.plotCap = String(PLOT_CAP);
  wireButtons();
  wireRotation();
  wireResize();
  drawCoverage();
  drawPlots();
  runEvents();
})();
