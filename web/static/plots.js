// The thesis's Figure 1.1: raw samples with the fitted ellipsoid and calibrated samples
// C = K (m − b) with the target sphere, each in 3-D (turned by drag or the arrow keys) and in
// three projections. Plain canvas code; large sessions are thinned for drawing only.
//
// Drawing is the page's main cost, so a canvas is drawn only where something changed: new
// samples are drawn onto the kept canvas (the thinned set only grows between doublings of its
// stride), a new calibration redraws only when it would move something on screen by half a pixel
// or more, a point outside a panel's frame redraws that panel at a new scale, and a canvas off
// screen (or in a hidden tab) waits until it is seen.
import { $, fmtShort, setText, unitName } from './format.js';
import { emptyNote, keep, prepare } from './canvas.js';

const query = new URLSearchParams(location.search);
// Drawing cap: large sessions are thinned for drawing only (the fit always uses every sample).
const PLOT_CAP = parseCap(query.get('max_points'), 4000);

function parseCap(text, fallback) {
  const n = Number.parseInt(text ?? '', 10);
  return Number.isFinite(n) && n >= 1 ? Math.min(n, 1000000) : fallback;
}

// A calibration that moves nothing on screen by this much (CSS px) is not redrawn.
const REDRAW_PX = 0.5;

let raw = new Float64Array(0);  // every sample of the session, x y z interleaved
let rawCount = 0;
let generation = -1;  // of the sample buffer (samples.js starts a new one on a reset)
let units = '';       // the samples' unit, from the CSV header ("uT")
let calibration = null;  // {K, b, Kinv, target} applied to the drawn points
let calNote = 'no fit yet';  // said in the calibrated views when there is no calibration to apply

// Every `stride`-th sample is drawn, stride the smallest power of two that keeps at most
// PLOT_CAP of them, so that new samples only add points until the next doubling.
let stride = 1;
const panels = {
  raw: { pts: new Float64Array(0), n: 0, shape: null, frame: null },
  cal: { pts: new Float64Array(0), n: 0, shape: null, frame: null },
};

// The eight canvases: panel, kind and (projections) the two axes shown.
const CANVASES = [
  ['raw-3d', 'raw', '3d'], ['raw-xy', 'raw', '2d', 0, 1], ['raw-yz', 'raw', '2d', 1, 2], ['raw-xz', 'raw', '2d', 0, 2],
  ['cal-3d', 'cal', '3d'], ['cal-xy', 'cal', '2d', 0, 1], ['cal-yz', 'cal', '2d', 1, 2], ['cal-xz', 'cal', '2d', 0, 2],
].map(([id, panel, kind, a, b]) => ({ id, panel, kind, a, b, valid: false, drawn: 0, visible: true }));

function strideFor(count) {
  let s = 1;
  while (Math.ceil(count / s) > PLOT_CAP) s *= 2;
  return s;
}

export function setSamples(values, count, bufferGeneration, sampleUnits) {
  const restart = bufferGeneration !== generation || count < rawCount;
  raw = values;
  rawCount = count;
  generation = bufferGeneration;
  if (sampleUnits !== undefined && sampleUnits !== units) {
    units = sampleUnits;
    invalidate('raw');
  }
  $('figure-card').dataset.samples = String(count);
  const s = strideFor(count);
  if (restart || s !== stride) {
    stride = s;
    rethin();
  } else {
    appendNew();
  }
  describe();
  schedule();
}

// parts {K, b, target, units} of a result for these samples, or null with why none is applied.
// A calibration in another unit than the samples' is not applied (its b would be misplaced).
export function setCalibration(parts, why = 'no fit yet') {
  const K = parts ? parts.K : null;
  const b = parts ? parts.b : null;
  calNote = why;
  let next = null;
  if (Array.isArray(K) && K.length === 3 && Array.isArray(b) && b.length === 3) {
    next = { K, b, Kinv: inverse3(K), target: Number(parts.target) || 1, units: parts.units || '' };
    if (next.units && units && next.units !== units) {
      calNote = `the fit is in ${unitName(next.units)}, the samples in ${unitName(units)}`;
      next = null;
    }
  }
  if (next && calibration && looksSame(calibration, next)) return;
  calibration = next;
  panels.cal.pts = new Float64Array(0);
  panels.cal.n = 0;
  calibrateNew();
  for (const key of ['raw', 'cal']) reframe(key);
  describe();
  schedule();
}

// Takes every stride-th sample afresh (a new buffer or a new stride).
function rethin() {
  for (const key of ['raw', 'cal']) {
    panels[key].pts = new Float64Array(0);
    panels[key].n = 0;
  }
  appendNew(true);
}

function grow(panel, n) {
  if (3 * n <= panel.pts.length) return;
  const next = new Float64Array(Math.max(3 * n, 2 * panel.pts.length, 3 * 256));
  next.set(panel.pts.subarray(0, 3 * panel.n));
  panel.pts = next;
}

// Adds the samples after the drawn ones (every stride-th); a panel whose frame they leave is
// framed again (and so redrawn).
function appendNew(reframeAll = false) {
  const r = panels.raw;
  const total = Math.ceil(rawCount / stride);
  if (total <= r.n && !reframeAll) return;
  grow(r, total);
  for (let k = r.n; k < total; k++) {
    const s = 3 * k * stride;
    r.pts[3 * k] = raw[s];
    r.pts[3 * k + 1] = raw[s + 1];
    r.pts[3 * k + 2] = raw[s + 2];
  }
  const from = r.n;
  r.n = total;
  calibrateNew();
  for (const key of ['raw', 'cal']) {
    const p = panels[key];
    if (reframeAll || !p.frame || !inside(p.frame, p.pts, from, p.n)) reframe(key);
  }
}

// Calibrates the raw points the calibrated panel does not have yet.
function calibrateNew() {
  const r = panels.raw;
  const c = panels.cal;
  if (!calibration) {
    c.n = 0;
    return;
  }
  grow(c, r.n);
  const { K, b } = calibration;
  for (let k = c.n; k < r.n; k++) {
    const dx = r.pts[3 * k] - b[0];
    const dy = r.pts[3 * k + 1] - b[1];
    const dz = r.pts[3 * k + 2] - b[2];
    for (let row = 0; row < 3; row++) c.pts[3 * k + row] = K[row][0] * dx + K[row][1] * dy + K[row][2] * dz;
  }
  c.n = r.n;
}

// Outline shapes x = center + M u over unit vectors u. Raw: the fitted ellipsoid
// {m : |K (m - b)| = R}, i.e. m = b + R K^-1 u. Calibrated: the sphere of radius R.
function shapeOf(key) {
  if (!calibration) return null;
  const R = calibration.target;
  if (key === 'cal') return { center: [0, 0, 0], M: [[R, 0, 0], [0, R, 0], [0, 0, R]] };
  return calibration.Kinv ? { center: calibration.b, M: calibration.Kinv.map((row) => row.map((v) => v * R)) } : null;
}

function reframe(key) {
  const p = panels[key];
  p.shape = shapeOf(key);
  p.frame = frameOf(p.pts, p.n, p.shape);
  invalidate(key);
}

function invalidate(key, kind = null) {
  for (const c of CANVASES) if (c.panel === key && (!kind || c.kind === kind)) c.valid = false;
}

// The points from..n all within the frame's box (so the canvas's scale still holds them).
function inside(frame, pts, from, n) {
  for (let k = from; k < n; k++) {
    for (let a = 0; a < 3; a++) {
      if (Math.abs(pts[3 * k + a] - frame.center[a]) > frame.half) return false;
    }
  }
  return true;
}

// Would the new calibration move a drawn point or outline by half a pixel or more? The points
// are affine in the calibration, so the largest move over the raw frame's box is at a corner.
function looksSame(old, next) {
  if (old.target !== next.target || old.units !== next.units || !old.Kinv !== !next.Kinv) return false;
  const rawFrame = panels.raw.frame;
  const calFrame = panels.cal.frame;
  if (!rawFrame || !calFrame || panels.cal.n === 0) return false;
  const px = (frame, key) => {
    // Sizes as last drawn (reading clientWidth here would force a layout).
    const smallest = Math.min(...CANVASES.filter((c) => c.panel === key).map((c) => {
      const logical = $(c.id).logical;
      return logical ? Math.min(logical.width, logical.height) : 100;
    }));
    return frame.half / Math.max(10, smallest / 2 - 14);
  };
  let move = 0;
  for (let corner = 0; corner < 8; corner++) {
    const m = [0, 1, 2].map((a) => rawFrame.center[a] + ((corner >> a) & 1 ? 1 : -1) * rawFrame.half);
    for (let row = 0; row < 3; row++) {
      const c = (cal) => [0, 1, 2].reduce((sum, j) => sum + cal.K[row][j] * (m[j] - cal.b[j]), 0);
      move = Math.max(move, Math.abs(c(old) - c(next)));
    }
  }
  if (move >= REDRAW_PX * px(calFrame, 'cal')) return false;
  // The raw outline: |Δcenter| + |ΔM| (Frobenius) bounds how far any of its points moves.
  let outline = Math.hypot(...[0, 1, 2].map((a) => old.b[a] - next.b[a]));
  if (old.Kinv) {
    let sq = 0;
    for (let i = 0; i < 3; i++) for (let j = 0; j < 3; j++) sq += ((old.Kinv[i][j] - next.Kinv[i][j]) * old.target) ** 2;
    outline += Math.sqrt(sq);
  }
  return outline < REDRAW_PX * px(rawFrame, 'raw');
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

// Center (per axis) and one half-range for all axes, so projections keep equal scale and
// the squash of soft iron stays visible.
function frameOf(pts, n, shape) {
  const lo = [Infinity, Infinity, Infinity];
  const hi = [-Infinity, -Infinity, -Infinity];
  for (let k = 0; k < 3 * n; k += 3) {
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

// The unit of a panel's numbers: the samples' for the raw panel; the calibrated panel is in
// units of the target field, which is the samples' unit unless the target is the unit sphere.
function unitOf(key) {
  if (key === 'raw') return unitName(units);
  return calibration && calibration.target !== 1 ? unitName(calibration.units || units) : '';
}

// Text alternatives: what each view shows, for a screen reader; and the note under the title.
function describe() {
  for (const key of ['raw', 'cal']) {
    const n = panels[key].n;
    const what = key === 'raw' ? 'raw samples m' : 'calibrated samples C = K (m − b)';
    const shape = panels[key].shape ? (key === 'raw' ? ', with the fitted ellipsoid' : ', with the target sphere') : '';
    const empty = key === 'cal' && n === 0 ? ` (${calNote})` : '';
    const unit = unitOf(key) ? `, in ${unitOf(key)}` : (key === 'cal' && n > 0 ? ', in units of the target field' : '');
    for (const [suffix, view] of [['3d', '3-D view, arrow keys turn it'], ['xy', 'XY projection'], ['yz', 'YZ projection'], ['xz', 'XZ projection']]) {
      const label = `${what}, ${view}: ${n} points${unit}${shape}${empty}`;
      const canvas = $(`${key}-${suffix}`);
      if (canvas.getAttribute('aria-label') !== label) canvas.setAttribute('aria-label', label);
    }
  }
  // data-points: what each canvas shows from its next frame on; data-drawn (set when drawn):
  // what it has drawn.
  for (const c of CANVASES) $(c.id).dataset.points = String(panels[c.panel].n);
  const shown = panels.raw.n;
  setText('plot-note', rawCount > shown ? `Showing ${shown} of ${rawCount} samples (1 in ${stride}, for drawing).`
                                         : `${rawCount} samples.`);
}

// ------------------------------------------------------------------ drawing

let framePending = false;
function schedule() {
  if (framePending) return;
  framePending = true;
  requestAnimationFrame(() => {
    framePending = false;
    drawDue();
  });
}

// Each visible canvas: drawn afresh when invalid, else only the points it lacks.
function drawDue() {
  if (document.hidden) return;
  for (const c of CANVASES) {
    const canvas = $(c.id);
    if (!c.visible) {
      // Off screen: not drawn, but what it held is cleared once it is out of date, so that
      // scrolling it into view never shows an old calibration for a frame.
      if (!c.valid && c.drawn > 0 && canvas.logical) {
        canvas.getContext('2d').clearRect(0, 0, canvas.width, canvas.height);
        c.drawn = 0;
        canvas.dataset.drawn = '0';
      }
      continue;
    }
    const panel = panels[c.panel];
    let ctx = c.valid ? keep(canvas) : null;
    if (c.valid && ctx && c.drawn === panel.n) continue;
    let from = c.drawn;
    if (!ctx || panel.n < c.drawn) {
      ctx = prepare(canvas);
      from = 0;
      c.drawn = 0;
      if (!ctx) continue;
      canvas.dataset.fullDraws = String(Number(canvas.dataset.fullDraws || 0) + 1);
      if (c.kind === '3d') background3d(ctx, canvas, panel, c.panel);
      else background2d(ctx, canvas, panel, c.a, c.b, c.panel);
    } else {
      canvas.dataset.appends = String(Number(canvas.dataset.appends || 0) + 1);
    }
    if (c.kind === '3d') points3d(ctx, canvas, panel, from);
    else points2d(ctx, canvas, panel, c.a, c.b, from);
    c.valid = true;
    c.drawn = panel.n;
    canvas.dataset.drawn = String(panel.n);
    if (c.kind === '3d') {
      canvas.dataset.yaw = view.yaw.toFixed(3);
      canvas.dataset.pitch = view.pitch.toFixed(3);
    }
  }
}

const view = { yaw: -0.65, pitch: 0.35 };  // shared by both 3-D views, so they turn together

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

function screen3d(canvas, frame) {
  const { width, height } = canvas.logical;
  const { center, half } = frame;
  const scale = (Math.min(width, height) / 2 - 14) / (half * 1.05);
  return (x, y, z) => {
    const [u, depth, v] = rotate(x - center[0], y - center[1], z - center[2]);
    return [width / 2 + u * scale, height / 2 - v * scale, depth];
  };
}

const DEPTH_SHADES = 8;
const AXIS_COLORS = ['#c62828', '#1a7f37', '#1f6feb'];

// Axes through the origin (or the frame's center when the origin is far), labelled at their
// positive ends, the unit in a corner, and the outline.
function background3d(ctx, canvas, panel, key) {
  const { width, height } = canvas.logical;
  if (panel.n === 0) {
    emptyNote(ctx, width, height, key === 'cal' ? calNote : 'no samples yet');
    return;
  }
  const { center, half } = panel.frame;
  const toScreen = screen3d(canvas, panel.frame);
  ctx.lineWidth = 1;
  ctx.font = '11px system-ui, sans-serif';
  ctx.textAlign = 'center';
  ctx.textBaseline = 'middle';
  const through = panel.frame.origin ? [0, 0, 0] : center;
  for (let a = 0; a < 3; a++) {
    const end = [...through];
    const start = [...through];
    end[a] = center[a] + half;  // spans the frame, wherever the axes cross
    start[a] = center[a] - half;
    const [x0, y0] = toScreen(...start);
    const [x1, y1] = toScreen(...end);
    ctx.strokeStyle = AXIS_COLORS[a];
    ctx.globalAlpha = 0.5;
    ctx.beginPath();
    ctx.moveTo(x0, y0);
    ctx.lineTo(x1, y1);
    ctx.stroke();
    ctx.globalAlpha = 1;
    ctx.fillStyle = AXIS_COLORS[a];
    const clamp = (v, hi) => Math.max(7, Math.min(hi - 7, v));
    ctx.fillText('xyz'[a], clamp(x1 + (x1 - x0) * 0.04, width), clamp(y1 + (y1 - y0) * 0.04, height));
  }
  ctx.fillStyle = '#667085';
  ctx.textAlign = 'left';
  ctx.textBaseline = 'bottom';
  const unit = unitOf(key);
  ctx.fillText(`axes ±${fmtShort(half)}${unit ? ` ${unit}` : key === 'cal' ? ' (target field = 1)' : ''}`, 4, height - 3);
  if (panel.shape) drawWireframe(ctx, panel.shape, toScreen);
}

// Points batched into a few depth shades (near = dark) instead of sorting; points added later
// are drawn over the earlier ones.
function points3d(ctx, canvas, panel, from) {
  const n = panel.n;
  if (n === 0 || from >= n) return;
  const toScreen = screen3d(canvas, panel.frame);
  const half = panel.frame.half;
  const buckets = Array.from({ length: DEPTH_SHADES }, () => []);
  for (let k = from; k < n; k++) {
    const [sx, sy, depth] = toScreen(panel.pts[3 * k], panel.pts[3 * k + 1], panel.pts[3 * k + 2]);
    const t = Math.max(0, Math.min(DEPTH_SHADES - 1, Math.floor((depth / (half * 1.8) + 0.5) * DEPTH_SHADES)));
    buckets[t].push(sx, sy);
  }
  const dot = n > 2000 ? 1.6 : 2.2;
  for (let t = DEPTH_SHADES - 1; t >= 0; t--) {  // far first
    const light = 25 + 45 * t / (DEPTH_SHADES - 1);
    ctx.fillStyle = `hsl(214, 70%, ${light}%)`;
    const bucket = buckets[t];
    for (let k = 0; k < bucket.length; k += 2) ctx.fillRect(bucket[k] - dot / 2, bucket[k + 1] - dot / 2, dot, dot);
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

function screen2d(canvas, frame, a, b) {
  const { width, height } = canvas.logical;
  const scale = (Math.min(width, height) / 2 - 14) / frame.half;
  return [(value) => width / 2 + (value - frame.center[a]) * scale, (value) => height / 2 - (value - frame.center[b]) * scale];
}

// One projection (axes a, b) with equal scale on both axes: its axis names with the unit, the
// origin cross, and the fitted outline: the ellipse bounding the projection of x = c + M u, which
// is c_ab + L (cos t, sin t) with L L^T = P P^T, P the rows a and b of M.
function background2d(ctx, canvas, panel, a, b, key) {
  const { width, height } = canvas.logical;
  const names = 'XYZ';
  const unit = unitOf(key);
  ctx.fillStyle = '#667085';
  ctx.font = '11px system-ui, sans-serif';
  ctx.textBaseline = 'top';
  ctx.textAlign = 'left';
  ctx.fillText(`${names[a]}${names[b]}${unit ? ` (${unit})` : ''}`, 4, 3);
  if (panel.n === 0) return;
  ctx.textAlign = 'right';
  ctx.textBaseline = 'bottom';
  ctx.fillText(`±${fmtShort(panel.frame.half)}${unit ? ` ${unit}` : ''}`, width - 3, height - 2);
  const [sx, sy] = screen2d(canvas, panel.frame, a, b);

  // origin cross: for raw data its distance from the center is the hard-iron offset
  ctx.strokeStyle = '#c0c6d0';
  ctx.lineWidth = 1;
  ctx.beginPath();
  ctx.moveTo(sx(0), 0);
  ctx.lineTo(sx(0), height);
  ctx.moveTo(0, sy(0));
  ctx.lineTo(width, sy(0));
  ctx.stroke();

  if (panel.shape) {
    const M = panel.shape.M;
    const s11 = M[a][0] ** 2 + M[a][1] ** 2 + M[a][2] ** 2;
    const s12 = M[a][0] * M[b][0] + M[a][1] * M[b][1] + M[a][2] * M[b][2];
    const s22 = M[b][0] ** 2 + M[b][1] ** 2 + M[b][2] ** 2;
    const l11 = Math.sqrt(s11);
    const l21 = l11 > 0 ? s12 / l11 : 0;
    const l22 = Math.sqrt(Math.max(0, s22 - l21 * l21));
    const c = panel.shape.center;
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

function points2d(ctx, canvas, panel, a, b, from) {
  const n = panel.n;
  if (n === 0 || from >= n) return;
  const [sx, sy] = screen2d(canvas, panel.frame, a, b);
  ctx.fillStyle = 'rgba(31, 111, 235, 0.55)';
  const dot = n > 2000 ? 1.2 : 1.8;
  for (let k = from; k < n; k++) {
    ctx.fillRect(sx(panel.pts[3 * k + a]) - dot / 2, sy(panel.pts[3 * k + b]) - dot / 2, dot, dot);
  }
}

// ------------------------------------------------------------------ turning, resizing, visibility

const KEY_STEP_RAD = Math.PI / 36;  // 5° per arrow key press

function turn(dYaw, dPitch) {
  view.yaw += dYaw;
  view.pitch = Math.max(-Math.PI / 2, Math.min(Math.PI / 2, view.pitch + dPitch));
  invalidate('raw', '3d');
  invalidate('cal', '3d');
  schedule();
}

// Drag (mouse, pen or touch: pointer events) or the arrow keys turn both 3-D views.
function wireRotation() {
  for (const canvas of [$('raw-3d'), $('cal-3d')]) {
    canvas.addEventListener('keydown', (event) => {
      const steps = { ArrowLeft: [-1, 0], ArrowRight: [1, 0], ArrowUp: [0, -1], ArrowDown: [0, 1] }[event.key];
      if (!steps) return;
      event.preventDefault();
      turn(steps[0] * KEY_STEP_RAD, steps[1] * KEY_STEP_RAD);
    });
    let last = null;
    canvas.addEventListener('pointerdown', (event) => {
      last = [event.clientX, event.clientY];
      canvas.setPointerCapture(event.pointerId);
      event.preventDefault();
    });
    canvas.addEventListener('pointermove', (event) => {
      if (!last) return;
      turn((event.clientX - last[0]) * 0.01, (event.clientY - last[1]) * 0.01);
      last = [event.clientX, event.clientY];
    });
    const end = () => {
      last = null;
    };
    canvas.addEventListener('pointerup', end);
    canvas.addEventListener('pointercancel', end);
  }
}

// Canvases follow their CSS size (grid reflow, phone rotation); onResize redraws the others.
function wireResize(onResize) {
  let pending = false;
  const observer = new ResizeObserver(() => {
    if (pending) return;
    pending = true;
    requestAnimationFrame(() => {
      pending = false;
      onResize();
      for (const c of CANVASES) c.valid = false;
      drawDue();
    });
  });
  for (const canvas of document.querySelectorAll('canvas')) observer.observe(canvas);
}

// Off-screen canvases are not drawn; one scrolled into view is brought up to date.
function wireVisibility() {
  const byId = new Map(CANVASES.map((c) => [c.id, c]));
  const observer = new IntersectionObserver((entries) => {
    for (const entry of entries) byId.get(entry.target.id).visible = entry.isIntersecting;
    schedule();
  });
  for (const c of CANVASES) observer.observe($(c.id));
  document.addEventListener('visibilitychange', () => {
    if (!document.hidden) schedule();
  });
}

export function initPlots(onResize) {
  document.body.dataset.plotCap = String(PLOT_CAP);
  wireRotation();
  wireResize(onResize);
  wireVisibility();
  describe();
  schedule();
}
