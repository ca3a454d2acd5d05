// Browser test of the page magcald serves: Debian's Chromium (/usr/bin/chromium, headless)
// driven by playwright-core, against the real daemon on its simulator; axe-core (npm) checks
// accessibility in every state, in the light and the dark scheme (0 violations; the runs go to
// DIR/axe.json).
//
//   node test.mjs --magcald PATH --magcal-sim PATH --out DIR [--parts open,restart,...]
//
// Part 1 (no token): the page loads and streams status; Start fills the coverage map while
// collecting; the live fit updates, calibrates the cloud and says "ready to stop"; samples come
// incrementally (/samples?from=N, no sample sent twice); Stop and Fit from the page work; the
// plots draw min(samples, cap) points; the result on the page equals GET /result; the downloads
// (with the autopilot frame options) equal the exports; an API error is shown; a new session
// after a result labels the old result as another session's and never applies it, a fit while
// collecting is preliminary, Verify shows POST /verify.
// Part 3 (restart): the daemon stopped and started again with the page open — everything live is
// marked stale at once, buttons disabled, retries back off, and all is live again afterwards;
// the stopped session's map says why it shows an estimate.
// Part 4 (cap=45): the guidance names the missing hemisphere in the sensor's terms; the history
// row of the collecting session follows it; after a stop and a fit it speaks of the verdict, and
// the live card shows the fit's numbers, not the last live fit's.
// Part 8 (a bridge on a pty, frozen then killed): the guidance says the device is gone, asks to
// replug it and asks for no pose.
// Part 6 (--units mG): every unit the page shows is the daemon's, as /status names it.
// Part 7 (23 sessions): the history shows the newest 20 and how many there are, all of them when
// asked, and each row's samples CSV is that session's own.
// Part 5 (device): the device panel shows GET /device, changes the rate (seen in the frames'
// rate), is disabled while collecting, and runs the self-test: pass on the healthy simulator, fail
// with the reason on a stuck axis, 501 on a QMC5883L and 504 from a frozen bridge said plainly;
// one run with no session is said to be pending until a session takes it; a 503 of a stopping
// daemon is not called "not connected"; a simulated rate the chip lacks is said to be simulated;
// axe in the light and the dark scheme.
// Part 9 (a bridge swapped for another chip's): the status line, the history and the live card
// say why the session stopped in words, and so does the map for a session without a live fit.
// Part 10 (a prior): a fit with a prior whose K does not fit names the prior session, says K was
// kept and, as the result's prior_remedy says for a session turned through the sphere, asks for
// a fit without the prior, not a new session; the page's Fit is good; every issue code and every
// prior remedy has its own advice; "sensor now" is current only while collecting; a verification
// goes when the next session starts.
// Part 11 (streams): a fifth page over the stream limit says too many pages are open, reads
// /status meanwhile with its buttons usable (a refused Stop shows beside the state it is about,
// read at the error), and goes live once a stream closes; behind a relay that holds traffic the
// pill says "trying now" while an attempt hangs.
// Part 12 (auto-stop at 60 %): the card, the map, the guidance and the history show the session's
// one coverage, the figure it stopped on, as /status does; then the result's; an estimate is said
// to be one.
// Part 13 (devicestate: bridges on ptys): a bridge sending heartbeats is said to have no sensor,
// refused text lines are said with the daemon's reason, neither is to be replugged; a text device
// is not asked GET /device; a Start refused for another client's session stays until the
// operator acts; the self-test panel follows a bridge gone silent and another client's self-test,
// between sessions and, running and then with its readings, during one.
// Part 14 (station limits a good verdict fails): "ready to stop" waits for coverage_min; a fit
// failing them names each failing check with its advice; Verify names the target field; a
// refused Fit says what it asks.
// Part 2 (--token-file): the page asks for the token once, then everything works, and a reload
// of the tab does not ask again. Screenshots (1366×768 and 390×844) go to DIR.
import { spawn } from 'node:child_process';
import fs from 'node:fs';
import net from 'node:net';
import os from 'node:os';
import path from 'node:path';
import { createRequire } from 'node:module';
import { fileURLToPath } from 'node:url';
import { chromium } from 'playwright-core';

// axe-core (npm, from the committed lock) is evaluated into the page through the DevTools
// protocol, which the page's CSP ('self' only) does not govern, so the page is checked as served.
const AXE_SOURCE = fs.readFileSync(createRequire(import.meta.url).resolve('axe-core/axe.min.js'), 'utf8');

const CHROMIUM = '/usr/bin/chromium';
const SIM_RATE_HZ = 200;
const PART1_CAP = 500;      // ?max_points= for part 1, below the samples collected, so thinning shows
const PART1_SAMPLES = 900;  // collect at least this many before Stop (4.5 s at 200 Hz)
const PART2_SAMPLES = 1200;  // below the page's default cap (4000): every sample is drawn; 6 s at 200 Hz, so
                             // the map (redrawn with each live fit, every 2 s) fills in several steps
const EARLY_SAMPLES = 40;   // a session this short covers a few regions only (and >= 24 to fit)

function argument(name) {
  const index = process.argv.indexOf(`--${name}`);
  if (index < 0 || index + 1 >= process.argv.length) {
    console.error(`usage: node test.mjs --magcald PATH --magcal-sim PATH --out DIR (missing --${name})`);
    process.exit(2);
  }
  return process.argv[index + 1];
}

const magcald = path.resolve(argument('magcald'));
const magcalSim = path.resolve(argument('magcal-sim'));  // a bridge on a pty, for the frozen-bridge case
const outDir = path.resolve(argument('out'));
fs.mkdirSync(outDir, { recursive: true });

const axeRuns = [];  // {state, violations} of every accessibility check, written to axe.json
let passed = 0;
function check(condition, what, detail = '') {
  if (!condition) throw new Error(`FAILED: ${what}${detail ? ` — ${detail}` : ''}`);
  passed += 1;
  console.log(`ok ${passed} - ${what}`);
}

const sleep = (ms) => new Promise((resolve) => setTimeout(resolve, ms));

// Polls fn() until it returns a truthy value; throws after timeoutMs naming what was awaited.
async function waitFor(what, fn, timeoutMs = 15000, everyMs = 100) {
  const deadline = Date.now() + timeoutMs;
  let last;
  for (;;) {
    last = await fn();
    if (last) return last;
    if (Date.now() > deadline) throw new Error(`timed out waiting for ${what}`);
    await sleep(everyMs);
  }
}

function freePort() {
  return new Promise((resolve, reject) => {
    const server = net.createServer();
    server.once('error', reject);
    server.listen(0, '127.0.0.1', () => {
      const { port } = server.address();
      server.close(() => resolve(port));
    });
  });
}

// ------------------------------------------------------------------ the daemon

const cleanups = [];  // run in reverse at the end, failure or not
const daemons = [];   // child processes, killed outright if the whole test hangs

// Last resort: a hung browser or daemon must not outlive the test.
const HARD_LIMIT_MS = 600000;
setTimeout(() => {
  console.error(`FAILED: the test did not finish within ${HARD_LIMIT_MS / 1000} s`);
  for (const child of daemons) child.kill('SIGKILL');
  process.exit(1);  // playwright kills the browser it launched when node exits
}, HARD_LIMIT_MS).unref();

// Starts magcald on its simulator. `again` ({port, stateDir} of a daemon that was stopped)
// restarts it on the same port and state dir, as systemd would. Returns {base, port, stateDir,
// stop(signal)}; stop() resolves once the process has exited.
async function startDaemon(name, extraArgs = [], again = null, simExtra = '', device = null) {
  const stateDir = again ? again.stateDir : fs.mkdtempSync(path.join(os.tmpdir(), `magcal-browser-${name}-`));
  if (!again) cleanups.push(() => fs.rmSync(stateDir, { recursive: true, force: true }));
  const port = again ? again.port : await freePort();
  // The simulator's default field is Earth-like (48 µT) at the chip's default gain, so a good
  // capture can pass every check.
  // simExtra (",key=value..."): a rate in it replaces the default, since magcald refuses a sim
  // key given twice.
  const sim = /,rate=/.test(simExtra) ? `sim:${simExtra.slice(1)}` : `sim:rate=${SIM_RATE_HZ}${simExtra}`;
  const args = ['--device', device || sim, '--listen', `127.0.0.1:${port}`,
                '--state-dir', stateDir, ...extraArgs.map((a) => a.replace('{state}', stateDir))];
  const log = fs.openSync(path.join(outDir, `magcald-${name}${again ? '-again' : ''}.log`), 'w');
  const child = spawn(magcald, args, { stdio: ['ignore', log, log] });
  daemons.push(child);
  let exited = null;
  const exit = new Promise((resolve) => child.on('exit', (code, signal) => {
    exited = { code, signal };
    resolve(exited);
  }));
  const stop = async (signal = 'SIGTERM') => {
    if (exited) return exited;
    child.kill(signal);
    const timer = setTimeout(() => child.kill('SIGKILL'), 10000);
    const how = await exit;
    clearTimeout(timer);
    return how;
  };
  cleanups.push(() => stop());
  const base = `http://127.0.0.1:${port}`;
  await waitFor(`magcald (${name}) to answer /health`, async () => {
    if (exited) throw new Error(`magcald exited early: ${JSON.stringify(exited)}; see magcald-${name}.log`);
    try {
      const response = await fetch(`${base}/health`);
      return response.ok;
    } catch (_) {
      return false;
    }
  }, 15000, 100);
  return { base, port, stateDir, stop };
}

// magcal-sim on a pty (a bridge the test can freeze with SIGSTOP and kill): resolves to {sim,
// ptyPath} once it has named its pty on its first line; stopped (thawed first) at the end.
async function spawnPtySim(args) {
  const sim = spawn(magcalSim, ['--pty', ...args], { stdio: ['ignore', 'pipe', 'ignore'] });
  daemons.push(sim);
  cleanups.push(() => {
    sim.kill('SIGCONT');
    sim.kill('SIGTERM');
  });
  const ptyPath = await new Promise((resolve, reject) => {
    let out = '';
    sim.stdout.on('data', (chunk) => {
      out += chunk;
      if (out.includes('\n')) resolve(out.split('\n')[0].trim());
    });
    sim.on('exit', (code) => reject(new Error(`magcal-sim exited (${code}) before naming its pty`)));
  });
  return { sim, ptyPath };
}

async function apiJson(base, pathname, headers = {}) {
  const response = await fetch(base + pathname, { headers });
  if (!response.ok) throw new Error(`GET ${pathname}: HTTP ${response.status}`);
  return response.json();
}

async function apiPost(base, pathname, headers, body) {
  const response = await fetch(base + pathname, {
    method: 'POST',
    headers: { ...headers, 'Content-Type': 'application/json' },
    body: JSON.stringify(body),
  });
  if (!response.ok) throw new Error(`POST ${pathname}: HTTP ${response.status} ${await response.text()}`);
  return response.json();
}

async function apiText(base, pathname, headers = {}) {
  const response = await fetch(base + pathname, { headers });
  if (!response.ok) throw new Error(`GET ${pathname}: HTTP ${response.status}`);
  return response.text();
}

function csvRows(text) {
  return text.split('\n').filter((line) => /^\s*-?[0-9.]/.test(line)).length;
}

// ------------------------------------------------------------------ page helpers

// axe-core's WCAG 2 A/AA rules on the page as it is now, in the light and the dark colour scheme
// (emulated prefers-color-scheme): 0 violations in each.
async function checkAxe(page, state) {
  if (!(await page.evaluate(() => typeof window.axe === 'object'))) await page.evaluate(`${AXE_SOURCE}\n;0`);
  for (const scheme of ['light', 'dark']) {
    await page.emulateMedia({ colorScheme: scheme });
    if (!(await page.evaluate((s) => matchMedia(`(prefers-color-scheme: ${s})`).matches, scheme))) {
      throw new Error(`the ${scheme} scheme did not take`);
    }
    const violations = await page.evaluate(async () => {
      const outcome = await window.axe.run(document, { resultTypes: ['violations'],
                                                       runOnly: { type: 'tag', values: ['wcag2a', 'wcag2aa', 'wcag21aa', 'best-practice'] } });
      return outcome.violations.map((v) => ({ id: v.id, impact: v.impact, nodes: v.nodes.slice(0, 8).map((n) => `${n.target.join(' ')}: ${n.failureSummary}`) }));
    });
    axeRuns.push({ state, scheme, violations });
    check(violations.length === 0, `axe: 0 violations — ${state} (${scheme} scheme)`, JSON.stringify(violations, null, 1));
  }
  await page.emulateMedia({ colorScheme: 'light' });
}

const text = (page, selector) => page.locator(selector).first().textContent();
const data = (page, selector, key) =>
  page.locator(selector).first().evaluate((el, k) => el.dataset[k], key);

// The displayed text agrees with the value to the precision printed: the difference is at most
// half a unit of the last printed digit (plus a little slack for binary rounding).
function agrees(shown, value) {
  if (typeof value !== 'number') return false;
  const parsed = Number(shown);
  if (!Number.isFinite(parsed)) return false;
  if (value === 0) return parsed === 0;
  const mantissa = shown.trim().replace(/^-/, '').split(/e/i)[0];
  const exponent = /e/i.test(shown) ? Number(shown.split(/e/i)[1]) : 0;
  const decimals = mantissa.includes('.') ? mantissa.split('.')[1].length : 0;
  const unit = 10 ** (exponent - decimals);
  return Math.abs(parsed - value) <= 0.51 * unit + 1e-12 * Math.abs(value);
}

// Every number, the verdict and the issues of the result on the page against GET /result.
async function resultMismatches(page, result) {
  const calibration = result.calibration;
  const pairs = [];
  for (let i = 0; i < 3; i++) {
    for (let j = 0; j < 3; j++) {
      pairs.push([`#K-${i}-${j}`, calibration.K[i][j]]);
      pairs.push([`#K_stddev-${i}-${j}`, calibration.K_stddev[i][j]]);
    }
    pairs.push([`#b-${i}`, calibration.b[i]]);
    pairs.push([`#b_stddev-${i}`, calibration.b_stddev[i]]);
    pairs.push([`#verification-center-${i}`, result.verification.center[i]]);
    pairs.push([`#uncalibrated-center-${i}`, result.uncalibrated.center[i]]);
  }
  for (const part of ['verification', 'uncalibrated']) {
    pairs.push([`#${part}-radius`, result[part].radius]);
    pairs.push([`#${part}-radius_std`, result[part].radius_std]);
  }
  pairs.push(['#noise-sigma', result.noise.sigma]);
  pairs.push(['#result-coverage', result.coverage.fraction]);
  pairs.push(['#result-regions-hit', result.coverage.regions_hit]);
  pairs.push(['#samples-total', result.samples.total]);
  pairs.push(['#samples-used', result.samples.used]);
  pairs.push(['#samples-outliers', result.samples.outliers]);
  const mismatches = [];
  for (const [selector, value] of pairs) {
    const shown = await text(page, selector);
    if (!agrees(shown, value)) mismatches.push(`${selector}: page ${shown}, /result ${value}`);
  }
  const verdict = await data(page, '#verdict', 'verdict');
  if (verdict !== result.quality.verdict) mismatches.push(`verdict: page ${verdict}, /result ${result.quality.verdict}`);
  const codes = await page.locator('#issues li').evaluateAll((items) => items.map((li) => li.dataset.code));
  const expected = (result.quality.issues || []).map((issue) => issue.code);
  if (JSON.stringify(codes) !== JSON.stringify(expected)) mismatches.push(`issues: page ${codes}, /result ${expected}`);
  return { mismatches, numbers: pairs.length, verdict, issues: expected };
}

// The page shows the latest result (it may take a status tick to refetch it).
async function checkResultMatches(page, result, tag) {
  let outcome = await resultMismatches(page, result);
  const deadline = Date.now() + 5000;
  while (outcome.mismatches.length && Date.now() < deadline) {
    await sleep(200);
    outcome = await resultMismatches(page, result);
  }
  check(outcome.mismatches.length === 0,
        `${tag}: the page shows GET /result — ${outcome.numbers} numbers, verdict ${outcome.verdict}, ` +
            `issues ${outcome.issues.join(', ') || 'none'}`,
        outcome.mismatches.join('; '));
  return outcome;
}

// How many points the page draws of `samples` under a drawing cap: every stride-th sample, the
// stride the smallest power of two that keeps at most `cap` (web/static/plots.js).
function drawnPoints(samples, cap) {
  let stride = 1;
  while (Math.ceil(samples / stride) > cap) stride *= 2;
  return Math.ceil(samples / stride);
}

// Each of the 8 plots, once scrolled into view (off-screen canvases are drawn when seen), has
// drawn the thinned samples (or none in the calibrated views without a calibration): data-drawn.
async function checkPlotPoints(page, samples, cap, withCalibrated, tag) {
  const expected = drawnPoints(samples, cap);
  const ids = await page.locator('canvas.plot3d, canvas.plot2d').evaluateAll((els) => els.map((el) => el.id));
  const counts = [];
  for (const id of ids) {
    const want = id.startsWith('cal') && !withCalibrated ? 0 : expected;
    await page.locator(`#${id}`).scrollIntoViewIfNeeded();
    let n = NaN;
    try {
      await waitFor(`${id} to draw ${want} points`, async () => (n = Number(await data(page, `#${id}`, 'drawn'))) === want, 5000, 50);
    } catch (_) {
      // reported below with every count
    }
    counts.push([id, n, want]);
  }
  const wrong = counts.filter(([, n, want]) => n !== want);
  check(ids.length === 8 && wrong.length === 0 && expected <= cap && (samples <= cap ? expected === samples : 2 * expected > cap),
        `${tag}: all 8 plots draw ${withCalibrated ? expected : `${expected} raw / 0 calibrated`} points ` +
            `(samples ${samples}, cap ${cap})`,
        JSON.stringify(counts));
  await page.evaluate(() => window.scrollTo(0, 0));
}

// New samples are drawn onto the kept canvas; what that leaves must be what drawing the whole
// plot afresh gives. A resize there and back makes the page draw every plot afresh (the 2-D
// projections paint every point in one colour, so the order of drawing cannot show).
async function checkIncrementalDrawing(page) {
  const ids = ['raw-xy', 'raw-yz', 'raw-xz', 'cal-xy'];
  const snap = () => page.evaluate((list) => list.map((id) => {
    const canvas = document.getElementById(id);
    return { id, image: canvas.toDataURL(), full: Number(canvas.dataset.fullDraws || 0),
             appends: Number(canvas.dataset.appends || 0) };
  }), ids);
  await page.locator('#raw-xy').scrollIntoViewIfNeeded();
  const kept = await snap();
  const viewport = page.viewportSize();
  await page.setViewportSize({ width: viewport.width - 40, height: viewport.height });
  await waitFor('a full redraw at the narrower size', async () => (await snap()).every((s, i) => s.full > kept[i].full), 10000);
  const narrow = await snap();
  await page.setViewportSize(viewport);
  await waitFor('a full redraw at the first size', async () => (await snap()).every((s, i) => s.full > narrow[i].full), 10000);
  const fresh = await snap();
  const differ = fresh.filter((s, i) => s.image !== kept[i].image).map((s) => s.id);
  check(differ.length === 0,
        `plots: drawing new points onto the kept canvas gives the same pixels as drawing afresh ` +
            `(${kept.map((s) => `${s.id}: ${s.full} full draws, ${s.appends} appends`).join('; ')})`,
        `differ: ${differ.join(', ')}`);
  await page.evaluate(() => window.scrollTo(0, 0));
}

// Reads the coverage canvas's pixels at each cell's center: lit (green) cells must be exactly
// the regions marked hit in the status.
async function litCells(page) {
  return page.locator('#coverage').evaluate((canvas) => {
    const [left, top, cellW, cellH] = canvas.dataset.grid.split(',').map(Number);
    const ratio = canvas.width / canvas.clientWidth;
    const ctx = canvas.getContext('2d');
    let lit = '';
    for (let band = 0; band < 10; band++) {
      for (let sector = 0; sector < 10; sector++) {
        const x = (left + (sector + 0.5) * cellW) * ratio;
        const y = (top + (9 - band + 0.5) * cellH) * ratio;
        const [r, g] = ctx.getImageData(Math.round(x), Math.round(y), 1, 1).data;
        lit += g > r + 40 ? '1' : '0';
      }
    }
    return lit;
  });
}

async function downloadText(page, selector) {
  const [download] = await Promise.all([page.waitForEvent('download', { timeout: 10000 }), page.click(selector)]);
  const file = await download.path();
  return [download.suggestedFilename(), fs.readFileSync(file, 'utf8')];
}

// Start from the page, watch the map fill until minSamples, Stop from the page. whileCollecting,
// if given, runs once when a third of the samples are in.
async function collectAndStop(page, base, headers, minSamples, tag, whileCollecting = null) {
  await page.fill('#label', `browser ${tag}`);
  // Every hit count the map shows, recorded in the page as it changes (a check that runs while
  // collecting would otherwise keep this loop from seeing the map fill).
  await page.evaluate(() => {
    const map = document.getElementById('coverage');
    window.magcalHits = [Number(map.dataset.hit)];
    new MutationObserver(() => window.magcalHits.push(Number(map.dataset.hit)))
        .observe(map, { attributes: true, attributeFilter: ['data-hit'] });
  });
  await page.click('#start');
  await waitFor('state collecting', async () => (await text(page, '#state')) === 'collecting');
  check(true, `${tag}: Start from the page began collecting`);
  await page.evaluate(() => {
    window.magcalHits = [Number(document.getElementById('coverage').dataset.hit)];
  });

  // The coverage map fills while collecting: sample the page's hit count as samples land.
  let midwayDone = !whileCollecting;
  await waitFor(`${minSamples} samples`, async () => {
    const samples = Number(await text(page, '#samples'));
    if (!midwayDone && samples >= minSamples / 3) {
      midwayDone = true;
      await whileCollecting();
    }
    return samples >= minSamples;
  }, 60000, 250);
  const hits = await page.evaluate(() => window.magcalHits);
  // Not strictly monotonic: the daemon re-bins every sample around its moving center estimate,
  // so early on a region can drop out again. Overall the map must fill, in several steps.
  check(hits[hits.length - 1] >= hits[0] + 10 && new Set(hits).size >= 3,
        `${tag}: coverage map fills while collecting (hit counts ${hits[0]} → ${hits[hits.length - 1]})`,
        hits.join(','));

  await page.click('#stop');
  await waitFor('state stopped', async () => (await text(page, '#state')) === 'stopped');
  const status = await apiJson(base, '/status', headers);
  check(status.session.state === 'stopped' && status.session.stop_reason === 'requested',
        `${tag}: Stop from the page stopped the session (stop_reason requested)`);
  // The map shows the session's coverage and says whose it is (the live fit's once there is
  // one, else the estimate), as the daemon does.
  const coverage = status.session.coverage;
  const source = coverage.source;
  await waitFor('the map to name the coverage', async () => (await data(page, '#coverage', 'source')) === source);
  await waitFor('the page to show the final coverage',
                async () => Number(await data(page, '#coverage', 'hit')) === coverage.regions_hit);
  let lit = '';
  try {
    await waitFor('the lit cells to match', async () => (lit = await litCells(page)) === coverage.hit, 5000);
  } catch (_) {
    // reported by the check below, with both strings
  }
  check(lit === coverage.hit, `${tag}: lit map cells are exactly the hit regions (${source} coverage)`,
        `page ${lit}\n/status ${coverage.hit}`);
  await waitFor('the final sample count', async () => (await text(page, '#samples')) === String(status.session.samples));
  check(true, `${tag}: sample count on the page equals /status (${status.session.samples})`);
  check(status.session.label === `browser ${tag}`, `${tag}: the label typed on the page names the session`);

  const csv = await apiText(base, '/samples', headers);
  const samples = csvRows(csv);
  await waitFor('the page to load every sample',
                async () => Number(await data(page, '#figure-card', 'samples')) === samples);
  return samples;
}

async function fitAndCompare(page, base, headers, model, form, tag) {
  const before = await apiJson(base, '/status', headers);
  const seqBefore = before.latest_result ? before.latest_result.result_seq : -1;
  await page.selectOption('#model', model);
  await page.selectOption('#form', form);
  await page.click('#fit');
  const status = await waitFor('a new result', async () => {
    const s = await apiJson(base, '/status', headers);
    return s.latest_result && s.latest_result.result_seq > seqBefore ? s : null;
  });
  await waitFor('the result on the page', async () => (await data(page, '#verdict', 'verdict')) !== 'none' &&
                                                     !(await page.locator('#result').isHidden()));
  const result = await apiJson(base, '/result', headers);
  check(result.quality.verdict === status.latest_result.verdict,
        `${tag}: Fit from the page made a result (verdict ${result.quality.verdict}, model ${result.calibration.model})`);
  if (model !== 'auto') check(result.calibration.model === model, `${tag}: the fit used the selected model ${model}`);
  await checkResultMatches(page, result, tag);
  return result;
}

// The live fit while collecting: it updates, the page shows the daemon's figures, the cloud is
// calibrated by it, and "ready to stop" comes once every check passes.
async function checkLiveFit(page, base) {
  const seen = [];
  let matched = null;
  await waitFor('two live fits on the page', async () => {
    const shown = Number(await text(page, '#live-samples').catch(() => 'NaN'));
    if (Number.isFinite(shown) && !seen.includes(shown)) seen.push(shown);
    if (!matched && Number.isFinite(shown)) {
      const fit = (await apiJson(base, '/status')).live_fit;
      const b = await page.locator('[id^="live-b-"]').allTextContents();
      // Same fit on both sides (the next one may land between the two reads).
      if (fit && fit.samples === Number(await text(page, '#live-samples'))) matched = { fit, b };
    }
    return seen.length >= 2 && matched;
  }, 30000, 200);
  check(seen[1] > seen[0], `live: the live fit updates while collecting (fitted on ${seen.join(' → ')} samples)`);
  const { fit, b } = matched;
  const bOk = b.every((shown, i) => {
    const [value, sd] = shown.split('±').map((t) => t.trim());
    return agrees(value, fit.calibration.b[i]) && agrees(sd, fit.calibration.b_stddev[i]);
  });
  check(bOk, `live: b on the page is the daemon's live fit (${b.join('; ')} ${fit.units})`, JSON.stringify(fit.calibration.b));
  await waitFor('the live calibration in the plots',
                async () => (await data(page, '#figure-card', 'calibration')).startsWith(`live ${fit.session_id}`) &&
                            Number(await data(page, '#cal-3d', 'points')) > 0);
  check(true, 'live: the calibrated cloud uses the live fit while collecting');
  // The rows of the fit the page shows now, which may be newer than `fit` (a fit's checks can
  // differ in number): read while the page and the daemon show one fit, before and after.
  const shown = await waitFor('the quality rows of one live fit', async () => {
    const before = Number(await text(page, '#live-samples'));
    const rows = await page.locator('#live-checks tr[data-code]').count();
    const now = (await apiJson(base, '/status')).live_fit;
    const after = Number(await text(page, '#live-samples'));
    return now && now.samples === before && before === after
      ? { rows, expected: now.quality.checks.length } : null;
  }, 30000, 200);
  check(shown.rows === shown.expected && shown.rows >= 5,
        `live: every quality figure is shown beside its limit (${shown.rows} of ${shown.expected})`);
  await waitFor('ready to stop', async () => (await data(page, '#live-card', 'state')) === 'ready', 60000, 250);
  const ready = await text(page, '#live-ready');
  const passes = await page.locator('#live-checks tr[data-code]').evaluateAll((trs) => trs.map((tr) => tr.dataset.pass));
  const status = await apiJson(base, '/status');
  check(ready.startsWith('Ready to stop') && passes.every((p) => p === 'true') && status.live_fit.ready_to_stop,
        `live: "ready to stop" once coverage and quality pass ("${ready}")`);
  await waitFor('the live coverage on the map', async () => (await data(page, '#coverage', 'source')) === 'live_fit');
  check(true, 'live: the map shows the live fit\'s coverage (the result\'s definition)');
  await checkAxe(page, 'collecting, live fit ready to stop');
}

// Every /samples reply the page receives: its from, session and next headers, and its rows.
function watchSamples(page) {
  const replies = [];
  page.on('response', (response) => {
    const url = new URL(response.url());
    if (url.pathname !== '/samples') return;
    replies.push(response.text().then((body) => ({
      from: url.searchParams.get('from'),
      status: response.status(),
      session: response.headers()['x-magcal-session'],
      next: Number(response.headers()['x-magcal-samples-next']),
      rows: csvRows(body),
    })));
  });
  return replies;
}

// The page fetched the session's samples incrementally: each fetch starts where the last one
// ended, carries only the rows after it, and all of them add up to the session once, with no
// sample sent twice. Then the daemon's side of the contract on its own.
async function checkIncremental(base, replies, samples) {
  const status = await apiJson(base, '/status');
  const mine = replies.filter((r) => r.session === status.session.id);
  const chain = mine.every((r, k) => r.status === 200 && r.from !== null && r.rows === r.next - Number(r.from) &&
                                     Number(r.from) === (k === 0 ? 0 : mine[k - 1].next));
  const sent = mine.reduce((sum, r) => sum + r.rows, 0);
  check(mine.length >= 3 && chain && sent === samples,
        `incremental: the page fetched ${samples} samples in ${mine.length} fetches, each from where the ` +
            `last ended (${mine.map((r) => `${r.from}+${r.rows}`).join(' ')}), no sample sent twice`,
        JSON.stringify(mine));
  const full = (await apiText(base, '/samples')).trimEnd().split('\n');
  const head = 2;  // the "# chip: ..." line and the header naming the unit
  const part = await fetch(`${base}/samples?from=100`);
  const partLines = (await part.text()).trimEnd().split('\n');
  check(part.headers.get('x-magcal-session') === status.session.id &&
            part.headers.get('x-magcal-samples-next') === String(samples) &&
            partLines.slice(0, head).join('\n') === full.slice(0, head).join('\n') &&
            partLines.slice(head).join('\n') === full.slice(head + 100).join('\n'),
        `incremental: /samples?from=100 is the chip line, the header and rows 100..${samples - 1} of /samples, next ${samples}`);
  const beyond = await fetch(`${base}/samples?from=${samples + 100}`);
  const beyondText = await beyond.text();
  check(beyond.status === 200 && beyondText.trimEnd() === full.slice(0, head).join('\n') &&
            csvRows(beyondText) === 0,
        `incremental: from beyond the end gives the chip line and the header only ("${beyondText.trimEnd()}")`);
  for (const bad of ['-1', 'abc', '1.5', '', '+3', '99999999999999999999']) {
    const reply = await fetch(`${base}/samples?from=${encodeURIComponent(bad)}`);
    const body = await reply.json().catch(() => null);
    check(reply.status === 400 && body && body.error && body.error.code === 'BAD_REQUEST',
          `incremental: from="${bad}" is refused with 400 BAD_REQUEST`, JSON.stringify(body));
  }
}

// ------------------------------------------------------------------ browser

const CHROMIUM_ARGS = ['--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
                       '--disable-background-networking', '--disable-component-update', '--disable-sync'];

async function openBrowser() {
  const userDataDir = fs.mkdtempSync(path.join(os.tmpdir(), 'magcal-chromium-'));
  cleanups.push(() => fs.rmSync(userDataDir, { recursive: true, force: true }));
  const context = await chromium.launchPersistentContext(userDataDir, {
    executablePath: CHROMIUM,
    headless: true,
    args: CHROMIUM_ARGS,
    viewport: { width: 1366, height: 768 },
    acceptDownloads: true,
  });
  cleanups.push(() => context.close());
  return context;
}

// Collects page errors, console errors and requests leaving the rig. `allowRefused`: the
// browser's own console lines for a daemon that is down (the restart part) are expected.
// `statuses`: the HTTP error statuses the part provokes on purpose (the browser logs each).
function watchPage(page, tag, allowRefused = false, statuses = '401|404|409') {
  const problems = [];
  const expected = new RegExp(`status of (${statuses})` +
                              (allowRefused ? '|net::ERR_(CONNECTION_REFUSED|CONNECTION_RESET|EMPTY_RESPONSE|INCOMPLETE_CHUNKED_ENCODING)' : ''));
  page.on('pageerror', (error) => problems.push(`${tag} page error: ${error.message}`));
  page.on('console', (message) => {
    if (message.type() === 'error' && !expected.test(message.text())) {
      problems.push(`${tag} console error: ${message.text()}`);
    }
  });
  page.on('request', (request) => {
    const url = new URL(request.url());
    if (!['127.0.0.1', 'localhost'].includes(url.hostname) && !['data:', 'blob:'].includes(url.protocol)) {
      problems.push(`${tag} request left the rig: ${request.url()}`);
    }
  });
  return problems;
}

// ------------------------------------------------------------------ part 1: no token

async function partOpen(context) {
  const { base } = await startDaemon('open');
  const page = await context.newPage();
  const problems = watchPage(page, 'open');
  await page.goto(`${base}/?max_points=${PART1_CAP}`);
  check(await page.title() === 'magcal — magnetometer calibration', 'page loads from GET /');
  await waitFor('the live stream', async () => (await data(page, '#stream', 'state')) === 'live');
  const count0 = Number(await data(page, 'body', 'statusCount'));
  await sleep(1500);
  const count1 = Number(await data(page, 'body', 'statusCount'));
  check(count1 > count0, `status updates stream in without reloading (${count0} → ${count1} events)`);
  check(await text(page, '#state') === 'idle', 'page shows the idle state');
  check(await data(page, '#device', 'connected') === 'true', 'page shows the simulated device connected');
  check(await page.locator('#token-overlay').isHidden(), 'no token asked when none is configured');
  await checkAxe(page, 'idle');

  const replies = watchSamples(page);
  const samples = await collectAndStop(page, base, {}, PART1_SAMPLES, 'open', () => checkLiveFit(page, base));
  await waitFor('the live fit labelled stopped', async () => (await data(page, '#live-card', 'state')) === 'stopped');
  const stoppedText = await text(page, '#live-ready');
  check(!/Ready to stop|Keep turning/.test(stoppedText) && /Fit/.test(stoppedText),
        `open: after Stop the live fit says what to do next, not "ready to stop" ("${stoppedText}")`);
  await checkIncremental(base, await Promise.all(replies), samples);
  check(samples > PART1_CAP, `collected more samples (${samples}) than the drawing cap (${PART1_CAP})`);
  // Before any fit the session's live fit calibrates the cloud.
  check((await data(page, '#figure-card', 'calibration')).startsWith('live '),
        `open, before fit: the calibrated plots use the live fit (${await data(page, '#figure-card', 'calibration')})`);
  await checkPlotPoints(page, samples, PART1_CAP, true, 'open, before fit');
  await checkIncrementalDrawing(page);

  const result = await fitAndCompare(page, base, {}, 'full', 'upper', 'open');
  await waitFor('the calibrated plots', async () => Number(await data(page, '#cal-3d', 'points')) > 0);
  await checkPlotPoints(page, samples, PART1_CAP, true, 'open, after fit');
  check(result.samples.total === samples, `the fit used every sample (${result.samples.total}), not the thinned set`);

  // Turning the 3-D view with the mouse.
  const yaw0 = Number(await data(page, '#raw-3d', 'yaw'));
  await page.locator('#raw-3d').scrollIntoViewIfNeeded();
  const box = await page.locator('#raw-3d').boundingBox();
  await page.mouse.move(box.x + box.width / 2, box.y + box.height / 2);
  await page.mouse.down();
  await page.mouse.move(box.x + box.width / 2 + 80, box.y + box.height / 2 + 20, { steps: 8 });
  await page.mouse.up();
  await waitFor('the views to turn', async () => Number(await data(page, '#cal-3d', 'yaw')) !== yaw0, 3000);
  check(true, 'dragging turns the 3-D views');
  await page.focus('#raw-3d');
  const yaw1 = Number(await data(page, '#raw-3d', 'yaw'));
  await page.keyboard.press('ArrowRight');
  await page.keyboard.press('ArrowRight');
  await waitFor('the keys to turn the views', async () => Math.abs(Number(await data(page, '#cal-3d', 'yaw')) - yaw1 - 2 * Math.PI / 36) < 2e-3, 3000);
  check(true, 'the arrow keys turn the 3-D views (5° a press) when one has the focus');

  for (const [selector, format] of [['a[data-format="json"]', null], ['a[data-format="c"]', 'c'],
                                    ['a[data-format="ardupilot"]', 'ardupilot'], ['a[data-format="px4"]', 'px4']]) {
    const [name, body] = await downloadText(page, selector);
    const expected = await apiText(base, format ? `/result?format=${format}` : '/result');
    check(body === expected, `download ${name} equals GET /result${format ? `?format=${format}` : ''}`);
  }

  const [csvName, csvBody] = await downloadText(page, 'a[data-format="samples"]:not([data-session])');
  check(csvBody === await apiText(base, '/samples') && csvName.endsWith('-samples.csv'),
        `download ${csvName} equals GET /samples (${csvRows(csvBody)} rows)`);
  const history = await page.locator('#history tr[data-session]').count();
  const sessions = (await apiJson(base, '/sessions')).sessions.length;
  check(history === sessions && history >= 1, `the session history lists every session (${history})`);

  // The autopilot frame options on the page reach the export.
  await page.check('#export-external');
  await page.fill('#export-orient', '2');
  for (const format of ['ardupilot', 'px4']) {
    const [name, body] = await downloadText(page, `a[data-format="${format}"]`);
    const expected = await apiText(base, `/result?format=${format}&external=true&orient=2`);
    const plain = await apiText(base, `/result?format=${format}`);
    check(body === expected && body !== plain,
          `download ${name} with external, orientation 2 equals GET /result?format=${format}&external=true&orient=2`);
  }
  await page.uncheck('#export-external');
  await page.fill('#export-orient', '0');

  await checkAxe(page, 'result shown');
  await page.evaluate(() => window.scrollTo(0, 0));
  await page.screenshot({ path: path.join(outDir, 'browser-page.png') });
  await page.screenshot({ path: path.join(outDir, 'browser-page-full.png'), fullPage: true });
  await page.setViewportSize({ width: 390, height: 844 });
  await sleep(500);
  await page.screenshot({ path: path.join(outDir, 'browser-page-phone.png'), fullPage: true });
  await checkAxe(page, 'result shown, phone 390×844');
  // This part's simulator is paced at a rate the chip lacks (SIM_RATE_HZ), the longest rate
  // option the device card shows: no phone width may scroll sideways for it.
  check(await page.locator('#device-rate').evaluate((select) => select.options[0].text) ===
          `${SIM_RATE_HZ} Hz (simulated)`, 'the rate control names the simulated rate shortly');
  for (const width of [390, 360, 320]) {
    await page.setViewportSize({ width, height: 844 });
    await waitFor(`the page laid out at ${width} px`, async () => page.evaluate((w) => window.innerWidth === w, width), 5000);
    const wide = await page.evaluate(() => document.documentElement.scrollWidth);
    check(wide <= width, `at ${width} px nothing widens the page (${wide} px wide)`);
  }
  await page.setViewportSize({ width: 1366, height: 768 });

  // An error from the API is shown: Stop while nothing is collecting answers 409.
  await page.locator('#stop').evaluate((button) => {
    button.disabled = false;
    button.click();
  });
  await waitFor('the error message', async () => !(await page.locator('#error').isHidden()), 5000);
  const error = await text(page, '#error');
  check(/stop: \S+: ./.test(error), `API error is shown on the page ("${error}")`);

  await newSessionAfterResult(page, base, result);
  await acceptanceShown(page, base);
  check(problems.length === 0, 'no page errors, console errors or requests leaving the rig', problems.join('; '));
  await page.close();
}

// A new session after a result: the old result is labelled as another session's and is not
// applied to the new samples; a fit while collecting is preliminary; a fit after Stop on all the
// samples is the session's own.
async function newSessionAfterResult(page, base, oldResult) {
  const old = await apiJson(base, '/status');
  const oldSession = old.latest_result.session_id;
  await page.click('#start');
  await waitFor('the new session', async () => (await text(page, '#state')) === 'collecting');
  check(await page.locator('#error').isHidden(), 'new session: the error about the old state is gone once the state changed');
  const fresh = await apiJson(base, '/status');
  check(fresh.session.id !== oldSession, `new session: a new session id (${fresh.session.id}, was ${oldSession})`);
  await waitFor('the old result to be labelled', async () => (await data(page, '#result-card', 'binding')) === 'other');
  const note = await text(page, '#result-binding');
  await checkAxe(page, 'new session, result of another session');
  check(note.includes(oldSession) && note.includes(fresh.session.id),
        `new session: the shown result is labelled as session ${oldSession}'s ("${note}")`);
  check(await data(page, '#verdict', 'verdict') === oldResult.quality.verdict,
        'new session: the old verdict stays visible, under that label');
  await waitFor('new samples in the raw plot', async () => Number(await data(page, '#raw-3d', 'points')) > 0);
  // Over a few status ticks (it must hold, not flicker): the calibrated plots show nothing, or
  // this session's own live fit, never the old result.
  const used = [];
  for (let i = 0; i < 8; i++) {
    used.push(await page.evaluate(() => [document.getElementById('figure-card').dataset.calibration,
                                         Number(document.getElementById('cal-3d').dataset.points)]));
    await sleep(150);
  }
  check(used.every(([key, n]) => (key === 'none' && n === 0) || key.startsWith(`live ${fresh.session.id}`)) &&
            await data(page, '#result-card', 'binding') === 'other',
        `new session: the old K, b are not applied to the new samples (${[...new Set(used.map(([k]) => k))].join(', ')})`);

  await waitFor('some samples', async () => Number(await text(page, '#samples')) >= 100, 30000);
  const seq0 = fresh.latest_result.result_seq;
  await page.click('#fit');
  await waitFor('the preliminary fit', async () => {
    const s = await apiJson(base, '/status');
    return s.latest_result.result_seq > seq0 && s.latest_result.session_id === fresh.session.id;
  });
  await waitFor('the preliminary label', async () => (await data(page, '#result-card', 'binding')) === 'preliminary');
  const prelim = await text(page, '#result-binding');
  check(/^Preliminary: fitted on \d+ of \d+ samples/.test(prelim),
        `new session: a fit while collecting is labelled preliminary ("${prelim}")`);
  await waitFor('the calibrated plots', async () => Number(await data(page, '#cal-3d', 'points')) > 0 &&
                                                 (await data(page, '#figure-card', 'calibration')).includes(fresh.session.id));
  check(true, 'new session: the session\'s own fit (preliminary, or its newer live fit) calibrates its samples');

  await page.click('#stop');
  await waitFor('stopped', async () => (await text(page, '#state')) === 'stopped');
  check(await data(page, '#result-card', 'binding') === 'preliminary',
        'new session: after Stop, a fit on fewer samples than the session holds is still preliminary');
  // Verify from the page: the newest calibration applied unchanged to this session's samples.
  await page.click('#verify');
  await waitFor('the verification', async () => !(await page.locator('#verify-result').isHidden()), 15000);
  const verification = await apiPost(base, '/verify', {}, { calibration: 'latest' });
  const shownRadius = await text(page, '#verify-radius');
  const shownRms = await text(page, '#verify-rms');
  check(agrees(shownRadius, verification.verification.radius) && agrees(shownRms, verification.residuals.rms),
        `new session: Verify shows POST /verify's sphere radius ${shownRadius} and residual rms ${shownRms}`);
  await checkAxe(page, 'preliminary result, verification shown');

  await page.click('#fit');
  await waitFor('the final label', async () => (await data(page, '#result-card', 'binding')) === 'current', 15000);
  check(await page.evaluate(() => document.activeElement && document.activeElement.id) === 'fit',
        'new session: the focus stays on Fit after its request');
  const final = await apiJson(base, '/result');
  const stopped = await apiJson(base, '/status');
  check(final.samples.total === stopped.session.samples,
        `new session: a fit after Stop on all ${final.samples.total} samples is the session's own result`);
  await checkResultMatches(page, final, 'new session');
}

// A fit judged against acceptance limits: a good verdict that fails them shows FAIL beside the
// verdict, with the failing check's value and limit, in the result and the session history; a
// fit that passes shows pass; the export's header says the same.
async function acceptanceShown(page, base) {
  const shownFor = async (seq) => {
    await waitFor('the fit on the page', async () => (await apiJson(base, '/status')).latest_result.result_seq === seq &&
                                                     (await data(page, '#result-card', 'binding')) === 'current');
  };
  // No capture has a verification sphere this round: a limit no fit can pass.
  const failed = await apiPost(base, '/fit', {}, { acceptance: { radius_std_max: 1e-9 } });
  check(failed.acceptance && failed.acceptance.pass === false, 'acceptance: a fit with a limit it cannot pass fails it',
        JSON.stringify(failed.acceptance));
  await shownFor((await apiJson(base, '/status')).latest_result.result_seq);
  const sessionId = failed.session_id;
  await waitFor('acceptance FAIL on the page', async () =>
    (await page.locator('#result-acceptance [data-acceptance]').getAttribute('data-acceptance', { timeout: 1000 })
                                                                .catch(() => null)) === 'fail');
  const badge = await text(page, '#result-acceptance');
  const failing = await page.locator('#result-acceptance-checks li[data-pass="false"]').allTextContents();
  const row = page.locator(`#history tr[data-session="${sessionId}"]`);
  await waitFor('acceptance FAIL in the history', async () =>
    (await row.locator('[data-acceptance]').getAttribute('data-acceptance', { timeout: 1000 }).catch(() => null)) === 'fail');
  const historyFailing = await row.locator('li[data-pass="false"]').allTextContents();
  const value = failed.acceptance.checks[0].value;
  check(badge.trim() === 'acceptance: FAIL' && failing.length === 1 && failing[0].startsWith('radius_std_max: ') &&
            failing[0].includes('(limit 1e-9)') && failing[0].includes(`: ${Number(value.toPrecision(4))} (`) &&
            historyFailing.length === 1 && historyFailing[0] === failing[0],
        `acceptance: a fit failing its limits shows FAIL beside the verdict ${await data(page, '#verdict', 'verdict')}, ` +
            `in the result and the history ("${failing[0]}")`);
  await checkAxe(page, 'acceptance FAIL shown');
  await page.locator('#result-card').screenshot({ path: path.join(outDir, 'browser-acceptance-fail.png') });
  await row.screenshot({ path: path.join(outDir, 'browser-acceptance-fail-history.png') });

  const passed = await apiPost(base, '/fit', {}, { acceptance: { radius_std_max: 1000 } });
  check(passed.acceptance && passed.acceptance.pass === true, 'acceptance: a fit within its limits passes them');
  await shownFor((await apiJson(base, '/status')).latest_result.result_seq);
  await waitFor('acceptance pass on the page', async () =>
    (await page.locator('#result-acceptance [data-acceptance]').getAttribute('data-acceptance', { timeout: 1000 })
                                                                .catch(() => null)) === 'pass' &&
    (await row.locator('[data-acceptance]').getAttribute('data-acceptance', { timeout: 1000 }).catch(() => null)) === 'pass');
  const [, ardupilot] = await downloadText(page, 'a[data-format="ardupilot"]');
  check((await text(page, '#result-acceptance')).trim() === 'acceptance: pass' &&
            await page.locator('#result-acceptance-checks li[data-pass="false"]').count() === 0 &&
            ardupilot.includes('\n# acceptance: pass (1 check)\n'),
        'acceptance: a fit within its limits shows pass in the result, the history and the export header');
}

// ------------------------------------------------------------------ part 4: guidance

// A session that only ever sees a 45° cap around the sensor's +Z: the guidance names the missing
// hemisphere in the sensor's terms (−Z along the field), the "wanted" glyph points there, and the
// current-direction marker and the "now" glyph sit inside the cap.
async function partGuidance(context) {
  const { base } = await startDaemon('cap', [], null, ',cap=45');
  const page = await context.newPage();
  const problems = watchPage(page, 'cap');
  await page.goto(`${base}/`);
  await waitFor('the live stream', async () => (await data(page, 'body', 'connection')) === 'live');
  await page.click('#start');
  // A live fit on 400 samples or more: the first ones (from 50) can misplace the center enough to
  // put the current direction outside the cap.
  await waitFor('the live fit of the cap', async () => (await data(page, '#coverage', 'source')) === 'live_fit' &&
                                                      Number(await page.locator('#live-samples').textContent({ timeout: 1000 })
                                                                        .catch(() => '0')) >= 400, 30000);
  await historyRowFollows(page, base);
  const guide = await text(page, '#guide-text');
  const axis = await data(page, '#guide', 'axis');
  const want = (await data(page, '#guide', 'want')).split(',').map(Number);
  check(axis === '-z' && guide.includes('−Z axis') && want[2] < -0.5,
        `guidance: a 45° cap around +Z asks for the missing hemisphere ("${guide}", wanted ${want.join(', ')})`);
  const wantLabel = await page.locator('#glyph-want').getAttribute('aria-label');
  check(/−Z axis/.test(wantLabel) && await page.locator('#glyph-want').getAttribute('role') === 'img',
        `guidance: the wanted-pose glyph is an image pointing along −Z ("${wantLabel}")`);
  const now = (await data(page, '#glyph-now', 'direction')).split(',').map(Number);
  const marker = (await data(page, '#coverage', 'marker')).split(',').map(Number);
  check(now.length === 3 && now[2] > 0.4 && marker.length === 2 && marker[1] > 0.4,
        `guidance: the current direction (glyph ${now.join(', ')}, map marker lon ${marker[0]}°, z ${marker[1]}) is inside the cap`);
  // The glyphs draw the sensor turned into its pose: a rotation that puts the field's direction
  // in the sensor's axes onto the room's field (down and north), by the shortest turn (its angle,
  // from the trace, is the angle between the two). The field points down, so with −Z along it
  // (wanted) the chip face is up; with a direction near +Z (within 37°: an early live fit may put
  // it outside the cap) it is down.
  const poses = {};
  for (const id of ['glyph-now', 'glyph-want']) {
    poses[id] = await page.locator(`#${id}`).evaluate((el) => {
      const R = el.dataset.pose.split(';').map((row) => row.split(' ').map(Number));
      const d = el.dataset.direction.split(',').map(Number);
      const f = el.dataset.field.split(',').map(Number);
      const times = (p) => R.map((row) => row[0] * p[0] + row[1] * p[1] + row[2] * p[2]);
      const q = times(d);
      const det = R[0][0] * (R[1][1] * R[2][2] - R[1][2] * R[2][1]) - R[0][1] * (R[1][0] * R[2][2] - R[1][2] * R[2][0]) +
                  R[0][2] * (R[1][0] * R[2][1] - R[1][1] * R[2][0]);
      const orthogonal = [0, 1, 2].every((i) => [0, 1, 2].every((j) =>
        Math.abs(R[i][0] * R[j][0] + R[i][1] * R[j][1] + R[i][2] * R[j][2] - (i === j ? 1 : 0)) < 1e-3));
      const angle = Math.acos(Math.max(-1, Math.min(1, (R[0][0] + R[1][1] + R[2][2] - 1) / 2)));
      const between = Math.acos(Math.max(-1, Math.min(1, (d[0] * f[0] + d[1] * f[1] + d[2] * f[2]) / Math.hypot(...d))));
      return { miss: Math.hypot(q[0] - f[0], q[1] - f[1], q[2] - f[2]), det, orthogonal, shortest: Math.abs(angle - between) < 0.01,
               faceZ: times([0, 0, 1])[2], fieldZ: f[2], dz: d[2] };
    });
  }
  const [pn, pw] = [poses['glyph-now'], poses['glyph-want']];
  check([pn, pw].every((p) => p.orthogonal && Math.abs(p.det - 1) < 1e-3 && p.miss < 0.01 && p.shortest) && pn.fieldZ < 0 &&
            (pn.dz <= 0.8 || pn.faceZ < 0) && pw.faceZ > 0,
        `guidance: the glyphs show the sensor turned into its pose (chip face ${pn.faceZ.toFixed(2)} now, ` +
            `${pw.faceZ.toFixed(2)} wanted, in z of the room)`, JSON.stringify(poses));
  await page.screenshot({ path: path.join(outDir, 'browser-guidance.png') });
  await checkAxe(page, 'guidance for a 45° cap');
  // Stopped by the daemon, not from the page (as a limit or another client stops it): the page
  // asks for no pose any more, and its live fit is the stopped session's last one.
  await apiPost(base, '/stop', {}, {});
  await waitFor('stopped', async () => (await text(page, '#state')) === 'stopped');
  await waitFor('the guidance after the stop', async () => (await data(page, '#guide', 'state')) === 'stopped');
  const after = await text(page, '#guide-text');
  const wantAfter = await page.locator('#glyph-want').getAttribute('aria-label');
  check(!after.includes('Next:') && !/turn the sensor so/.test(after) && /Fit/.test(after) &&
            await data(page, '#guide', 'axis') === '' && !/axis/.test(wantAfter),
        `guidance: a session stopped by the daemon asks for no next pose ("${after}"; wanted glyph "${wantAfter}")`);
  await waitFor('the live fit labelled stopped', async () => (await data(page, '#live-card', 'state')) === 'stopped');
  const liveAfter = await text(page, '#live-ready');
  const liveTitle = await text(page, '#live-title');
  check(/^Session stopped/.test(liveAfter) && !/Keep turning|Ready to stop/.test(liveAfter) &&
            liveTitle === 'Last live fit of the stopped session',
        `guidance: after the stop the live fit is the stopped session's last ("${liveTitle}": "${liveAfter}")`);
  await checkAxe(page, 'session stopped by the daemon');
  // Fitted from the page: the guidance and the live panel speak of the result, not of a fit to do.
  await page.click('#fit');
  await waitFor('the session\'s own result on the page', async () => (await data(page, '#result-card', 'binding')) === 'current', 20000);
  const verdict = (await apiJson(base, '/result')).quality.verdict;
  try {
    await waitFor('the guidance and the live panel after the fit', async () =>
      (await text(page, '#guide-text')).includes(`verdict ${verdict}`) && (await text(page, '#live-ready')).includes(`verdict ${verdict}`), 5000);
  } catch (_) {
    // reported by the check below, with both texts
  }
  const guideFitted = await text(page, '#guide-text');
  const liveFitted = await text(page, '#live-ready');
  check(guideFitted.startsWith(`Session fitted: verdict ${verdict}`) && !/Fit to calibrate/.test(guideFitted) &&
            (verdict === 'good' || /Start a new session/i.test(guideFitted)) &&
            liveFitted.includes(`fitted: verdict ${verdict}`) && !/Fit to calibrate/.test(liveFitted),
        `guidance: after a fit the guide and the live panel speak of its verdict ("${guideFitted}"; "${liveFitted}")`);
  // The card shows the fit's numbers, as the result and the coverage card do, not the last live
  // fit's (a final fit counts its own inliers), and says whose they are.
  const fittedResult = await apiJson(base, '/result');
  const percentOf = (fraction) => (100 * fraction).toFixed(0);
  const cardNow = () => page.evaluate(() => ({
      state: document.getElementById('live-card').dataset.state, title: document.getElementById('live-title').textContent,
      coverage: document.getElementById('live-coverage').textContent, card: document.getElementById('coverage-pct').textContent,
      result: document.getElementById('result-coverage').textContent,
      b: [0, 1, 2].map((i) => document.getElementById(`live-b-${i}`).textContent),
      facts: document.getElementById('live-facts').textContent, checks: document.querySelectorAll('#live-checks tr').length,
  }));
  let card = await cardNow();
  try {
    await waitFor('the live card to show the fit', async () =>
      (card = await cardNow()).coverage === percentOf(fittedResult.coverage.fraction), 5000);
  } catch (_) {
    // reported by the check below, with what the card shows
  }
  check(card.title === 'Fit of the stopped session' && card.coverage === percentOf(fittedResult.coverage.fraction) &&
            card.card === `${card.coverage} %` && agrees(card.result, fittedResult.coverage.fraction) &&
            card.b.every((shown, i) => agrees(shown.split('±')[0].trim(), fittedResult.calibration.b[i])) &&
            card.facts.includes(`${fittedResult.samples.total} samples`) && card.checks === 0,
        `guidance: after the fit the live card shows the fit's coverage ${card.coverage} % and b, as the coverage card ` +
            `(${card.card}) and the result do ("${card.title}")`, `${JSON.stringify(card)}; result coverage ` +
            `${fittedResult.coverage.fraction}`);
  await checkAxe(page, 'session stopped by the daemon, then fitted');
  check(problems.length === 0, 'guidance: no page errors or requests leaving the rig', problems.join('; '));
  await page.close();
}

// While collecting, the session's row in the history follows /status (samples, coverage) with
// no refetch of the list: the count in the row is the session panel's, and grows.
async function historyRowFollows(page, base) {
  const id = (await apiJson(base, '/status')).session.id;
  let fetches = 0;
  const count = (request) => {
    if (new URL(request.url()).pathname === '/sessions') fetches += 1;
  };
  const row = `#history tr[data-session="${id}"]`;
  await waitFor('the collecting session in the history', async () => (await page.locator(row).count()) === 1);
  page.on('request', count);
  const seen = [];
  await waitFor('the row to follow the samples', async () => {
    const [inRow, inPanel, coverage] = await page.evaluate((selector) => {
      // The row's cells: session, state, samples (then its CSV link), coverage.
      const tr = document.querySelector(selector);
      return [tr.cells[2].textContent.split(' ')[0], document.getElementById('samples').textContent,
              tr.cells[3].textContent];
    }, row);
    if (inRow === inPanel && /^\d+ %$/.test(coverage) && !seen.includes(inRow)) seen.push(inRow);
    return seen.length >= 3;
  }, 20000, 100);
  page.off('request', count);
  check(seen.every((n, i) => i === 0 || Number(n) > Number(seen[i - 1])) && fetches === 0,
        `history: the collecting session's row follows the session panel (${seen.join(' → ')} samples) ` +
            `with ${fetches} refetches of /sessions`);
}

// ------------------------------------------------------------------ part 8: the device gone

// A bridge (magcal-sim on a pty) frozen, then killed, mid-session: the guidance says the device
// is gone, in /status device.error's words once it is disconnected, and asks to replug it; no pose
// is asked for, the "sensor now" glyph and the map marker are not shown as current, and the live
// panel says so before its advice.
async function partDeviceGone(context) {
  const { sim, ptyPath } = await spawnPtySim(['--rate', '160']);
  const { base } = await startDaemon('gone', ['--stale-after', '1'], null, '', ptyPath);
  const page = await context.newPage();
  const problems = watchPage(page, 'gone');
  await page.goto(`${base}/`);
  await waitFor('the device connected', async () => (await data(page, '#device', 'connected')) === 'true', 20000);
  await page.click('#start');
  const glyphNow = () => page.locator('#glyph-now').getAttribute('aria-label');
  await waitFor('a pose asked for', async () => (await data(page, '#guide', 'axis')) !== '' &&
                                               /along the sensor's/.test(await glyphNow()), 30000);
  const asked = await text(page, '#guide-text');
  check(asked.startsWith('Next:'), `device gone: with the device sending, the guide asks for a pose ("${asked}")`);

  const gone = async (state) => {
    await waitFor(`the badge to say the device is ${state}`, async () => (await data(page, '#device', 'connected')) === state, 20000);
    try {
      await waitFor(`the guidance for a device ${state}`, async () => (await data(page, '#guide', 'device')) === state, 5000);
    } catch (_) {
      // reported by the checks below, with what the page says
    }
    const guide = await text(page, '#guide-text');
    const live = await text(page, '#live-ready');
    const glyph = await page.locator('#glyph-now').getAttribute('aria-label');
    const caption = await page.locator('#glyph-now').evaluate((el) => el.closest('figure').querySelector('figcaption').textContent);
    const shown = { guide, live, glyph, caption, axis: await data(page, '#guide', 'axis'),
                    current: await data(page, '#glyph-now', 'current'), marker: await data(page, '#coverage', 'marker') };
    const noPose = !/Next:|turn the sensor so|Keep turning/.test(guide + live) && shown.axis === '' &&
                   shown.current === 'false' && /not current/.test(glyph) && caption === 'sensor: not current' &&
                   shown.marker === '';
    return { ...shown, noPose };
  };
  sim.kill('SIGSTOP');
  const stale = await gone('stale');
  check(stale.noPose && /^The device sends nothing/.test(stale.guide) && /replug it/.test(stale.guide) &&
            /^The device sends nothing/.test(stale.live),
        `device gone: a silent bridge is said, with no pose ("${stale.guide}"; "${stale.live}")`, JSON.stringify(stale));
  await checkAxe(page, 'device stale while collecting');
  sim.kill('SIGCONT');
  await waitFor('a pose asked for again', async () => (await data(page, '#guide', 'device')) === 'true' &&
                                                     /along the sensor's/.test(await glyphNow()), 20000);
  check(true, 'device gone: the guidance comes back with the frames');
  sim.kill('SIGKILL');
  let unplugged = await gone('false');
  // The error moves on from the hang-up ("end of file") to the failed reopens ("cannot open"): the
  // page shows it at its next render, so the two are compared once they agree or time runs out.
  let error = null;
  try {
    await waitFor('the page to show /status device.error', async () => {
      error = (await apiJson(base, '/status')).device.error;
      unplugged = await gone('false');
      return typeof error === 'string' && unplugged.guide.includes(error) && unplugged.live.includes(error);
    }, 10000, 200);
  } catch (_) {
    // reported by the check below, with what the page says
  }
  check(unplugged.noPose && typeof error === 'string' && error.length > 0 && unplugged.guide.includes(error) &&
            /replug it/.test(unplugged.guide) && unplugged.live.includes(error),
        `device gone: an unplugged bridge is said in /status device.error's words ("${unplugged.guide}")`,
        JSON.stringify({ error, unplugged }));
  await page.screenshot({ path: path.join(outDir, 'browser-device-gone.png') });
  await checkAxe(page, 'device disconnected while collecting');
  check(problems.length === 0, 'device gone: no page errors or requests leaving the rig', problems.join('; '));
  await page.close();
}

// ------------------------------------------------------------------ part 13: what the device does

// A bridge on a pty that sends no sample (tests/browser/pty_bridge.py heartbeat|lines): resolves
// to {bridge, ptyPath} once it has named its pty; killed at the end.
async function spawnPtyBridge(mode) {
  const bridge = spawn('python3', [path.join(path.dirname(fileURLToPath(import.meta.url)), 'pty_bridge.py'), mode],
                       { stdio: ['ignore', 'pipe', 'inherit'] });
  daemons.push(bridge);
  cleanups.push(() => bridge.kill('SIGTERM'));
  const ptyPath = await new Promise((resolve, reject) => {
    let out = '';
    bridge.stdout.on('data', (chunk) => {
      out += chunk;
      if (out.includes('\n')) resolve(out.split('\n')[0].trim());
    });
    bridge.on('exit', (code) => reject(new Error(`pty_bridge.py exited (${code}) before naming its pty`)));
  });
  return { bridge, ptyPath };
}

// The page says what the device does, as /status says it: a bridge sending heartbeats has no
// sensor (check the wiring), a device whose every line is refused is told apart from a silent
// one (check the sketch and --format, with the daemon's reason), neither is told to be replugged,
// and a device that takes no commands is not asked GET /device: the panel says why it has no
// controls, with no alert. A Start refused because another client started a session stays on
// screen, naming that session, until the operator acts. The self-test panel follows a bridge
// that went silent after a self-test (the daemon then lets no session take it) and a self-test
// run by another client.
async function partDeviceState(context) {
  const heartbeats = await spawnPtyBridge('heartbeat');
  const hb = await startDaemon('heartbeat', ['--stale-after', '1'], null, '', heartbeats.ptyPath);
  const h = await context.newPage();
  const hProblems = watchPage(h, 'heartbeat', false, '401|404|409|501|504');
  await h.goto(`${hb.base}/`);
  await waitFor('the badge to say no sensor', async () => (await data(h, '#device', 'why')) === 'no-sensor', 20000);
  await h.click('#start');
  await waitFor('collecting', async () => (await text(h, '#state')) === 'collecting');
  const noSensor = 'The bridge answers but no sensor does: check the sensor\'s wiring before turning further';
  await waitFor('the guidance for a bridge without its sensor',
                async () => (await text(h, '#guide-text')).startsWith(noSensor) &&
                            (await text(h, '#live-ready')).startsWith(noSensor), 10000);
  const hStatus = (await apiJson(hb.base, '/status')).device;
  const hSaid = `${await text(h, '#guide-text')} ${await text(h, '#live-ready')} ${await text(h, '#device')}`;
  check(hStatus.sensor === 'none' && !/sends nothing|replug/.test(hSaid) &&
            /not current, no sensor answers/.test(await h.locator('#glyph-now').getAttribute('aria-label')),
        `device state: a bridge sending heartbeats is said to have no sensor, not to be silent ("${await text(h, '#guide-text')}")`,
        JSON.stringify({ device: hStatus, said: hSaid }));
  await checkAxe(h, 'a bridge without its sensor, collecting');
  await h.click('#stop');
  await waitFor('stopped', async () => (await text(h, '#state')) === 'stopped');
  check(hProblems.length === 0, 'device state, heartbeats: no page errors', hProblems.join('; '));
  await h.close();
  await hb.stop();

  // Text lines of 6 numbers under --format ascii: every one refused, so no commands either.
  const lines = await spawnPtyBridge('lines');
  const ascii = await startDaemon('lines', ['--stale-after', '1', '--format', 'ascii'], null, '', lines.ptyPath);
  await waitFor('/status to say the lines are refused',
                async () => /every line refused/.test((await apiJson(ascii.base, '/status')).device.error || ''), 20000, 200);
  const t = await context.newPage();
  const tProblems = watchPage(t, 'lines', false, '401|404|409');
  const asked = [];
  t.on('request', (request) => {
    if (new URL(request.url()).pathname.startsWith('/device')) asked.push(request.url());
  });
  await t.goto(`${ascii.base}/`);
  await waitFor('the badge to say the lines are refused', async () => (await data(t, '#device', 'why')) === 'refused', 20000);
  const refusedGuide = await waitFor('the guidance for refused lines', async () => {
    const guide = await text(t, '#guide-text');
    return guide.startsWith('The device\'s lines are refused (every line refused: ') ? guide : null;
  }, 10000);
  const tStatus = (await apiJson(ascii.base, '/status')).device;
  check(refusedGuide.includes(`the first: ${tStatus.error.split('; the first: ')[1].split('; the latest')[0]}`) && /6 numbers, where a line holds 3/.test(refusedGuide) &&
            /check the sketch on the bridge and the --format/.test(refusedGuide) && !/sends nothing|replug/.test(refusedGuide),
        `device state: refused lines are said with the daemon's reason and what to check ("${refusedGuide}")`,
        JSON.stringify(tStatus));
  // Several statuses later: still no GET /device, and the reason is a note, not an alert.
  const countAt = Number(await data(t, 'body', 'statusCount'));
  await waitFor('four more statuses', async () => Number(await data(t, 'body', 'statusCount')) >= countAt + 4);
  const note = await text(t, '#device-note');
  check(asked.length === 0 && await t.locator('#device-message').isHidden() && typeof tStatus.commands_unavailable === 'string' &&
            note === `No rate, range or self-test controls: ${tStatus.commands_unavailable}.` &&
            await t.locator('#selftest').isDisabled(),
        `device state: a text device is not asked GET /device, and the panel says why it has no controls ("${note}")`,
        JSON.stringify({ asked, message: await text(t, '#device-message') }));
  await checkAxe(t, 'a text device whose lines are refused');
  check(tProblems.length === 0, 'device state, refused lines: no page errors', tProblems.join('; '));
  await t.close();
  await ascii.stop();

  // A Start refused because another client started a session first.
  const { sim, ptyPath } = await spawnPtySim(['--rate', '75']);
  const rig = await startDaemon('refused-start', [], null, '', ptyPath);
  const { page, problems } = await openDevicePage(context, rig.base, 'refused-start', '401|404|409');
  const other = await apiPost(rig.base, '/start', {}, { label: 'operator B' });
  // As if pressed before the page had heard of it: the button is enabled by hand.
  await page.locator('#start').evaluate((button) => {
    button.disabled = false;
    button.click();
  });
  await waitFor('the refused Start on the page', async () => (await data(page, '#error', 'code')) === 'ALREADY_COLLECTING');
  await waitFor('the page to show the other session', async () => (await text(page, '#state')) === 'collecting');
  const heard = Number(await data(page, 'body', 'statusCount'));
  await waitFor('four more statuses', async () => Number(await data(page, 'body', 'statusCount')) >= heard + 4);
  const refusal = await text(page, '#error');
  check(!(await page.locator('#error').isHidden()) && refusal.includes(`another client started session ${other.id} (operator B)`),
        `device state: a refused Start stays on screen once the state changed, naming the other session ("${refusal}")`);
  await page.click('#stop');
  await waitFor('stopped', async () => (await text(page, '#state')) === 'stopped');
  check(await page.locator('#error').isHidden(), 'device state: the refusal goes once the operator acts (Stop)');

  // A self-test, then the bridge silent for over 1 s: no session will take it, and the panel says
  // so once the bridge is back.
  await waitFor('the controls between sessions', async () => !(await page.locator('#selftest').isDisabled()));
  const first = await selfTestFromPage(page);
  await waitFor('the pending self-test', async () => (await data(page, '#selftest-kept', 'pending')) === '1');
  check(first.status === 200 && first.body.session_id === null, 'device state: a self-test between sessions is pending');
  sim.kill('SIGSTOP');
  await waitFor('the bridge silent for over 1.5 s', async () => {
    const d = (await apiJson(rig.base, '/status')).device;
    return d.stale && d.last_frame_age_s > 1.5;
  }, 20000, 100);
  sim.kill('SIGCONT');
  await waitFor('the panel to say no session takes it', async () => (await data(page, '#selftest-kept', 'notTaken')) === '1' &&
                                                                  (await data(page, '#selftest-kept', 'pending')) === '0', 20000);
  const refusedTest = await text(page, '#selftest-kept');
  const { pending_self_tests: listed } = await deviceNow(rig.base);
  check(listed.length === 1 && /went silent/.test(listed[0].not_taken) && refusedTest.includes(listed[0].not_taken) &&
            !/waiting for the next session/.test(refusedTest),
        `device state: after the bridge went silent the panel says the self-test is kept by no session ("${refusedTest}")`);
  await waitFor('the device message to clear', async () => page.locator('#device-message').isHidden(), 10000);
  // Another client runs one: the panel shows it without a reload.
  await apiPost(rig.base, '/selftest', {}, undefined);
  await waitFor('the other client\'s self-test on the panel', async () => (await data(page, '#selftest-kept', 'pending')) === '1', 20000);
  check(/^A self-test is waiting for the next session on /.test(await text(page, '#selftest-kept')),
        `device state: a self-test run by another client shows on the panel ("${await text(page, '#selftest-kept')}")`);
  // While a session collects, another client's self-test shows as it runs and then with its
  // readings, as /status device.self_test reports it, before the session ends.
  const collecting = await apiPost(rig.base, '/start', {}, { label: 'browser self-test elsewhere' });
  await waitFor('collecting', async () => (await text(page, '#state')) === 'collecting');
  // Once the session took the pending test, the page asks the bridge nothing more while it
  // collects and no self-test is new (each GET /device is a command round trip).
  await waitFor('the session to take the pending self-test', async () => (await data(page, '#selftest-kept', 'pending')) === '0', 20000);
  let deviceAsks = 0;
  const countAsks = (request) => {
    if (new URL(request.url()).pathname === '/device') deviceAsks += 1;
  };
  page.on('request', countAsks);
  const heardAt = Number(await data(page, 'body', 'statusCount'));
  await waitFor('eight more statuses', async () => Number(await data(page, 'body', 'statusCount')) >= heardAt + 8);
  page.off('request', countAsks);
  check(deviceAsks === 0, `device state: while collecting with no new self-test the page asks GET /device ${deviceAsks} times`);
  const during = await apiPost(rig.base, '/selftest', {}, undefined);
  const readings = async () => page.evaluate(() => ['x', 'y', 'z'].map((axis) =>
    [document.getElementById(`selftest-pos-${axis}`), document.getElementById(`selftest-neg-${axis}`)]
        .map((td) => (td ? Number.parseInt(td.textContent, 10) : null))));
  const want = ['x', 'y', 'z'].map((axis) => [during.positive_bias[axis], during.negative_bias[axis]]);
  try {
    await waitFor('the other client\'s self-test readings', async () =>
      JSON.stringify(await readings()) === JSON.stringify(want) &&
      (await text(page, '#selftest-limits')).includes(`kept with session ${collecting.id}`), 10000);
  } catch (_) {
    // reported by the check below
  }
  check(JSON.stringify(await readings()) === JSON.stringify(want) && during.session_id === collecting.id &&
            await text(page, '#selftest-verdict') === (during.pass ? 'pass' : 'FAIL') &&
            (await text(page, '#selftest-limits')).includes(`kept with session ${collecting.id}`) &&
            (await text(page, '#state')) === 'collecting',
        `device state: another client's self-test during a session shows its readings and verdict while it collects ` +
            `("${await text(page, '#selftest-verdict')}", ${JSON.stringify(await readings())})`);
  // One that waits for a frozen bridge (504 after 2 s) is said to be running meanwhile: every
  // word of the verdict is recorded in the page as it changes.
  await page.evaluate(() => {
    const verdict = document.getElementById('selftest-verdict');
    window.magcalVerdicts = [verdict.textContent];
    new MutationObserver(() => window.magcalVerdicts.push(verdict.textContent))
        .observe(verdict, { childList: true, characterData: true, subtree: true });
  });
  sim.kill('SIGSTOP');
  const frozen = await fetch(`${rig.base}/selftest`, { method: 'POST' });
  sim.kill('SIGCONT');
  const verdicts = await page.evaluate(() => window.magcalVerdicts);
  await waitFor('the verdict back', async () => (await text(page, '#selftest-verdict')) === (during.pass ? 'pass' : 'FAIL'), 10000);
  check(frozen.status === 504 && verdicts.includes('running… (asked by another client)'),
        `device state: another client's self-test is said to be running while it waits (${verdicts.join(' → ')}), ` +
            'then the newest result again', `status ${frozen.status}`);
  await apiPost(rig.base, '/stop', {}, {});
  check(problems.length === 0, 'device state, refused start and self-tests: no page errors', problems.join('; '));
  await page.close();
  await rig.stop();
}

// ------------------------------------------------------------------ part 6: the daemon's unit

// The page's units follow the daemon's (/status units), here --units mG: the fit-units choice
// names it, the live fit's figures and Earth's range in its field check, the raw plot and the
// result are in mG, and no text on the page says µT.
async function partUnits(context) {
  const { base } = await startDaemon('units', ['--units', 'mG']);
  check((await apiJson(base, '/status')).units === 'mG', 'units: /status says the daemon\'s unit, mG');
  const page = await context.newPage();
  const problems = watchPage(page, 'units');
  await page.goto(`${base}/`);
  await waitFor('the live stream', async () => (await data(page, 'body', 'connection')) === 'live');
  const ownLabel = async () => page.locator('#units option[value=""]').textContent();
  await waitFor('the fit-units choice to name the daemon\'s unit', async () => (await ownLabel()) === 'daemon\'s (mG)');
  check(true, `units: the fit-units choice says "${await ownLabel()}"`);
  const choices = await selectOptions(page, '#units');
  check(choices.join(',') === ',counts,uT,gauss,mG', `units: every unit can be chosen (${choices.join(',')})`);
  await page.click('#start');
  await waitFor('a live fit', async () => (await page.locator('#live-field').count()) > 0, 30000);
  const facts = await text(page, '#live-facts');
  check(/\) mG/.test(facts) && !facts.includes('µT'), `units: the live fit's figures are in mG (${facts})`);
  const fieldCheck = await text(page, '#live-checks tr[data-code="FIELD_OUT_OF_RANGE"] td');
  check(fieldCheck === 'field vs Earth (220–670 mG)', `units: the field check names Earth's range in mG ("${fieldCheck}")`);
  await waitFor('the raw plot in mG', async () => /in mG/.test(await page.locator('#raw-3d').getAttribute('aria-label')));
  check(true, 'units: the raw plot says its samples are in mG');
  await page.click('#stop');
  await waitFor('stopped', async () => (await text(page, '#state')) === 'stopped');
  await page.click('#fit');
  await waitFor('the result on the page', async () => !(await page.locator('#result').isHidden()));
  const resultUnits = await text(page, '#result-units');
  check(resultUnits === 'mG' && (await apiJson(base, '/result')).units === 'mG',
        `units: the result, fitted in the daemon's unit, says ${resultUnits}`);
  // Every text the page shows but the choice of units itself.
  const shown = await page.evaluate(() => {
    const body = document.body.cloneNode(true);
    body.querySelector('#units').remove();
    return body.textContent;
  });
  check(!shown.includes('µT'), 'units: no text on the page says µT', shown.match(/.{0,60}µT.{0,20}/)?.[0]);
  check(problems.length === 0, 'units: no page errors or requests leaving the rig', problems.join('; '));
  await page.close();
}

// ------------------------------------------------------------------ part 7: a long history

// More sessions than the history shows at first: it says how many there are, shows them all when
// asked, and each row's samples CSV is that session's (GET /sessions/{id}/samples).
const HISTORY_SESSIONS = 23;  // above the 20 rows shown at first
const HISTORY_SAMPLES = 5;    // per session: 25 ms each at 200 Hz

async function partHistory(context) {
  const { base } = await startDaemon('history');
  for (let i = 0; i < HISTORY_SESSIONS; ++i) {
    await apiPost(base, '/start', {}, { label: `unit ${i}`, max_samples: HISTORY_SAMPLES });
    await waitFor(`session ${i} to stop at ${HISTORY_SAMPLES} samples`,
                  async () => (await apiJson(base, '/status')).state === 'stopped');
  }
  const sessions = (await apiJson(base, '/sessions')).sessions;
  check(sessions.length === HISTORY_SESSIONS, `history: ${sessions.length} sessions stored`);
  const page = await context.newPage();
  const problems = watchPage(page, 'history');
  await page.goto(`${base}/`);
  const rows = () => page.locator('#history tr[data-session]').count();
  await waitFor('the history', async () => (await rows()) > 0);
  const count = await text(page, '#history-count');
  const more = page.locator('#history-all');
  check((await rows()) === 20 && count === `the newest 20 of ${HISTORY_SESSIONS} sessions` &&
        await more.isVisible() && (await more.textContent()) === `show all (${HISTORY_SESSIONS})`,
        `history: the newest 20 rows, "${count}", and "${await more.textContent()}"`);
  await more.click();
  await waitFor('every session in the history', async () => (await rows()) === HISTORY_SESSIONS);
  const ids = await page.locator('#history tr[data-session]').evaluateAll(
    (trs) => trs.map((tr) => tr.dataset.session));
  check(ids.join() === sessions.map((s) => s.id).join() && await more.isHidden() &&
        (await text(page, '#history-count')) === `${HISTORY_SESSIONS} sessions`,
        `history: "show all" lists all ${ids.length} sessions, newest first, and hides itself`);
  const oldest = sessions[sessions.length - 1].id;
  const [name, body] = await downloadText(page, `#history tr[data-session="${oldest}"] a[data-format="samples"]`);
  const expected = await apiText(base, `/sessions/${oldest}/samples`);
  check(body === expected && csvRows(body) === HISTORY_SAMPLES && name === `magcal-${oldest}-samples.csv` &&
        body !== await apiText(base, '/samples'),
        `history: the oldest session's CSV (${name}, ${csvRows(body)} rows) equals GET /sessions/${oldest}/samples`);
  await checkAxe(page, 'history: all sessions');
  check(problems.length === 0, 'history: no page errors or requests leaving the rig', problems.join('; '));
  await page.close();
}

// ------------------------------------------------------------------ part 5: the device panel

// What GET /device says, read by the test itself (the page's panel must show the same).
async function deviceNow(base) {
  return waitFor('GET /device', async () => {
    const response = await fetch(`${base}/device`);
    return response.ok ? response.json() : null;
  }, 20000, 200);
}

async function selectOptions(page, selector) {
  return page.locator(`${selector} option`).evaluateAll((options) => options.map((o) => o.value));
}

// The panel on a page: waits until it shows the chip GET /device names.
async function openDevicePage(context, base, tag, statuses) {
  const page = await context.newPage();
  const problems = watchPage(page, tag, false, statuses);
  await page.goto(`${base}/`);
  await waitFor('the live stream', async () => (await data(page, 'body', 'connection')) === 'live');
  const device = await deviceNow(base);
  await waitFor('the device panel', async () => (await page.locator('#device-chip').count()) > 0 &&
                                              (await text(page, '#device-chip')) === device.chip, 20000);
  return { page, problems, device };
}

// Runs the self-test from the page; returns the daemon's reply (as the page received it).
async function selfTestFromPage(page) {
  const [response] = await Promise.all([
    page.waitForResponse((r) => new URL(r.url()).pathname === '/selftest', { timeout: 20000 }),
    page.click('#selftest'),
  ]);
  return { status: response.status(), body: await response.json() };
}

// The rate and range controls offer exactly the chip's values, a rate changed from the page
// reaches the frames (the session's measured rate in /status), the controls are disabled while a
// session collects (a 409 forced through says so), and the self-test passes on the healthy
// simulator, fails with its reason on a stuck axis, is a plain "not supported" on a QMC5883L
// and a plain "did not answer" when the bridge is frozen (504).
async function partDevice(context) {
  const { base } = await startDaemon('device', [], null, ',rate=75');
  const { page, problems, device } = await openDevicePage(context, base, 'device', '401|404|409');
  const shown = {
    firmware: await text(page, '#device-firmware'),
    chip_id: await text(page, '#device-chip-id'),
    rate: await text(page, '#device-rate-hz'),
    range: await text(page, '#device-range-now'),
  };
  check(shown.firmware === device.firmware && shown.chip_id === device.chip_id &&
            shown.rate === `${device.rate_hz} Hz` && shown.range.includes(`±${device.range_ga} G`) &&
            shown.range.includes(`code ${device.range}`),
        `device: the panel shows GET /device (firmware ${shown.firmware}, ${device.chip} ${shown.chip_id}, ` +
            `${shown.rate}, ${shown.range})`, JSON.stringify({ shown, device }));
  const rates = await selectOptions(page, '#device-rate');
  const ranges = await selectOptions(page, '#device-range');
  check(JSON.stringify(rates) === JSON.stringify(device.supported.rates_hz.map(String)) &&
            JSON.stringify(ranges) === JSON.stringify(device.supported.ranges.map((r) => String(r.range))),
        `device: the controls offer only the chip's values (rates ${rates.join(', ')} Hz; range codes ${ranges.join(', ')})`);
  await checkAxe(page, 'device panel, idle');

  // The fastest rate the chip has, which is not the one it runs at.
  const newRate = Math.max(...device.supported.rates_hz);
  check(newRate !== device.rate_hz, `device: ${newRate} Hz differs from the rate now (${device.rate_hz} Hz)`);
  await page.selectOption('#device-rate', String(newRate));
  await page.click('#device-apply');
  await waitFor('the new rate on the panel', async () => (await text(page, '#device-rate-hz')) === `${newRate} Hz`);
  check((await deviceNow(base)).rate_hz === newRate && await page.locator('#device-message').isHidden(),
        `device: Apply set the rate to ${newRate} Hz (GET /device agrees)`);
  check(await page.evaluate(() => document.activeElement && document.activeElement.id) === 'device-apply',
        'device: the focus stays on Apply after its request');

  // A self-test with no session waits for the next one: the panel says so, also from GET /device
  // after a reload, and once a session starts it names the session that took it.
  const pending = await selfTestFromPage(page);
  await waitFor('the pending self-test on the panel', async () => (await data(page, '#selftest-kept', 'pending')) === '1');
  const waiting = await text(page, '#selftest-kept');
  const limitsLine = await text(page, '#selftest-limits');
  check(pending.status === 200 && pending.body.session_id === null && /^A self-test is waiting for the next session on /.test(waiting) &&
            waiting.includes(pending.body.bridge.path) && /waiting for the next session/.test(limitsLine),
        `device: a self-test with no session is said to be pending ("${waiting}"; "${limitsLine}")`);
  await page.reload();
  await waitFor('the pending self-test after a reload', async () => (await data(page, '#selftest-kept', 'pending')) === '1', 20000);
  const reloaded = await text(page, '#selftest-kept');
  check(reloaded === waiting && (await deviceNow(base)).pending_self_tests.length === 1,
        `device: after a reload the pending self-test comes from GET /device ("${reloaded}")`);
  await waitFor('the controls after the reload', async () => !(await page.locator('#device-apply').isDisabled()));

  await page.click('#start');
  await waitFor('collecting', async () => (await text(page, '#state')) === 'collecting');
  const sessionId = (await apiJson(base, '/status')).session.id;
  await waitFor('the session to take the self-test', async () => (await data(page, '#selftest-kept', 'pending')) === '0', 20000);
  const taken = await text(page, '#selftest-kept');
  const afterStart = await deviceNow(base);
  check(taken.startsWith(`Session ${sessionId} keeps a self-test (pass at `) && afterStart.pending_self_tests.length === 0 &&
            afterStart.self_tests.length === 1 && afterStart.self_tests[0].session_id === sessionId,
        `device: once a session starts, the pending self-test is the session's ("${taken}")`);
  // The frames' rate as the daemon measures it: within 15 % of the new rate, far from the old.
  const measured = await waitFor(`the session's rate near ${newRate} Hz`, async () => {
    const session = (await apiJson(base, '/status')).session;
    return session && session.samples >= newRate && Math.abs(session.rate_hz - newRate) < 0.15 * newRate ? session : null;
  }, 30000, 250);
  check(Math.abs(measured.rate_hz - device.rate_hz) > 0.15 * newRate,
        `device: the new rate reaches the frames (/status session.rate_hz ${measured.rate_hz.toFixed(1)} Hz ` +
            `after ${measured.samples} samples; it was ${device.rate_hz} Hz)`);

  const disabled = await page.locator('#device-rate, #device-range, #device-apply').evaluateAll((els) => els.map((el) => el.disabled));
  const note = await text(page, '#device-note');
  check(disabled.every(Boolean) && /collecting/.test(note),
        `device: while a session collects the rate and range controls are disabled ("${note}")`);
  // Forced through (as a second tab could): the daemon's 409 is shown as such.
  await page.evaluate((rate) => {
    for (const id of ['device-rate', 'device-apply']) document.getElementById(id).disabled = false;
    document.getElementById('device-rate').value = String(rate);
    document.getElementById('device-apply').click();
  }, device.rate_hz);
  await waitFor('the 409 on the panel', async () => (await data(page, '#device-message', 'code')) === 'COLLECTING', 10000);
  const conflict = await text(page, '#device-message');
  check(/session is collecting/.test(conflict) && /Stop it first/.test(conflict),
        `device: a change while collecting shows the 409 ("${conflict}")`);

  const healthy = await selfTestFromPage(page);
  await waitFor('the self-test on the panel', async () => (await text(page, '#selftest-verdict')) !== 'running…' &&
                                                        !(await page.locator('#selftest-result').isHidden()));
  const readings = {};
  for (const axis of ['x', 'y', 'z']) {
    readings[axis] = [Number(await text(page, `#selftest-pos-${axis}`)), Number(await text(page, `#selftest-neg-${axis}`))];
  }
  const caption = await text(page, '#selftest-table caption');
  const sameReadings = ['x', 'y', 'z'].every((a) => readings[a][0] === healthy.body.positive_bias[a] &&
                                                     readings[a][1] === healthy.body.negative_bias[a]);
  check(healthy.status === 200 && healthy.body.pass === true && await data(page, '#selftest-verdict', 'pass') === 'true' &&
            await text(page, '#selftest-verdict') === 'pass' && sameReadings &&
            caption.includes(`${healthy.body.limits.low}..${healthy.body.limits.high}`) &&
            await page.locator('#selftest-reasons li').count() === 0,
        `device: the self-test passes on the healthy simulator, shown with its readings ` +
            `(+ ${['x', 'y', 'z'].map((a) => readings[a][0]).join(', ')}; − ${['x', 'y', 'z'].map((a) => readings[a][1]).join(', ')}) ` +
            `and limits ${healthy.body.limits.low}..${healthy.body.limits.high} ${healthy.body.limits.units}`,
        JSON.stringify({ readings, caption, reply: healthy.body }));
  await checkAxe(page, 'device panel, collecting, self-test passed');
  // The first screen while collecting, with the self-test's result (the README's screenshot).
  await page.evaluate(() => window.scrollTo(0, 0));
  await page.screenshot({ path: path.join(outDir, 'browser-collecting.png') });
  await page.emulateMedia({ colorScheme: 'dark' });
  await page.screenshot({ path: path.join(outDir, 'browser-device-dark.png') });
  await page.emulateMedia({ colorScheme: 'light' });
  await page.click('#stop');
  await waitFor('stopped', async () => (await text(page, '#state')) === 'stopped');
  await waitFor('the controls again', async () => !(await page.locator('#device-apply').isDisabled()));
  check(await page.locator('#device-message').isHidden(),
        'device: after Stop the rate and range can be changed again, and the 409 message is gone');
  check(problems.length === 0, 'device: no page errors or requests leaving the rig', problems.join('; '));
  await page.close();

  // A failing sensor: the y axis stuck.
  const stuck = await startDaemon('stuck', [], null, ',rate=75,stuck=y');
  const broken = await openDevicePage(context, stuck.base, 'stuck', '401|404|409');
  const failed = await selfTestFromPage(broken.page);
  await waitFor('the failed self-test on the panel', async () => (await text(broken.page, '#selftest-verdict')) === 'FAIL');
  const reasons = await broken.page.locator('#selftest-reasons li').allTextContents();
  const outside = await broken.page.locator('#selftest-table td[data-inside="false"]').evaluateAll((tds) => tds.map((td) => td.id));
  check(failed.body.pass === false && reasons.length > 0 && JSON.stringify(reasons) === JSON.stringify(failed.body.reasons) &&
            reasons.some((r) => r.startsWith('y ')) && outside.includes('selftest-pos-y') && outside.includes('selftest-neg-y'),
        `device: a stuck y axis fails the self-test with the reason on the page ("${reasons.join('; ')}")`,
        JSON.stringify({ reasons, outside, reply: failed.body }));
  await checkAxe(broken.page, 'device panel, self-test failed');
  check(broken.problems.length === 0, 'device, stuck: no page errors', broken.problems.join('; '));
  await broken.page.close();
  await stuck.stop();

  // A QMC5883L: its own rates, and no self-test (501), said plainly.
  const qmc = await startDaemon('qmc', [], null, ',chip=qmc5883l,gain=0,rate=50');
  const q = await openDevicePage(context, qmc.base, 'qmc', '401|404|409|501');
  const qRates = await selectOptions(q.page, '#device-rate');
  check(JSON.stringify(qRates) === JSON.stringify(q.device.supported.rates_hz.map(String)) &&
            JSON.stringify(qRates) !== JSON.stringify(rates),
        `device, qmc5883l: the rate control offers its own rates (${qRates.join(', ')} Hz)`);
  const unsupported = await selfTestFromPage(q.page);
  await waitFor('the 501 on the panel', async () => (await data(q.page, '#device-message', 'code')) === 'NOT_SUPPORTED');
  const plain = await text(q.page, '#device-message');
  check(unsupported.status === 501 && plain.startsWith('self-test: Not supported by this device.') && plain.includes('qmc5883l'),
        `device, qmc5883l: the self-test's 501 is a plain message ("${plain}")`);
  check(q.problems.length === 0, 'device, qmc5883l: no page errors', q.problems.join('; '));
  await q.page.close();
  await qmc.stop();

  // A simulator paced at a rate the chip has not (200 Hz on an HMC5883L): GET /device flags it
  // simulated_rate, and the panel and the rate control (shortly) say so instead of passing it off as
  // the chip's.
  const paced = await startDaemon('paced');
  const p = await openDevicePage(context, paced.base, 'paced', '401|404|409|503');
  const pacedRate = await text(p.page, '#device-rate-hz');
  const pacedFirst = await p.page.locator('#device-rate option').first().textContent();
  const simulatedText = `${SIM_RATE_HZ} Hz (simulated; the chip has no such rate)`;
  check(p.device.simulated_rate === true && p.device.rate_hz === SIM_RATE_HZ && pacedRate === simulatedText &&
            pacedFirst === `${SIM_RATE_HZ} Hz (simulated)` && !p.device.supported.rates_hz.includes(SIM_RATE_HZ),
        `device, simulated rate: the panel says "${pacedRate}", the rate control "${pacedFirst}"`,
        JSON.stringify({ pacedRate, pacedFirst, device: p.device }));
  // A stop of magcald answers a device command 503 DEVICE_UNAVAILABLE, "magcald is stopping: ...";
  // the page says that, not "not connected". Played by the route with the daemon's words: the test
  // cannot tell when the page's request has been read by the daemon, and one not yet read when the
  // stop closes the listener loses its connection instead (tests/daemon, device_e2e_test.cpp,
  // holds the pty's other end and asserts the daemon's reply).
  const unavailable = async (message) => {
    await p.page.route('**/selftest', (route) => route.fulfill({
      status: 503, contentType: 'application/json',
      body: JSON.stringify({ error: { code: 'DEVICE_UNAVAILABLE', message } }),
    }));
    await selfTestFromPage(p.page);
    await p.page.unroute('**/selftest');
    await waitFor('the 503 on the panel', async () => (await text(p.page, '#device-message')).includes(message));
    return text(p.page, '#device-message');
  };
  const stopping = await unavailable('magcald is stopping: the device is closed and self_test was not answered');
  const unplugged = await unavailable('the device is not connected');
  check(stopping.startsWith('self-test: The daemon is stopping') && !/not connected/.test(stopping) &&
            unplugged.startsWith('self-test: The device is not connected.'),
        `device: a 503 of a stop is said as one ("${stopping}"), an unplugged device as such ("${unplugged}")`);
  check(p.problems.length === 0, 'device, simulated rate: no page errors', p.problems.join('; '));
  await p.page.close();
  await paced.stop();

  // A bridge that stops answering: magcal-sim on a pty, frozen with SIGSTOP after it identified.
  const { sim, ptyPath } = await spawnPtySim(['--rate', '75', '--gain', '2']);
  const frozen = await startDaemon('frozen', [], null, '', ptyPath);
  await waitFor('the bridge identified', async () => (await apiJson(frozen.base, '/status')).device.bridge !== null, 20000, 200);
  const f = await openDevicePage(context, frozen.base, 'frozen', '401|404|409|504');
  sim.kill('SIGSTOP');
  const timedOut = await selfTestFromPage(f.page);
  await waitFor('the 504 on the panel', async () => (await data(f.page, '#device-message', 'code')) === 'BRIDGE_TIMEOUT');
  const late = await text(f.page, '#device-message');
  check(timedOut.status === 504 && late.startsWith('self-test: The bridge did not answer in time'),
        `device: a bridge that does not answer gives a plain message ("${late}")`);
  sim.kill('SIGCONT');
  check(f.problems.length === 0, 'device, frozen bridge: no page errors', f.problems.join('; '));
  await f.page.close();
  await frozen.stop();
}

// ------------------------------------------------------------------ part 3: daemon restart

// The daemon stopped (SIGTERM) and started again with the page open: at once everything live is
// marked stale, the banner says since when, the buttons are disabled, a request that failed says
// so; retries back off; after the restart everything is live again and the stale error is gone.
async function partRestart(context) {
  const daemon = await startDaemon('restart');
  const { base } = daemon;
  const page = await context.newPage();
  const problems = watchPage(page, 'restart', true);
  const attempts = [];  // times of the page's /events requests
  page.on('request', (request) => {
    if (new URL(request.url()).pathname === '/events') attempts.push(Date.now());
  });
  await page.goto(`${base}/`);
  await waitFor('the live stream', async () => (await data(page, 'body', 'connection')) === 'live');
  await page.click('#start');
  await waitFor('samples arriving', async () => Number(await text(page, '#samples')) >= 50, 30000);
  check(!(await page.locator('#stop').isDisabled()), 'restart: Stop is enabled while collecting');

  const killedAt = Date.now();
  const how = await daemon.stop('SIGTERM');
  check(how.code === 0, `restart: magcald stopped on SIGTERM (${JSON.stringify(how)})`);
  await waitFor('the page to see the daemon gone', async () => (await data(page, 'body', 'connection')) === 'down', 5000, 50);
  const seenMs = Date.now() - killedAt;
  const banner = await text(page, '#conn-banner');
  check(!(await page.locator('#conn-banner').isHidden()) && /^Daemon unreachable since \d\d:\d\d:\d\d/.test(banner),
        `restart: the banner says since when (“${banner}”), ${seenMs} ms after the daemon exited`);
  const live = await page.locator('.live').evaluateAll((els) => els.map((el) => [el.id || el.className, el.dataset.stale,
                                                                                   getComputedStyle(el).filter]));
  check(live.length >= 8 && live.every(([, stale, filter]) => stale === 'true' && filter.includes('grayscale')),
        `restart: all ${live.length} live figures are marked stale and greyed`, JSON.stringify(live));
  const disabled = await page.locator('#start, #stop, #fit').evaluateAll((els) => els.map((el) => el.disabled));
  check(disabled.every(Boolean), 'restart: Start, Stop and Fit are disabled while the daemon is unreachable');
  check(await data(page, '#device', 'connected') === 'unknown' && await text(page, '#frame-age') === '—',
        'restart: the device and the last-frame age are unknown, not frozen');

  // A request made while it is down (Enter in a form) fails and says so.
  await page.locator('#fit-form').evaluate((form) => form.requestSubmit());
  await waitFor('the network error', async () => !(await page.locator('#error').isHidden()), 5000);
  const error = await text(page, '#error');
  check(await data(page, '#error', 'code') === 'NETWORK', `restart: the failed request is shown ("${error}")`);

  // Retries back off: each wait about twice the one before (jitter is ±10 %).
  await waitFor('four retries', async () => attempts.filter((t) => t > killedAt).length >= 4, 30000);
  const times = attempts.filter((t) => t > killedAt);
  const gaps = times.slice(1).map((t, i) => t - times[i]);
  check(gaps.slice(0, 3).every((gap, i) => i === 0 || gap >= 1.5 * gaps[i - 1]),
        `restart: retries back off (gaps ${gaps.join(', ')} ms)`);
  // After the timing check: axe blocks the page's main thread for a while.
  await checkAxe(page, 'daemon unreachable');
  await page.screenshot({ path: path.join(outDir, 'browser-unreachable.png') });

  const again = await startDaemon('restart', [], daemon);
  const restartedAt = Date.now();
  await waitFor('the page to reconnect', async () => (await data(page, 'body', 'connection')) === 'live', 20000, 50);
  check(true, `restart: the page reconnected ${Date.now() - restartedAt} ms after the daemon answered again`);
  const status = await apiJson(again.base, '/status');
  await waitFor('the state after the restart', async () => (await text(page, '#state')) === status.state);
  check(await page.locator('#conn-banner').isHidden(), 'restart: the banner is gone');
  const stale = await page.locator('[data-stale]').count();
  check(stale === 0, `restart: nothing is marked stale any more (${stale})`);
  check(await page.locator('#error').isHidden(), 'restart: the network error is cleared once the daemon is reachable');
  check(status.session.stop_reason === 'daemon_restart' && !(await page.locator('#start').isDisabled()) &&
            await page.locator('#stop').isDisabled() && !(await page.locator('#fit').isDisabled()),
        `restart: buttons follow the restarted daemon (session ${status.session.state}, ${status.session.stop_reason})`);
  check(await data(page, '#device', 'connected') === 'true', 'restart: the device pill is live again');
  // The stopped session gets no live fit again: the map's estimate says why, not "until the first".
  await waitFor('the map after the restart', async () => (await data(page, '#coverage', 'source')) === 'estimate');
  const source = await text(page, '#coverage-source');
  check(/restart/.test(source) && !/until the first live fit/.test(source),
        `restart: the map words the stopped session's estimate for what it is ("${source}")`);
  check(problems.length === 0, 'restart: no page errors or requests leaving the rig', problems.join('; '));
  await page.close();
}

// ------------------------------------------------------------------ part 12: one coverage

// The page shows one coverage figure, the session's (/status session.coverage): a session
// auto-stopped at a coverage target shows on the card, the map, the guidance and the history
// the figure it stopped on, at or above the target, as /status and /sessions say it; once
// fitted, the result's, everywhere alike. A session cut before its first live fit shows its
// estimate, said to be one on the card and in the history.
const AUTO_STOP_PERCENT = 60;
async function partCoverage(context) {
  const { base } = await startDaemon('coverage');
  const page = await context.newPage();
  const problems = watchPage(page, 'coverage');
  await page.goto(`${base}/`);
  await waitFor('the live stream', async () => (await data(page, 'body', 'connection')) === 'live');
  await page.click('#start-form details.options summary');
  await page.fill('#auto-stop', String(AUTO_STOP_PERCENT));
  await page.click('#start');
  await waitFor('the session to auto-stop', async () => (await text(page, '#state')) === 'stopped', 60000, 250);
  const session = (await apiJson(base, '/status')).session;
  const listed = (await apiJson(base, '/sessions')).sessions.find((s) => s.id === session.id);
  check(session.stop_reason === 'coverage' && session.auto_stop_coverage === AUTO_STOP_PERCENT / 100 &&
            session.coverage.source === 'live_fit' && session.coverage.fraction >= AUTO_STOP_PERCENT / 100,
        `coverage: the session auto-stopped on its live fit's ${session.coverage.fraction} ` +
            `(target ${AUTO_STOP_PERCENT / 100})`, JSON.stringify(session.coverage));
  check(listed && listed.coverage.hit === session.coverage.hit,
        'coverage: /sessions holds the coverage /status says', JSON.stringify(listed && listed.coverage));

  // What the page shows of one coverage: the card's figure, the map's regions and source, whether
  // it says "estimate", the guidance and the session's history row.
  const shown = (id) => page.evaluate((rowId) => {
    const tr = document.querySelector(`#history tr[data-session="${rowId}"]`);
    const map = document.getElementById('coverage');
    return { card: document.getElementById('coverage-pct').textContent, hit: Number(map.dataset.hit),
             source: map.dataset.source, estimate: !document.getElementById('coverage-estimate').hidden,
             guide: document.getElementById('guide-text').textContent,
             history: tr ? tr.cells[3].textContent : '' };
  }, id);
  const expect = (coverage, estimate) => ({
    card: `${(100 * coverage.fraction).toFixed(0)} %`, hit: coverage.regions_hit, source: coverage.source,
    estimate, history: `${(100 * coverage.fraction).toFixed(0)} %${estimate ? ' (estimate)' : ''}`,
  });
  const sameAs = (got, want) => Object.keys(want).every((k) => got[k] === want[k]);
  let want = expect(session.coverage, false);
  let got = {};
  try {
    await waitFor('the page to show the session\'s coverage', async () => sameAs(got = await shown(session.id), want), 10000);
  } catch (_) {
    // reported by the check below, with both
  }
  const missed = session.coverage.regions_total - session.coverage.regions_hit;
  check(sameAs(got, want) && Number.parseInt(got.card, 10) >= AUTO_STOP_PERCENT &&
            got.guide.includes(`(${missed} regions of the sphere not seen)`),
        `coverage: the card, map, guidance and history show the ${got.card} it auto-stopped on`,
        `page ${JSON.stringify(got)}\nwanted ${JSON.stringify(want)}`);
  await checkAxe(page, 'auto-stopped at a coverage target');

  // Fitted, the session's coverage is the result's; the page follows it everywhere.
  const seq = (await apiJson(base, '/status')).latest_result;
  await page.click('#fit');
  await waitFor('the fit', async () => {
    const status = await apiJson(base, '/status');
    return status.latest_result && (!seq || status.latest_result.result_seq !== seq.result_seq);
  }, 20000);
  const fitted = (await apiJson(base, '/status')).session;
  const result = await apiJson(base, `/sessions/${session.id}/result`);
  check(fitted.coverage.source === 'result' && fitted.coverage.hit === result.coverage.hit,
        `coverage: once fitted the session's coverage is the result's (${fitted.coverage.fraction})`);
  want = expect(fitted.coverage, false);
  try {
    await waitFor('the page to show the result\'s coverage', async () => sameAs(got = await shown(session.id), want), 10000);
  } catch (_) {
    // reported by the check below, with both
  }
  check(sameAs(got, want), `coverage: the card, map and history show the result's ${got.card}`,
        `page ${JSON.stringify(got)}\nwanted ${JSON.stringify(want)}`);

  // Cut before its first live fit (50 samples): the estimate, and said so.
  const early = await apiPost(base, '/start', {}, { label: 'browser coverage early', max_samples: 30 });
  await waitFor('the early session to stop', async () => (await apiJson(base, '/status')).session.state === 'stopped', 20000);
  const estimate = (await apiJson(base, '/status')).session;
  check(estimate.id === early.id && estimate.coverage.source === 'estimate',
        `coverage: a session of 30 samples has only the estimate (${estimate.coverage.fraction})`);
  want = expect(estimate.coverage, true);
  try {
    await waitFor('the page to show the estimate', async () => sameAs(got = await shown(early.id), want), 10000);
  } catch (_) {
    // reported by the check below, with both
  }
  const earlier = await page.locator(`#history tr[data-session="${session.id}"] td:nth-child(4)`).textContent();
  check(sameAs(got, want) && earlier === expect(fitted.coverage, false).history,
        `coverage: the estimate is said to be one on the card and in the history ("${got.history}"); ` +
            `the fitted session's row keeps ${earlier}`,
        `page ${JSON.stringify(got)}\nwanted ${JSON.stringify(want)}`);
  await checkAxe(page, 'a session shown by its estimate');
  check(problems.length === 0, 'coverage: no page errors or requests leaving the rig', problems.join('; '));
  await page.close();
}

// ------------------------------------------------------------------ part 9: stop reasons

// Stop reasons in words: an HMC5883L bridge's pty swapped for a QMC5883L one behind the path
// magcald opens (a symlink, as udev's by-id link) stops the session collecting across the swap
// with chip_changed; the status line, the session's history row and the live card say why in
// the page's words (web/static/stop_reasons.js), never the code. A session cut by its sample
// limit before its first live fit is said so under the map too. A code the page has no words
// for shows as itself.
async function partReasons(context) {
  const linkDir = fs.mkdtempSync(path.join(os.tmpdir(), 'magcal-browser-bridge-'));
  cleanups.push(() => fs.rmSync(linkDir, { recursive: true, force: true }));
  const link = path.join(linkDir, 'bridge');
  const plugIn = (ptyPath) => {  // replaced in one rename, so magcald never finds no link
    fs.rmSync(`${link}.new`, { force: true });
    fs.symlinkSync(ptyPath, `${link}.new`);
    fs.renameSync(`${link}.new`, link);
  };
  const hmc = await spawnPtySim(['--rate', '160']);
  plugIn(hmc.ptyPath);
  const { base } = await startDaemon('reasons', ['--reconnect-max', '0.2'], null, '', link);
  const page = await context.newPage();
  const problems = watchPage(page, 'reasons');
  await page.goto(`${base}/`);
  await waitFor('the HMC5883L bridge connected', async () => (await data(page, '#device', 'connected')) === 'true', 20000);
  const words = await page.evaluate(async () => (await import('/static/stop_reasons.js')).STOP_REASONS);
  await page.click('#start');
  // The live card speaks of a stopped session only when it had a live fit.
  await waitFor('a live fit', async () => (await data(page, '#live-card', 'state')) !== 'none', 30000);
  const id = (await apiJson(base, '/status')).session.id;
  hmc.sim.kill('SIGKILL');
  const qmc = await spawnPtySim(['--rate', '50', '--chip', 'qmc5883l']);
  plugIn(qmc.ptyPath);
  await waitFor('the session to stop', async () => (await text(page, '#state')) === 'stopped', 30000);
  const stopped = (await apiJson(base, '/status')).session;
  check(stopped.id === id && stopped.stop_reason === 'chip_changed',
        `reasons: the QMC5883L plugged in stopped the HMC5883L session (${stopped.stop_reason})`);
  const row = (session) => page.locator(`#history tr[data-session="${session}"] td:nth-child(2)`);
  const shown = async (session) => ({
    status: await text(page, '#stop-reason'),
    history: await row(session).count() ? await row(session).textContent() : '',
    live: await text(page, '#live-ready'),
    map: await text(page, '#coverage-source'),
  });
  const said = words.chip_changed;
  let chip = {};
  try {
    await waitFor('the words on the page', async () => {
      chip = await shown(id);
      return chip.history.includes(said) && chip.live.includes(said);
    }, 10000);
  } catch (_) {
    // reported by the check below, with what the page says
  }
  check(chip.status === said && chip.history === `stopped: ${said}` &&
            chip.live.startsWith(`Session stopped: ${said}. This was its last live fit`) &&
            !/chip_changed/.test(Object.values(chip).join(' ')),
        `reasons: the status line, history and live card say "${said}"`, JSON.stringify(chip));
  await checkAxe(page, 'stop reason in words');

  // No live fit comes before 50 samples: a session cut at 30 is shown by its estimate.
  const early = await apiPost(base, '/start', {}, { label: 'browser reasons early', max_samples: 30 });
  await waitFor('the early session to stop', async () => (await apiJson(base, '/status')).session.state === 'stopped', 20000);
  check((await apiJson(base, '/status')).session.stop_reason === 'max_samples', 'reasons: the early session stopped at max_samples');
  let limit = {};
  try {
    await waitFor('the early session\'s words', async () => {
      limit = await shown(early.id);
      return limit.status === words.max_samples && limit.history.includes(words.max_samples) &&
          limit.map.includes(words.max_samples);
    }, 10000);
  } catch (_) {
    // reported by the check below, with what the page says
  }
  check(limit.status === words.max_samples && limit.history === `stopped: ${words.max_samples}` &&
            limit.map.includes(`the session stopped (${words.max_samples}) before its first live fit`) &&
            (await data(page, '#live-card', 'state')) === 'none' && !/max_samples/.test(Object.values(limit).join(' ')),
        `reasons: a session cut by its limit says "${words.max_samples}", under the map too`, JSON.stringify(limit));
  const chipRow = await row(id).textContent();
  check(chipRow === `stopped: ${said}`, `reasons: the earlier session's row still says why it stopped ("${chipRow}")`);

  const unknown = await page.evaluate(async () => (await import('/static/stop_reasons.js')).stopReasonWords('a_newer_reason'));
  check(unknown === 'a_newer_reason', `reasons: a code the page has no words for shows as itself ("${unknown}")`);
  check(problems.length === 0, 'reasons: no page errors or requests leaving the rig', problems.join('; '));
  await page.close();
}

// ------------------------------------------------------------------ part 10: a prior

// A fit with a prior whose K does not fit the samples (the diagonal model's K: the simulator's
// soft iron is sheared, 0.12 off the diagonal): the result names the prior session and that K was kept, and the
// guidance asks for a fit without the prior, not for a new session; the page's Fit (no prior) on
// the same samples is good. Every issue code gets its own advice. "Sensor now" is current only
// while a session collects, and a verification goes when the next session starts.
async function partPrior(context) {
  const { base } = await startDaemon('prior');
  const page = await context.newPage();
  const problems = watchPage(page, 'prior');
  await page.goto(`${base}/`);
  await waitFor('the live stream', async () => (await data(page, 'body', 'connection')) === 'live');
  const glyph = async () => ({
    current: await data(page, '#glyph-now', 'current'), caption: await text(page, '#glyph-now-caption'),
    label: await page.locator('#glyph-now').getAttribute('aria-label'), marker: await data(page, '#coverage', 'marker'),
  });
  const session = await apiPost(base, '/start', {}, { label: 'browser prior', max_samples: 1500 });
  await waitFor('the sensor now while collecting', async () => (await glyph()).current === 'true', 20000);
  const collecting = await glyph();
  check(collecting.caption === 'sensor now' && /along the sensor's/.test(collecting.label) && collecting.marker !== '',
        `prior: while collecting the sensor-now glyph and the marker are current ("${collecting.label}")`);
  await waitFor('the session to stop at its limit', async () => (await text(page, '#state')) === 'stopped', 30000);
  await waitFor('the glyph after the stop', async () => (await data(page, '#glyph-now', 'current')) === 'false', 5000);
  const stopped = await glyph();
  check(stopped.caption === 'sensor: not current' && /not current, no session collects/.test(stopped.label) &&
            stopped.marker === '',
        `prior: after the stop no sample is fetched, and the glyph and marker are not shown as current`,
        JSON.stringify(stopped));

  await apiPost(base, '/fit', {}, { model: 'diagonal' });
  const mismatch = await apiPost(base, '/fit', {}, { prior: session.id });
  const codes = mismatch.quality.issues.map((issue) => issue.code);
  check(codes.includes('PRIOR_MISMATCH') && mismatch.quality.verdict === 'poor' && mismatch.prior.session_id === session.id,
        `prior: a diagonal K as the prior does not fit (verdict ${mismatch.quality.verdict}, ${codes.join(', ')})`);
  // The session was turned through the sphere: the fit says to fit it again without the prior,
  // in its remedy and its message alike.
  const mismatchMessage = mismatch.quality.issues.find((issue) => issue.code === 'PRIOR_MISMATCH').message;
  check(mismatch.quality.prior_remedy === 'fit_without_prior' && /fit them again without the prior/.test(mismatchMessage) &&
            !/full rotation/.test(mismatchMessage),
        `prior: the fit asks for a fit without the prior of a session that covers the sphere (${mismatch.quality.prior_remedy})`,
        mismatchMessage);
  await waitFor('the prior fit on the page', async () => (await data(page, '#verdict', 'verdict')) === 'poor' &&
                                                        (await data(page, '#result-card', 'binding')) === 'current', 10000);
  await checkResultMatches(page, await apiJson(base, '/result'), 'prior');
  const meta = await text(page, '#result-meta');
  const binding = await text(page, '#result-binding');
  check(meta.includes(`K kept from the prior, session ${session.id}`) &&
            binding.includes(`with the prior of session ${session.id}: its K kept`),
        `prior: the result says K is the prior session's ("${meta}"; "${binding}")`);
  let guide = '';
  let live = '';
  try {
    await waitFor('the guidance of the prior fit', async () => {
      guide = await text(page, '#guide-text');
      live = await text(page, '#live-ready');
      return guide.includes('prior') && live.includes('prior');
    }, 5000);
  } catch (_) {
    // reported by the check below, with both texts
  }
  // The page says the advice of the result's remedy, in the words of its table.
  const remedyWords = await page.evaluate(async (remedy) =>
    (await import('/static/issue_advice.js')).priorRemedyAdvice(remedy), mismatch.quality.prior_remedy);
  const refit = /no longer fits these samples.*no new session is needed: press Fit, which fits these samples without a prior/;
  check(refit.test(guide) && refit.test(live) && guide.includes(remedyWords) && live.includes(remedyWords) &&
            !/start a new session|regions it missed|whole sphere/i.test(guide + live),
        `prior: a prior that does not fit asks for Fit without it, not a new session ("${guide}")`, live);

  await page.click('#fit');
  await waitFor('the page\'s own fit', async () => !(await text(page, '#result-meta')).includes('prior'), 20000);
  const own = await apiJson(base, '/result');
  await checkResultMatches(page, own, 'prior, then Fit');
  await waitFor('the guidance of the page\'s fit', async () => (await text(page, '#guide-text')).includes(`verdict ${own.quality.verdict}`), 5000);
  const ownGuide = await text(page, '#guide-text');
  check(own.quality.verdict === 'good' && !own.prior && /Download the calibration/.test(ownGuide) &&
            /Fitted on all \d+ samples of this session\.$/.test(await text(page, '#result-binding')),
        `prior: the page's Fit on the same samples is good, with no prior named ("${ownGuide}")`);

  // One table of advice: each code's own words, and only low coverage speaks of missed regions.
  const advice = await page.evaluate(async () => {
    const { afterFit } = await import('/static/guide.js');
    const { ISSUE_ADVICE } = await import('/static/issue_advice.js');
    return Object.keys(ISSUE_ADVICE).map((code) => [code, ISSUE_ADVICE[code], afterFit({
      quality: { verdict: 'poor', issues: [{ code, message: `${code} message` }] },
      coverage: { regions_total: 100, regions_hit: 93 } }).next]);
  });
  // PRIOR_MISMATCH without a remedy (a result of an older magcald) says its issue's message.
  const wrong = advice.filter(([code, words, next]) => (words ? !next.includes(words.replace('the regions', 'the 7 regions')) : /and in it/.test(next)) ||
                                                    /regions it missed/.test(next) !== (code === 'LOW_COVERAGE') ||
                                                    (code === 'PRIOR_MISMATCH' && !next.includes('PRIOR_MISMATCH message')));
  check(advice.length === 9 && wrong.length === 0 && new Set(advice.map(([, , next]) => next)).size === 9,
        'prior: every issue code gets its own advice, the missed regions only for low coverage',
        JSON.stringify(wrong.length ? wrong : advice));
  // Each remedy a mismatch can carry is said in its own words, and only the full rotation asks
  // for a new session.
  const remedies = await page.evaluate(async () => {
    const { afterFit } = await import('/static/guide.js');
    const { PRIOR_REMEDY_ADVICE } = await import('/static/issue_advice.js');
    return Object.keys(PRIOR_REMEDY_ADVICE).map((remedy) => [remedy, PRIOR_REMEDY_ADVICE[remedy], afterFit({
      quality: { verdict: 'poor', prior_remedy: remedy, issues: [{ code: 'PRIOR_MISMATCH', message: 'said' }] } }).next]);
  });
  const wrongRemedy = remedies.filter(([remedy, words, next]) => !next.includes(words) || next.includes('said') ||
                                                                  /start a new session/.test(next) !== (remedy === 'full_rotation'));
  check(remedies.length === 3 && wrongRemedy.length === 0,
        'prior: each prior remedy gets its own advice, a new session only for a full rotation',
        JSON.stringify(wrongRemedy.length ? wrongRemedy : remedies));

  // A verification of the next session goes when the one after it starts.
  await page.click('#start-form details.options summary');
  await page.fill('#max-samples', '300');
  await page.click('#start');
  await waitFor('the second session to stop', async () => (await text(page, '#state')) === 'stopped' &&
                                                        (await text(page, '#session-id')).split(' ')[0] !== session.id, 30000);
  const second = (await apiJson(base, '/status')).session.id;
  await page.click('#verify');
  await waitFor('the verification', async () => !(await page.locator('#verify-result').isHidden()), 15000);
  check(await data(page, '#verify-result', 'session') === second, `prior: Verify shows its verification of ${second}`);
  await checkAxe(page, 'a prior refitted, a verification shown');
  await page.click('#start');
  await waitFor('the third session', async () => !['', session.id, second].includes((await text(page, '#session-id')).split(' ')[0]), 15000);
  await waitFor('the verification to go', async () => page.locator('#verify-result').isHidden(), 5000);
  check(await page.locator('#verify-result').textContent() === '',
        'prior: the verification of the previous session goes when the next one starts');
  check(problems.length === 0, 'prior: no page errors or requests leaving the rig', problems.join('; '));
  await page.close();
}

// ------------------------------------------------------------------ part 11: streams

// A TCP relay in front of a daemon that can hold traffic: while held, bytes queue both ways and
// new connections are accepted but get nothing (a network that hangs, not one that refuses);
// released, everything queued flows. Returns {port, hold(), release(), close()}.
async function holdingRelay(target) {
  const pairs = new Set();
  let held = false;
  const flush = (pair) => {
    if (held) return;
    for (const [queue, to] of [[pair.up, pair.server], [pair.down, pair.client]]) while (queue.length) to.write(queue.shift());
  };
  const server = net.createServer((client) => {
    const upstream = net.connect(target, '127.0.0.1');
    const pair = { client, server: upstream, up: [], down: [] };
    pairs.add(pair);
    client.on('data', (chunk) => { pair.up.push(chunk); flush(pair); });
    upstream.on('data', (chunk) => { pair.down.push(chunk); flush(pair); });
    client.on('close', () => { upstream.destroy(); pairs.delete(pair); });
    upstream.on('close', () => client.destroy());
    client.on('error', () => {});
    upstream.on('error', () => {});
  });
  await new Promise((resolve) => server.listen(0, '127.0.0.1', resolve));
  const close = () => new Promise((resolve) => {
    for (const pair of pairs) pair.client.destroy();
    server.close(resolve);
  });
  cleanups.push(close);
  return {
    port: server.address().port,
    hold: () => { held = true; },
    release: () => { held = false; for (const pair of pairs) flush(pair); },
    close,
  };
}

// Four /events streams held open (the default limit): a fifth page is told too many pages are
// open and that it retries, not that the daemon is unreachable; it shows /status meanwhile and
// its buttons work; it goes live once a stream closes. Behind a relay that holds the traffic,
// the pill says "trying now" while an attempt hangs, not "retry in 0 s".
async function partStreams(context) {
  const { base, port } = await startDaemon('streams');
  const streams = [];
  for (let i = 0; i < 4; i++) {
    const controller = new AbortController();
    const response = await fetch(`${base}/events`, { signal: controller.signal });
    check(response.status === 200, `streams: stream ${i + 1} of 4 open`);
    const reader = response.body.getReader();
    (async () => { try { for (;;) if ((await reader.read()).done) break; } catch (_) { /* aborted */ } })();
    streams.push(controller);
  }
  const refused = await fetch(`${base}/events`);
  check(refused.status === 503 && (await refused.json()).error.code === 'TOO_MANY_STREAMS',
        `streams: a fifth stream is refused (${refused.status}, Retry-After ${refused.headers.get('retry-after')})`);
  const page = await context.newPage();
  const problems = watchPage(page, 'streams', true, '503|409');
  await page.goto(`${base}/`);
  await waitFor('the page over the limit', async () => (await data(page, 'body', 'connection')) === 'full', 15000);
  await waitFor('the status read instead', async () => (await text(page, '#state')) === 'idle', 10000);
  const pill = await text(page, '#stream');
  const banner = await text(page, '#conn-banner');
  check(/^too many pages · (retry in \d s|trying now)$/.test(pill) && /^Too many pages are open on this daemon \(at most 4 \/events streams/.test(banner) &&
            /retries the live stream/.test(banner) && !/unreachable/i.test(pill + banner),
        `streams: the fifth page says too many pages are open and that it retries ("${pill}"; "${banner}")`);
  check(await page.locator('[data-stale]').count() === 0 && !(await page.locator('#start').isDisabled()) &&
            (await data(page, '#device', 'connected')) === 'true',
        'streams: meanwhile nothing is greyed, the device is shown and Start is enabled');
  await checkAxe(page, 'too many pages open');
  await page.click('#start-form details.options summary');
  await page.fill('#max-samples', '200');
  await page.click('#start');
  await waitFor('Start from the page over the limit', async () => (await apiJson(base, '/status')).state !== 'idle', 10000);
  await waitFor('the page to show the session', async () => ['collecting', 'stopped'].includes(await text(page, '#state')), 10000);
  check(await page.locator('#error').isHidden(), `streams: Start works from the page over the limit (${await text(page, '#state')})`);
  // Another client stops a session between two of the page's reads of /status, and the page's
  // Stop is refused (409): beside the error the page shows the state the refusal is about, read
  // at the error (no new stream attempt read it), and keeps the error through the next read.
  await waitFor('the page\'s session to stop', async () => (await text(page, '#state')) === 'stopped', 15000);
  let refusedStop = null;
  for (let attempt = 0; attempt < 5 && !refusedStop; attempt++) {
    await apiPost(base, '/start', {}, { label: 'browser streams, another client' });
    await waitFor('the page to read the session', async () => (await text(page, '#state')) === 'collecting', 10000);
    await apiPost(base, '/stop', {}, {});
    const reads = Number(await data(page, 'body', 'streamAttempts'));
    if ((await text(page, '#state')) !== 'collecting') continue;  // the page read /status meanwhile
    await page.locator('#stop').evaluate((button) => {
      button.disabled = false;
      button.click();
    });
    const seen = await waitFor('the refused Stop', () => page.evaluate(() => {
      const error = document.getElementById('error');
      return error.hidden ? null : { error: error.textContent, state: document.getElementById('state').textContent,
                                     reads: Number(document.body.dataset.streamAttempts) };
    }), 5000, 20);
    if (seen.reads !== reads) continue;  // a read of /status came before the error
    refusedStop = seen;
  }
  check(refusedStop && /^stop: NOT_COLLECTING: /.test(refusedStop.error) && refusedStop.state === 'stopped',
        `streams: a refused Stop is shown beside the state it is about, read at once ("${refusedStop && refusedStop.error}" ` +
            `beside "${refusedStop && refusedStop.state}")`, JSON.stringify(refusedStop));
  await waitFor('the next read of /status', async () => Number(await data(page, 'body', 'streamAttempts')) > refusedStop.reads, 10000);
  check(!(await page.locator('#error').isHidden()) && await text(page, '#state') === 'stopped',
        'streams: the refusal stays through the next read of /status, the state unchanged');
  streams.pop().abort();
  await waitFor('the page to go live', async () => (await data(page, 'body', 'connection')) === 'live', 15000);
  check(await page.locator('#conn-banner').isHidden() && await text(page, '#stream') === 'live',
        'streams: once a stream closes the page goes live and the banner goes');
  for (const controller of streams) controller.abort();
  await page.close();

  const relay = await holdingRelay(port);
  const held = await context.newPage();
  const heldProblems = watchPage(held, 'streams, held', true, '503');
  await held.goto(`http://127.0.0.1:${relay.port}/`);
  await waitFor('the page through the relay', async () => (await data(held, 'body', 'connection')) === 'live', 15000);
  relay.hold();
  await waitFor('the held page to see the stream silent', async () => (await data(held, 'body', 'connection')) === 'down', 10000, 50);
  // Each attempt hangs until its watchdog (3 s): sampled until one is seen hanging.
  const seen = new Set();
  await waitFor('an attempt that hangs', async () => {
    const now = await text(held, '#stream');
    seen.add(now);
    return now === 'unreachable · trying now';
  }, 20000, 100);
  check(![...seen].some((said) => /retry in 0 s/.test(said)),
        `streams: while an attempt hangs the pill says "trying now" (seen: ${[...seen].join(' | ')})`);
  relay.release();
  await waitFor('the held page to come back', async () => (await data(held, 'body', 'connection')) === 'live', 20000);
  check(true, 'streams: the held page is live again once the relay lets traffic through');
  await held.close();
  await relay.close();
  check(problems.length === 0 && heldProblems.length === 0, 'streams: no page errors or requests leaving the rig',
        [...problems, ...heldProblems].join('; '));
}

// ------------------------------------------------------------------ part 2: with a token

async function partToken(context) {
  const token = `browser-test-${process.pid}-${Date.now()}`;
  const tokenDir = fs.mkdtempSync(path.join(os.tmpdir(), 'magcal-token-'));
  cleanups.push(() => fs.rmSync(tokenDir, { recursive: true, force: true }));
  const tokenFile = path.join(tokenDir, 'token');
  fs.writeFileSync(tokenFile, `${token}\n`, { mode: 0o600 });
  const { base } = await startDaemon('token', ['--token-file', tokenFile]);
  const headers = { Authorization: `Bearer ${token}` };
  check((await fetch(`${base}/status`)).status === 401, 'the daemon refuses /status without the token');

  const page = await context.newPage();
  const problems = watchPage(page, 'token');
  await page.goto(`${base}/`);
  await waitFor('the token form', async () => !(await page.locator('#token-overlay').isHidden()), 10000);
  check(true, 'the page asks for the token');
  await checkAxe(page, 'token asked for');
  await page.fill('#token', token);
  await page.click('#token-submit');
  await waitFor('the live stream with the token', async () => (await data(page, '#stream', 'state')) === 'live');
  check(await text(page, '#state') === 'idle', 'with the token the page shows the status');

  // An early fit: a session cut at EARLY_SAMPLES by the daemon (a count, not a time, so a loaded
  // machine cannot let more in), far too little of the sphere, so the verdict comes with reasons.
  const early = await apiPost(base, '/start', headers, { label: 'browser early', max_samples: EARLY_SAMPLES });
  check(early.max_samples === EARLY_SAMPLES, `token: an early session limited to ${EARLY_SAMPLES} samples`);
  await waitFor('the early session to stop', async () => (await text(page, '#state')) === 'stopped');
  const earlyStatus = await apiJson(base, '/status', headers);
  check(earlyStatus.session.stop_reason === 'max_samples' && earlyStatus.session.samples === EARLY_SAMPLES,
        `token: the early session stopped at max_samples (${earlyStatus.session.samples} samples)`);
  const earlyFit = await fitAndCompare(page, base, headers, 'auto', 'symmetric', 'token, early fit');
  check(earlyFit.quality.issues.length > 0, `token: the early fit's issues are listed (${earlyFit.quality.issues.length})`);

  // A fit while collecting: the page's Fit works mid-session (its verdict depends on timing).
  const samples = await collectAndStop(page, base, headers, PART2_SAMPLES, 'token', async () => {
    await fitAndCompare(page, base, headers, 'auto', 'symmetric', 'token, fit while collecting');
  });
  await fitAndCompare(page, base, headers, 'diagonal', 'symmetric', 'token, after stop');
  await waitFor('the calibrated plots', async () => Number(await data(page, '#cal-3d', 'points')) > 0);
  await checkPlotPoints(page, samples, 4000, true, 'token');
  const [name, body] = await downloadText(page, 'a[data-format="c"]');
  check(body === await apiText(base, '/result?format=c', headers), `with the token, download ${name} works`);
  check(await data(page, 'body', 'tokenPrompts') === '1', 'the token was asked for exactly once');

  await page.reload();
  await waitFor('the live stream after reload', async () => (await data(page, '#stream', 'state')) === 'live');
  await waitFor('the result after reload', async () => !(await page.locator('#result').isHidden()));
  check(await page.locator('#token-overlay').isHidden() && !(await data(page, 'body', 'tokenPrompts')),
        'after a reload the tab keeps the token (not asked again)');
  check(problems.length === 0, 'token: no page errors, console errors or requests leaving the rig', problems.join('; '));
  await page.close();
}

// ------------------------------------------------------------------ part 13: station limits

// A station's [acceptance] a good verdict does not meet (coverage_min 0.995, radius_std_max
// 0.001): "ready to stop" waits for coverage_min, a fit failing them names each failing check
// with its advice and never says its coverage passed; the Verify card names the calibration's
// target field (48) and the residuals' part of it; a refused Fit says what it asks.
async function partVerdicts(context) {
  const conf = path.join(outDir, 'verdicts.conf');
  fs.writeFileSync(conf, '[acceptance]\ncoverage_min = 0.995\nradius_std_max = 0.001\n');
  const { base } = await startDaemon('verdicts', ['--config', conf], null, ',rate=160');
  const page = await context.newPage();
  const problems = watchPage(page, 'verdicts', false, '401|404|409|422');
  await page.goto(`${base}/`);
  await waitFor('the live stream', async () => (await data(page, 'body', 'connection')) === 'live');
  check((await apiJson(base, '/status')).acceptance_limits.coverage_min === 0.995,
        'verdicts: /status names the station\'s coverage_min');
  const first = await apiPost(base, '/start', {}, { label: 'browser verdicts' });

  // The daemon's live fit is ready to stop (every verdict check passes) below the station's 99.5 %.
  let seen = {};
  try {
    await waitFor('a live fit ready by its verdict, short of coverage_min, on the page', async () => {
      const live = (await apiJson(base, '/status')).live_fit;
      if (!live || live.session_id !== first.id || !live.ready_to_stop || live.coverage.fraction >= 0.995) return false;
      seen = { samples: live.samples, coverage: live.coverage.fraction, shown: await text(page, '#live-samples').catch(() => ''),
               words: await text(page, '#live-ready'), state: await data(page, '#live-card', 'state'),
               row: await data(page, '#live-checks tr[data-code="coverage_min"]', 'pass').catch(() => null) };
      return seen.shown === String(live.samples);
    }, 60000, 100);
  } catch (_) {
    // reported by the check below
  }
  check(seen.shown === String(seen.samples) && !/Ready to stop/.test(seen.words) && seen.state === 'not-ready' &&
            seen.words.includes(`coverage ${Math.round(100 * seen.coverage)} % below the station's 99.5 %`) &&
            seen.row === 'false',
        `verdicts: a live fit whose verdict passes at coverage ${seen.coverage} is not "ready to stop" below the station's ` +
            `coverage_min ("${seen.words}")`, JSON.stringify(seen));

  await apiPost(base, '/stop', {}, {});
  const fitted = await apiPost(base, '/fit', {}, { field: 48 });
  const failing = fitted.acceptance.checks.filter((c) => !c.pass).map((c) => c.name);
  check(fitted.quality.verdict === 'good' && failing.join() === 'radius_std_max,coverage_min',
        `verdicts: the fit is good by its verdict and fails both station limits (${failing.join(', ')})`);
  const { ACCEPTANCE_ADVICE } = await page.evaluate(() => import('/static/issue_advice.js').then((m) => ({ ...m })));
  let guide = '';
  let live = '';
  try {
    await waitFor('the guidance of the failing fit', async () => {
      guide = await text(page, '#guide-text');
      live = await text(page, '#live-ready');
      return guide.includes('acceptance FAIL') && live.includes('acceptance FAIL');
    }, 10000);
  } catch (_) {
    // reported by the checks below
  }
  const missed = 100 - fitted.coverage.regions_hit;
  const coverageWords = ACCEPTANCE_ADVICE.coverage_min.replace('the regions', `the ${missed} regions`);
  for (const [where, words] of [['guidance', guide], ['live card', live]]) {
    check(words.includes(`coverage_min ${Number(fitted.coverage.fraction.toPrecision(4))}, limit 0.995`) &&
              words.includes('radius_std_max ') && words.includes(ACCEPTANCE_ADVICE.radius_std_max) &&
              words.includes(coverageWords) && !/coverage and quality passed/i.test(words),
          `verdicts: the ${where} names each failing check with its advice, and no coverage passed ("${words}")`);
  }
  await checkAxe(page, 'a good fit failing the station\'s limits');

  // Verify on a second session: the calibration's target field, the residuals as a part of it.
  await apiPost(base, '/start', {}, { max_samples: 600 });
  await waitFor('the second session to stop', async () => (await apiJson(base, '/status')).state === 'stopped', 30000);
  await waitFor('the page to show it stopped', async () => (await text(page, '#state')) === 'stopped');
  await page.click('#verify');
  await waitFor('the verification', async () => !(await page.locator('#verify-result').isHidden()), 15000);
  const card = (await text(page, '#verify-result')).replace(/\s+/g, ' ');
  check(await text(page, '#verify-target') === '48.00' && !card.includes('(target 1)') &&
            /residual rms ?[\d.]+ \(\d+(\.\d+)? % of the field\)/.test(card) &&
            /residual p95 ?[\d.]+ \(\d+(\.\d+)? % of the field\)/.test(card),
        `verdicts: the Verify card names the calibration's target field 48 and the residuals' part of it ("${card}")`);

  // A refused Fit: the guidance and the live card say what the refusal asks, not "Fit".
  await apiPost(base, '/start', {}, { max_samples: 5 });
  await waitFor('the third session to stop', async () => (await apiJson(base, '/status')).state === 'stopped', 30000);
  const refused = await fetch(`${base}/fit`, { method: 'POST', body: '{}' });
  check(refused.status === 422 && (await refused.json()).error.code === 'TOO_FEW_SAMPLES', 'verdicts: a Fit of 5 samples is refused');
  try {
    await waitFor('the guidance of the refusal', async () => {
      guide = await text(page, '#guide-text');
      live = await text(page, '#live-ready');
      return guide.includes('refused') && live.includes('refused');
    }, 10000);
  } catch (_) {
    // reported by the check below
  }
  check([guide, live].every((words) => words.includes('its fit was refused (TOO_FEW_SAMPLES: got 5 samples') &&
                                       words.includes('collects more samples') && !/Fit to calibrate it/.test(words)),
        `verdicts: after a refused Fit the guidance and the live card ask for more samples ("${guide}")`, live);
  check(problems.length === 0, 'verdicts: no page errors or requests leaving the rig', problems.join('; '));
  await page.close();
}

// ------------------------------------------------------------------ main

// Every part in the order run; `--parts restart,guidance` runs those only (ctest runs all).
const PARTS = { open: partOpen, restart: partRestart, guidance: partGuidance, gone: partDeviceGone,
                units: partUnits, history: partHistory, device: partDevice, reasons: partReasons,
                prior: partPrior, streams: partStreams, coverage: partCoverage, devicestate: partDeviceState,
                verdicts: partVerdicts,
                token: partToken };
const partsIndex = process.argv.indexOf('--parts');
const chosen = partsIndex < 0 ? Object.keys(PARTS) : process.argv[partsIndex + 1].split(',');

let failed = false;
try {
  check(fs.existsSync(magcald), `magcald exists (${magcald})`);
  for (const name of chosen) if (!PARTS[name]) throw new Error(`no part ${name} (${Object.keys(PARTS).join(', ')})`);
  const context = await openBrowser();
  for (const name of chosen) await PARTS[name](context);
} catch (error) {
  failed = true;
  console.error(error && error.stack ? error.stack : error);
} finally {
  for (const cleanup of cleanups.reverse()) {
    try {
      await cleanup();
    } catch (error) {
      console.error(`cleanup: ${error.message}`);
    }
  }
}
fs.writeFileSync(path.join(outDir, 'axe.json'), `${JSON.stringify(axeRuns, null, 1)}\n`);
console.log(`${passed} checks passed${failed ? ', then one failed' : ''}; screenshots in ${outDir}`);
process.exit(failed ? 1 : 0);
