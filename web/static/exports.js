// Downloads of the shown result (JSON and the C / ArduPilot / PX4 exports), fetched from that
// result's own session (/sessions/{id}/result), with the token, and saved from a blob (a plain
// link could not send the Authorization header).
import { api, errorText, showError } from './api.js';
import { shownResult } from './result.js';

const FILE_NAMES = {
  json: (stem) => `${stem}.json`,
  c: (stem) => `${stem}.h`,
  ardupilot: (stem) => `${stem}-ardupilot.parm`,
  px4: (stem) => `${stem}-px4.params`,
  samples: (stem) => `${stem}-samples.csv`,
};

// The export's query: the format, and for the autopilots the frame options chosen on the page
// (driver, external, orient: web/API.md; the daemon's defaults when left alone).
function exportQuery(format) {
  if (format === 'json') return '';
  const params = new URLSearchParams({ format });
  if (format === 'ardupilot' || format === 'px4') {
    const driver = document.getElementById('export-driver').value;
    if (driver) params.set('driver', driver);
    if (document.getElementById('export-external').checked) params.set('external', 'true');
    const orient = document.getElementById('export-orient').value;
    if (orient !== '' && orient !== '0') params.set('orient', orient);
  }
  return `?${params}`;
}

function exportPath(sessionId, format) {
  return `/sessions/${encodeURIComponent(sessionId)}/result${exportQuery(format)}`;
}

// Links with data-format (and data-session for another than the shown result's; data-format
// "samples" is that session's samples CSV, without data-session the current session's) download
// through download().
export function wireDownloads(stateNow) {
  document.addEventListener('click', (event) => {
    const link = event.target instanceof Element ? event.target.closest('a.download') : null;
    if (!link) return;
    event.preventDefault();
    if (link.getAttribute('aria-disabled') === 'true') return;
    download(link.dataset.format, stateNow(), link.dataset.session);
  });
}

async function download(format, state, sessionId) {
  const shown = shownResult();
  const id = sessionId || (shown ? shown.sessionId : null);
  if (!id && format !== 'samples') return;
  try {
    const path = format !== 'samples' ? exportPath(id, format)
      : sessionId ? `/sessions/${encodeURIComponent(sessionId)}/samples` : '/samples';
    const response = await api(path);
    if (!response.ok) {
      showError(`download: ${await errorText(response)}`, 'DOWNLOAD', state);
      return;
    }
    const blob = await response.blob();
    const url = URL.createObjectURL(blob);
    const anchor = document.createElement('a');
    anchor.href = url;
    const stem = `magcal-${format === 'samples' ? response.headers.get('X-Magcal-Session') || 'samples' : id}`;
    anchor.download = (FILE_NAMES[format] || ((name) => `${name}.txt`))(stem);
    document.body.append(anchor);
    anchor.click();
    anchor.remove();
    setTimeout(() => URL.revokeObjectURL(url), 10000);
  } catch (error) {
    showError(`download: ${error.message}`, 'NETWORK', state);
  }
}
