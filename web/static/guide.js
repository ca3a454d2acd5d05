// Guidance in the device's terms: the largest missing part of the sphere of directions turned
// into the next pose to hold ("turn the sensor so its −Z axis points along the field"), with two
// small glyphs of the sensor (the field as it points now, and as wanted) and, on the map, a
// marker of the current direction. Directions are those of the coverage shown (the fit's
// calibrated K (m − b) when there is one), in the sensor's axes.
import { $, setText } from './format.js';
import { prepare } from './canvas.js';

const BANDS = 10;    // the coverage regions (fit.hpp): bands of equal height in z...
const SECTORS = 10;  // ...times sectors of longitude from atan2(y, x) = -pi
const NEAR_COS = Math.cos(Math.PI / 3);  // a missing region within 60° counts toward a pose

// Unit vector at the center of region `index` (band * SECTORS + sector).
export function regionCenter(index) {
  const band = Math.floor(index / SECTORS);
  const sector = index % SECTORS;
  const z = -1 + (band + 0.5) * 2 / BANDS;
  const lon = -Math.PI + (sector + 0.5) * 2 * Math.PI / SECTORS;
  const r = Math.sqrt(1 - z * z);
  return [r * Math.cos(lon), r * Math.sin(lon), z];
}

const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];

// The direction (a region center) with the most missing regions within 60°, and that count.
export function wantedDirection(hit) {
  if (typeof hit !== 'string' || hit.length !== BANDS * SECTORS) return null;
  const missing = [];
  for (let i = 0; i < hit.length; i++) if (hit[i] !== '1') missing.push(regionCenter(i));
  if (missing.length === 0) return { done: true };
  let best = null;
  for (let i = 0; i < BANDS * SECTORS; i++) {
    const d = regionCenter(i);
    const near = missing.filter((m) => dot(m, d) >= NEAR_COS).length;
    if (!best || near > best.near) best = { direction: d, near };
  }
  return { done: false, direction: best.direction, near: best.near, missing: missing.length };
}

// "+X", "−Z", ...: the sensor axis closest to a direction.
export function axisName(d) {
  let a = 0;
  for (let k = 1; k < 3; k++) if (Math.abs(d[k]) > Math.abs(d[a])) a = k;
  return `${d[a] < 0 ? '−' : '+'}${'XYZ'[a]}`;
}

// Renders the guidance; current = unit direction of the latest sample (or null).
export function renderGuide(coverage, current) {
  const guide = $('guide');
  const want = wantedDirection(coverage ? coverage.hit : null);
  if (!want) {
    guide.dataset.axis = '';
    setText('guide-text', 'Start a session and turn the device: the guidance follows the map.');
  } else if (want.done) {
    guide.dataset.axis = '';
    setText('guide-text', 'Every region of the sphere has been seen.');
  } else {
    const axis = axisName(want.direction);
    guide.dataset.axis = axis.replace('−', '-').toLowerCase();
    guide.dataset.want = want.direction.map((v) => v.toFixed(3)).join(',');
    setText('guide-text',
            `Next: turn the sensor so its ${axis} axis points along the field — down and to the north, north of ` +
                `the equator (south of it: up and to the north). ${want.near} of the ${want.missing} missing ` +
                'regions lie within 60° of that pose.');
  }
  drawGlyph($('glyph-now'), current, 'now');
  drawGlyph($('glyph-want'), want && !want.done ? want.direction : null, 'wanted');
}

// The sensor as a flat box in a fixed view (its X, Y, Z axes labelled) with the field's
// direction in its axes as an arrow.
function drawGlyph(canvas, direction, what) {
  // Redrawn only when the arrow would move (status comes 4 times a second).
  const key = direction ? direction.map((v) => v.toFixed(2)).join(',') : 'none';
  if (canvas.dataset.drawn === key && canvas.width > 0) return;
  canvas.dataset.drawn = key;
  const label = direction ? `field ${what}: along the sensor's ${axisName(direction)} axis ` +
                                `(${direction.map((v) => v.toFixed(2)).join(', ')})`
                          : `field ${what}: not known yet`;
  canvas.setAttribute('aria-label', label);
  canvas.dataset.direction = direction ? direction.map((v) => v.toFixed(3)).join(',') : '';
  const ctx = prepare(canvas);
  if (!ctx) return;
  const { width, height } = canvas.logical;
  const s = Math.min(width, height) * 0.34;
  // Fixed oblique view: x to the right and a little down, y into the page (up-right), z up.
  const view = (p) => [width / 2 + s * (p[0] + 0.45 * p[1]), height / 2 - s * (p[2] + 0.3 * p[1]) + 0.1 * s * p[0]];
  const style = getComputedStyle(document.documentElement);
  const ink = style.getPropertyValue('--ink').trim() || '#1d2330';
  const accent = style.getPropertyValue('--accent').trim() || '#1f6feb';
  // The board: a thin box, half-size 0.7 x 0.5 x 0.08.
  const [bx, by, bz] = [0.7, 0.5, 0.08];
  const corners = [];
  for (const z of [-bz, bz]) for (const y of [-by, by]) for (const x of [-bx, bx]) corners.push(view([x, y, z]));
  ctx.strokeStyle = ink;
  ctx.lineWidth = 1;
  ctx.beginPath();
  for (const [a, b] of [[0, 1], [1, 3], [3, 2], [2, 0], [4, 5], [5, 7], [7, 6], [6, 4], [0, 4], [1, 5], [2, 6], [3, 7]]) {
    ctx.moveTo(...corners[a]);
    ctx.lineTo(...corners[b]);
  }
  ctx.stroke();
  ctx.font = '11px system-ui, sans-serif';
  ctx.fillStyle = ink;
  ctx.textAlign = 'center';
  ctx.textBaseline = 'middle';
  for (const [axis, tip] of [['X', [1.05, 0, 0]], ['Y', [0, 1.05, 0]], ['Z', [0, 0, 1.05]]]) {
    ctx.fillText(axis, ...view(tip));
  }
  if (!direction) return;
  const [x0, y0] = view([0, 0, 0]);
  const [x1, y1] = view(direction);
  ctx.strokeStyle = accent;
  ctx.fillStyle = accent;
  ctx.lineWidth = 2.5;
  ctx.beginPath();
  ctx.moveTo(x0, y0);
  ctx.lineTo(x1, y1);
  ctx.stroke();
  const angle = Math.atan2(y1 - y0, x1 - x0);
  ctx.beginPath();
  ctx.moveTo(x1, y1);
  ctx.lineTo(x1 - 8 * Math.cos(angle - 0.4), y1 - 8 * Math.sin(angle - 0.4));
  ctx.lineTo(x1 - 8 * Math.cos(angle + 0.4), y1 - 8 * Math.sin(angle + 0.4));
  ctx.closePath();
  ctx.fill();
}
