// The coverage map: which directions of the sphere the session has seen.
import { $, setText } from './format.js';
import { prepare } from './canvas.js';

const BANDS = 10;    // coverage: bands of equal height in z (equal area, Archimedes)...
const SECTORS = 10;  // ...each split into sectors of longitude; same rule as fit.hpp

let coverageHit = '';

export function renderCoverage(coverage) {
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
