// What the page costs an operator's laptop during one long session (not a ctest; run by hand,
// it takes --minutes): magcald on its simulator at 160 Hz, the page open in headless Chromium,
// one session collecting throughout. Per minute it records the page's main-thread busy time
// (DevTools Performance.getMetrics TaskDuration, seconds of CPU on the renderer's main thread)
// and the bytes the page received (Network.dataReceived, encoded, all requests including the
// /events stream). Prints one JSON line per minute and a summary, and writes them to --report.
//
// Each row also has the machine's 1-minute load average, since the figure depends on it.
// --static DIR serves the page's files from DIR instead of the daemon's embedded copy (the
// daemon still answers every API request), to measure another version of the page, e.g.
// `git archive main web/static | tar -x -C /tmp/before`.
//
//   node page_cost.mjs --magcald PATH --minutes 10 --report FILE [--static DIR]
import { spawn } from 'node:child_process';
import fs from 'node:fs';
import net from 'node:net';
import os from 'node:os';
import path from 'node:path';
import { chromium } from 'playwright-core';

function argument(name, fallback) {
  const index = process.argv.indexOf(`--${name}`);
  if (index < 0 || index + 1 >= process.argv.length) {
    if (fallback !== undefined) return fallback;
    console.error(`usage: node page_cost.mjs --magcald PATH [--minutes N] --report FILE (missing --${name})`);
    process.exit(2);
  }
  return process.argv[index + 1];
}

const magcald = path.resolve(argument('magcald'));
const minutes = Number(argument('minutes', '10'));
const reportPath = argument('report');
const staticDir = argument('static', '');
const RATE_HZ = 160;
const sleep = (ms) => new Promise((resolve) => setTimeout(resolve, ms));

const port = await new Promise((resolve) => {
  const server = net.createServer();
  server.listen(0, '127.0.0.1', () => {
    const { port: p } = server.address();
    server.close(() => resolve(p));
  });
});
const stateDir = fs.mkdtempSync(path.join(os.tmpdir(), 'magcal-cost-'));
const daemon = spawn(magcald, ['--device', `sim:rate=${RATE_HZ}`, '--listen', `127.0.0.1:${port}`,
                               '--state-dir', stateDir], { stdio: 'ignore' });
const base = `http://127.0.0.1:${port}`;
for (let i = 0; ; i++) {
  try {
    if ((await fetch(`${base}/health`)).ok) break;
  } catch (_) {
    // not up yet
  }
  if (i > 150) throw new Error('magcald did not answer /health');
  await sleep(100);
}

const userDataDir = fs.mkdtempSync(path.join(os.tmpdir(), 'magcal-cost-chromium-'));
const context = await chromium.launchPersistentContext(userDataDir, {
  executablePath: '/usr/bin/chromium',
  headless: true,
  args: ['--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
         '--disable-background-networking', '--disable-component-update', '--disable-sync'],
  viewport: { width: 1366, height: 768 },
});
const page = await context.newPage();
if (staticDir) {
  await page.route((url) => url.pathname === '/' || url.pathname.startsWith('/static/'), (route) => {
    const name = new URL(route.request().url()).pathname.replace(/^\/(static\/)?/, '') || 'index.html';
    const file = path.join(staticDir, path.basename(name));
    const types = { '.html': 'text/html', '.js': 'text/javascript', '.css': 'text/css' };
    route.fulfill({ path: file, contentType: types[path.extname(file)] || 'application/octet-stream' });
  });
}
const cdp = await context.newCDPSession(page);
await cdp.send('Performance.enable');
await cdp.send('Network.enable');
let bytes = 0;
cdp.on('Network.dataReceived', (event) => {
  bytes += event.encodedDataLength || 0;
});
await page.goto(`${base}/`);
await page.waitForFunction(() => document.body.dataset.connection === 'live', null, { timeout: 15000 });
const started = await fetch(`${base}/start`, { method: 'POST', headers: { 'Content-Type': 'application/json' },
                                                body: JSON.stringify({ label: 'page cost' }) });
if (started.status !== 201) throw new Error(`POST /start: ${started.status}`);

// Seconds the renderer's main thread spent: in all tasks, and of that in script, style and
// layout (DevTools' own breakdown; the rest is mostly paint and the canvas).
const PARTS = { TaskDuration: 'task', ScriptDuration: 'script', RecalcStyleDuration: 'style', LayoutDuration: 'layout' };
const busyParts = async () => {
  const { metrics } = await cdp.send('Performance.getMetrics');
  const out = {};
  for (const [name, key] of Object.entries(PARTS)) out[key] = metrics.find((m) => m.name === name).value;
  return out;
};
const rows = [];
let parts0 = await busyParts();
let busy0 = parts0.task;
let bytes0 = bytes;
const wall0 = Date.now();
let lastWall = wall0;
for (let minute = 1; minute <= minutes; minute++) {
  await sleep(Math.max(0, wall0 + 60000 * minute - Date.now()));
  const partsNow = await busyParts();
  const busyNow = partsNow.task;
  const wall = Date.now();
  const status = await (await fetch(`${base}/status`)).json();
  const row = {
    minute,
    page_cpu_percent_of_core: Number((100 * (busyNow - busy0) / ((wall - lastWall) / 1000)).toFixed(2)),
    page_bytes_received: bytes - bytes0,
    session_samples: status.session.samples,
    points_drawn: Number(await page.evaluate(() => document.getElementById('raw-3d').dataset.points)),
    load_average_1min: Number(os.loadavg()[0].toFixed(2)),
    percent_in: Object.fromEntries(['script', 'style', 'layout'].map((k) =>
      [k, Number((100 * (partsNow[k] - parts0[k]) / ((wall - lastWall) / 1000)).toFixed(2))])),
    full_draws_raw_xy: Number(await page.evaluate(() => document.getElementById('raw-xy').dataset.fullDraws || 0)),
    appends_raw_xy: Number(await page.evaluate(() => document.getElementById('raw-xy').dataset.appends || 0)),
  };
  parts0 = partsNow;
  busy0 = busyNow;
  bytes0 = bytes;
  lastWall = wall;
  rows.push(row);
  console.log(JSON.stringify(row));
}
await context.close();
daemon.kill('SIGTERM');
fs.rmSync(userDataDir, { recursive: true, force: true });
fs.rmSync(stateDir, { recursive: true, force: true });
fs.writeFileSync(reportPath, `${JSON.stringify({ rate_hz: RATE_HZ, static: staticDir || null, rows }, null, 1)}\n`);
