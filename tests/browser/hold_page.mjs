// Keeps magcald's page open in headless Chromium for the soak (scripts/soak.sh; not a ctest):
// the real page, with its /events stream, its /samples?from=N fetches and its redraws, for as long
// as the soak runs. Every 10 s it reads what the page shows; at the end it writes a JSON
// summary and exits 1 if the page ever broke (page or console error, a request off the rig) or
// stopped following the daemon (stream not live, sample count not moving while collecting).
//
//   node hold_page.mjs --url http://127.0.0.1:PORT/ --seconds N --report FILE
import fs from 'node:fs';
import os from 'node:os';
import path from 'node:path';
import { chromium } from 'playwright-core';

function argument(name) {
  const index = process.argv.indexOf(`--${name}`);
  if (index < 0 || index + 1 >= process.argv.length) {
    console.error(`usage: node hold_page.mjs --url URL --seconds N --report FILE (missing --${name})`);
    process.exit(2);
  }
  return process.argv[index + 1];
}

const url = argument('url');
const seconds = Number(argument('seconds'));
const reportPath = argument('report');
if (!Number.isFinite(seconds) || seconds <= 0) {
  console.error(`hold_page: --seconds must be a positive number, not '${argument('seconds')}'`);
  process.exit(2);
}
const READ_EVERY_MS = 10000;
const sleep = (ms) => new Promise((resolve) => setTimeout(resolve, ms));

const userDataDir = fs.mkdtempSync(path.join(os.tmpdir(), 'magcal-soak-chromium-'));
const context = await chromium.launchPersistentContext(userDataDir, {
  executablePath: '/usr/bin/chromium',
  headless: true,
  args: ['--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
         '--disable-background-networking', '--disable-component-update', '--disable-sync'],
  viewport: { width: 1280, height: 900 },
});
const problems = [];  // the first 20, and how many in all
let problemCount = 0;
const problem = (text) => {
  problemCount += 1;
  if (problems.length < 20) problems.push(text);
};
const page = await context.newPage();
page.on('pageerror', (error) => problem(`page error: ${error.message}`));
page.on('console', (message) => {
  // 409s are the soak's own Start/Fit racing the page; nothing else is expected.
  if (message.type() === 'error' && !/status of 409/.test(message.text())) {
    problem(`console error: ${message.text()}`);
  }
});
page.on('request', (request) => {
  const host = new URL(request.url()).hostname;
  if (!['127.0.0.1', 'localhost'].includes(host) && !/^(data|blob):/.test(request.url())) {
    problem(`request left the rig: ${request.url()}`);
  }
});
page.on('crash', () => problem('the page crashed'));
await page.goto(url);

// What the page shows, read from the DOM the user sees.
const readPage = () => page.evaluate(() => ({
  stream: document.getElementById('stream').dataset.state,
  state: document.body.dataset.state,
  session: document.getElementById('session-id').textContent,
  samples: Number(document.getElementById('samples').textContent) || 0,
  rawPoints: Number(document.getElementById('raw-3d').dataset.points) || 0,
  heapBytes: performance.memory ? performance.memory.usedJSHeapSize : null,
}));

const readings = [];
let notLive = 0;
let stuck = 0;
const deadline = Date.now() + seconds * 1000;
while (Date.now() < deadline) {
  await sleep(Math.min(READ_EVERY_MS, Math.max(0, deadline - Date.now())));
  const reading = { at_s: Math.round((seconds * 1000 - (deadline - Date.now())) / 1000), ...(await readPage()) };
  const previous = readings[readings.length - 1];
  if (reading.stream !== 'live') notLive += 1;
  // Collecting in the same session on both readings 10 s apart: the count must have moved.
  if (previous && previous.state === 'collecting' && reading.state === 'collecting' &&
      previous.session === reading.session && reading.samples <= previous.samples) {
    stuck += 1;
  }
  readings.push(reading);
}
await context.close();
fs.rmSync(userDataDir, { recursive: true, force: true });

const heaps = readings.map((r) => r.heapBytes).filter((h) => h !== null);
const summary = {
  readings: readings.length,
  not_live: notLive,
  stuck_while_collecting: stuck,
  sessions_seen: [...new Set(readings.map((r) => r.session))].length,
  max_samples_shown: Math.max(0, ...readings.map((r) => r.samples)),
  max_points_drawn: Math.max(0, ...readings.map((r) => r.rawPoints)),
  js_heap_bytes: heaps.length ? { first: heaps[0], min: Math.min(...heaps), max: Math.max(...heaps),
                                  last: heaps[heaps.length - 1] } : null,
  problem_count: problemCount,
  problems,
};
fs.writeFileSync(reportPath, JSON.stringify({ summary, readings }, null, 1));
console.log(`hold_page: ${JSON.stringify(summary)}`);
// One reading may catch the stream reconnecting; more means the page lost the daemon.
process.exit(problemCount === 0 && notLive <= 1 && stuck === 0 ? 0 : 1);
