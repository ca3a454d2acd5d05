// Canvas helpers shared by the coverage map and the plots.

// Sizes the canvas backing store to its CSS size times the pixel ratio and clears it.
export function prepare(canvas) {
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

// The context of a canvas drawn before, to draw more onto it (nothing cleared), or null when it
// was never drawn or its pixel ratio changed. Its CSS size is not read here (that would force a
// layout on every call): the caller redraws from prepare() when a ResizeObserver says it changed.
export function keep(canvas) {
  const logical = canvas.logical;
  if (!logical) return null;
  const ratio = window.devicePixelRatio || 1;
  if (canvas.width !== Math.round(logical.width * ratio) || canvas.height !== Math.round(logical.height * ratio)) return null;
  const ctx = canvas.getContext('2d');
  ctx.setTransform(ratio, 0, 0, ratio, 0, 0);
  return ctx;
}

export function emptyNote(ctx, width, height, text) {
  ctx.fillStyle = '#98a2b3';
  ctx.font = '13px system-ui, sans-serif';
  ctx.textAlign = 'center';
  ctx.textBaseline = 'middle';
  ctx.fillText(text, width / 2, height / 2);
}
