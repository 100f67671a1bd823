// Drag-and-drop upload of a session file with live analysis progress.
import { api, waitForAnalysis } from '../api.js';
import { announce, field, h, mount } from '../dom.js';
import { progressBar } from './widgets.js';

function noticeLine({ name, sessionId }) {
  return h('p', { 'data-testid': 'upload-done' }, `${name}: analysis finished. `,
    h('a', { href: `#/sessions/${sessionId}` }, 'Open the session'));
}

/**
 * The upload panel for `patient`; `devices` are the patient's active devices.
 * `onDone({name, sessionId})` runs once the analysis succeeded; `notice` is the last one.
 * `signal` aborts when the page is left: the progress polling stops and onDone never runs
 * (the analysis goes on on the server; the patient page shows it when opened again).
 */
export function uploadPanel(patient, devices, onDone, notice = null, signal = undefined) {
  const active = devices.filter((d) => !d.revoked_at);
  const deviceSelect = h('select', { name: 'device_id' },
    active.map((d) => h('option', { value: d.id }, d.serial)));
  const input = h('input', { type: 'file', accept: '.csv,.json,text/csv,application/json', class: 'sr-only', id: 'session-file' });
  const zone = h('label', { class: 'dropzone', for: 'session-file', tabindex: '0', 'data-testid': 'dropzone' },
    h('strong', {}, 'Drop a session file here'), ' or press Enter to choose one (CSV or JSON).');
  const progressSlot = h('div', { class: 'upload-progress' }, notice ? noticeLine(notice) : null);
  const panel = h('section', { class: 'card', 'aria-labelledby': 'upload-title' },
    h('h2', { id: 'upload-title' }, 'Upload a session'),
    active.length ? [field('Upload for device', deviceSelect), zone, input, progressSlot]
      : h('p', {}, 'Register a device first: each session belongs to a device and its AFO.'));

  async function upload(file) {
    if (!file) return;
    const bar = progressBar(`Analysis of ${file.name}`);
    const line = h('p', {}, `Uploading ${file.name}…`);
    mount(progressSlot, line, bar.element);
    try {
      const accepted = await api.uploadSession(deviceSelect.value, file);
      line.textContent = accepted.duplicate
        ? `${file.name} was already uploaded: showing its analysis.`
        : `${file.name} uploaded; analysing…`;
      const analysis = await waitForAnalysis(accepted.analysis_id, (a) => bar.update(a), { signal });
      bar.update(analysis);
      announce(`Analysis of ${file.name} finished.`);
      onDone({ name: file.name, sessionId: accepted.session_id });
    } catch (e) {
      if (e.name === 'AbortError' || signal?.aborted) return; // the page was left
      line.textContent = `${file.name}: ${e.message}`;
      line.className = 'form-error';
      announce(`Upload of ${file.name} failed: ${e.message}`, 'error');
    }
  }

  zone.addEventListener('keydown', (event) => {
    if (event.key === 'Enter' || event.key === ' ') {
      event.preventDefault();
      input.click();
    }
  });
  zone.addEventListener('dragover', (event) => {
    event.preventDefault();
    zone.classList.add('over');
  });
  zone.addEventListener('dragleave', () => zone.classList.remove('over'));
  zone.addEventListener('drop', (event) => {
    event.preventDefault();
    zone.classList.remove('over');
    upload(event.dataTransfer.files[0]);
  });
  input.addEventListener('change', () => {
    upload(input.files[0]);
    input.value = '';
  });
  return panel;
}
