// The coverage map: which directions of the sphere the session has seen.
import { $, setText } from './format.js';
import { prepare } from './canvas.js';
import { stopReasonWords } from './stop_reasons.js';

const BANDS = 10;    // coverage: bands of equal height in z (equal area, Archimedes)...
const SECTORS = 10;  // ...each split into sectors of longitude; same rule as fit.hpp

let coverageHit = '';
let marker = null;  // [lon (rad), z] of the current direction, or null

// The current direction (a unit vector in the coverage's axes) marked on the map, or null.
export function setMarker(direction) {
  const next = direction ? [Math.atan2(direction[1], direction[0]), direction[2]] : null;
  const same = (a, b) => (a === null && b === null) || (a && b && Math.abs(a[0] - b[0]) < 0.02 && Math.abs(a[1] - b[1]) < 0.01);
  if (same(marker, next)) return;
  marker = next;
  const canvas = $('coverage');
  canvas.dataset.marker = marker ? `${(marker[0] * 180 / Math.PI).toFixed(1)},${marker[1].toFixed(3)}` : '';
  drawMarker();
}

// The current direction on its own canvas over the map (so the map's cells stay as they are): a
// ring, white under dark, that shows on lit and unlit cells.
function drawMarker() {
  const canvas = $('coverage-marker');
  const ctx = prepare(canvas);
  const grid = $('coverage').dataset.grid;
  if (!ctx || !marker || !grid) return;
  const { width, height } = canvas.logical;
  const [left, top] = grid.split(',').map(Number);
  const right = 18;
  const bottom = 20;
  const mx = left + (marker[0] + Math.PI) / (2 * Math.PI) * (width - left - right);
  const my = top + (1 - marker[1]) / 2 * (height - top - bottom);
  ctx.lineWidth = 3;
  ctx.strokeStyle = '#ffffff';
  ctx.beginPath();
  ctx.arc(mx, my, 7, 0, 2 * Math.PI);
  ctx.stroke();
  ctx.lineWidth = 1.5;
  ctx.strokeStyle = '#1d2330';
  ctx.stroke();
}

const SOURCES = {
  result: 'from the fit: directions of the calibrated samples',
  live_fit: 'from the live fit: directions of the calibrated samples',
  estimate: 'estimate from the raw directions (until the first live fit)',
};

// Why a stopped session shown by its estimate has no live fit: after a restart of magcald
// because none is kept (it may have had one), else because it stopped before the first, said
// with the stop reason's words (stop_reasons.js).
const NOT_KEPT_ACROSS_RESTART = 'estimate from the raw directions: a live fit is not kept across ' +
                                'a restart of magcald; Fit the session for the fit\'s coverage';

// The words under the map for what it shows (session: /status session, may be null).
function sourceText(source, session) {
  if (source !== 'estimate' || !session || session.state === 'collecting') return SOURCES[source] || '';
  if (session.stop_reason === 'daemon_restart') return NOT_KEPT_ACROSS_RESTART;
  const why = session.stop_reason ? ` (${stopReasonWords(session.stop_reason)})` : '';
  return `estimate from the raw directions: the session stopped${why} before its first live fit; ` +
         'Fit it for the fit\'s coverage';
}

// coverage {fraction, regions_total, regions_hit, hit}; source: its coverage.source (result,
// live_fit or estimate); session: whose coverage it is (/status session), for the estimate's words.
export function renderCoverage(coverage, source = 'estimate', session = null) {
  const hit = coverage && typeof coverage.hit === 'string' ? coverage.hit : '';
  const total = coverage ? coverage.regions_total || BANDS * SECTORS : BANDS * SECTORS;
  const count = coverage ? coverage.regions_hit || 0 : 0;
  const fraction = coverage ? coverage.fraction || 0 : 0;
  const canvas = $('coverage');
  canvas.dataset.hit = String(count);
  canvas.dataset.total = String(total);
  canvas.dataset.source = source;
  setText('coverage-source', sourceText(source, session));
  const label = `coverage map: ${count} of ${total} regions seen`;
  if (canvas.getAttribute('aria-label') !== label) canvas.setAttribute('aria-label', label);
  setText('coverage-pct', `${(fraction * 100).toFixed(0)} %`);
  // Said beside the figure too: no check reads an estimate (web/API.md "Session object").
  $('coverage-estimate').hidden = !coverage || source !== 'estimate';
  // A transform, not a width: it animates without a layout per frame.
  const bar = $('coverage-bar');
  const scale = `scaleX(${fraction.toFixed(3)})`;
  if (bar.style.transform !== scale) bar.style.transform = scale;
  if (hit !== coverageHit) {
    coverageHit = hit;
    drawCoverage();
  }
}

// Lambert cylindrical equal-area map: x = longitude (atan2(y, x) from -pi), y = z. The
// regions are equal-height z bands times equal longitude sectors, so on this map they are
// equal rectangles; band 0 (z = -1) at the bottom.
export function drawCoverage() {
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
  drawMarker();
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
      if (coverageHit[region] === '1') {
        // Not colour alone: a lit cell carries a white mark in its corner.
        ctx.fillStyle = '#ffffff';
        ctx.fillRect(x + 3, y + 3, Math.max(2, cellW * 0.18), Math.max(2, cellH * 0.18));
      }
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
