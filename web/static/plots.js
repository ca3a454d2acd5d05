// The thesis's Figure 1.1: raw samples with the fitted ellipsoid and calibrated samples
// C = K (m − b) with the target sphere, each in 3-D (turned by drag or the arrow keys) and in
// three projections. Plain canvas code; large sessions are thinned for drawing only.
import { $, fmtShort, setText } from './format.js';
import { emptyNote, prepare } from './canvas.js';

const query = new URLSearchParams(location.search);
// Drawing cap: large sessions are thinned for drawing only (the fit always uses every sample).
export const PLOT_CAP = parseCap(query.get('max_points'), 4000);

function parseCap(text, fallback) {
  const n = Number.parseInt(text ?? '', 10);
  return Number.isFinite(n) && n >= 1 ? Math.min(n, 1000000) : fallback;
}

let raw = new Float64Array(0);  // every sample of the session, x y z interleaved
let rawCount = 0;
let calibration = null;  // {K, b, Kinv, target} of the shown result
let calNote = 'no fit yet';  // said in the calibrated views when there is no calibration to apply

export function setSamples(values, count) {
  raw = values;
  rawCount = count;
  $('figure-card').dataset.samples = String(count);
  drawPlots();
}

// parts {K, b, target} of a result for these samples, or null with why none is applied.
export function setCalibration(parts, why = 'no fit yet') {
  const K = parts ? parts.K : null;
  const b = parts ? parts.b : null;
  calNote = why;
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
  // Text alternatives: what each view shows, for a screen reader.
  for (const [key, data] of Object.entries(plotData)) {
    const n = data.pts.length / 3;
    const what = key === 'raw' ? 'raw samples m' : 'calibrated samples C = K (m − b)';
    const shape = data.shape ? (key === 'raw' ? ', with the fitted ellipsoid' : ', with the target sphere') : '';
    const empty = key === 'cal' && n === 0 ? ` (${calNote})` : '';
    for (const [suffix, view] of [['3d', '3-D view, arrow keys turn it'], ['xy', 'XY projection'], ['yz', 'YZ projection'], ['xz', 'XZ projection']]) {
      $(`${key}-${suffix}`).setAttribute('aria-label', `${what}, ${view}: ${n} points${shape}${empty}`);
    }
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
    emptyNote(ctx, width, height, canvas.id.startsWith('cal') ? calNote : 'no samples yet');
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

const KEY_STEP_RAD = Math.PI / 36;  // 5° per arrow key press

function turn(dYaw, dPitch) {
  view.yaw += dYaw;
  view.pitch = Math.max(-Math.PI / 2, Math.min(Math.PI / 2, view.pitch + dPitch));
  requestRedraw3d();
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

let redrawPending = false;
function requestRedraw3d() {
  if (redrawPending) return;
  redrawPending = true;
  requestAnimationFrame(() => {
    redrawPending = false;
    redraw3d();
  });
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
      drawPlots();
    });
  });
  for (const canvas of document.querySelectorAll('canvas')) observer.observe(canvas);
}

export function initPlots(onResize) {
  document.body.dataset.plotCap = String(PLOT_CAP);
  wireRotation();
  wireResize(onResize);
  drawPlots();
}
