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
};

function exportPath(sessionId, format) {
  const base = `/sessions/${encodeURIComponent(sessionId)}/result`;
  return format === 'json' ? base : `${base}?format=${encodeURIComponent(format)}`;
}

export function wireDownloads(stateNow) {
  for (const link of document.querySelectorAll('a.download')) {
    link.addEventListener('click', (event) => {
      event.preventDefault();
      if (link.getAttribute('aria-disabled') === 'true') return;
      download(link.dataset.format, stateNow());
    });
  }
}

async function download(format, state) {
  const shown = shownResult();
  if (!shown) return;
  try {
    const response = await api(exportPath(shown.sessionId, format));
    if (!response.ok) {
      showError(`download: ${await errorText(response)}`, 'DOWNLOAD', state);
      return;
    }
    const blob = await response.blob();
    const url = URL.createObjectURL(blob);
    const anchor = document.createElement('a');
    anchor.href = url;
    anchor.download = (FILE_NAMES[format] || ((stem) => `${stem}.txt`))(`magcal-${shown.sessionId}`);
    document.body.append(anchor);
    anchor.click();
    anchor.remove();
    setTimeout(() => URL.revokeObjectURL(url), 10000);
  } catch (error) {
    showError(`download: ${error.message}`, 'NETWORK', state);
  }
}
