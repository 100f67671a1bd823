// Small shared page pieces: status badges, cards, forms.
import { h } from '../dom.js';

const STATUS_TEXT = {
  queued: 'Queued', running: 'Analysing', succeeded: 'Analysed', failed: 'Failed',
};

/** Badge of an analysis status (text, not colour alone). */
export function statusBadge(status, progress) {
  if (!status) return h('span', { class: 'badge none' }, 'No session');
  const text = STATUS_TEXT[status] || status;
  const pct = status === 'running' && progress !== undefined ? ` ${Math.round(progress)} %` : '';
  return h('span', { class: `badge ${status}` }, `${text}${pct}`);
}

/** A labelled progress bar for an analysis. */
export function progressBar(label) {
  const bar = h('progress', { max: 100, value: 0, 'aria-label': label });
  const text = h('span', { class: 'progress-text' }, 'Queued');
  return {
    element: h('div', { class: 'progress-row', 'data-testid': 'analysis-progress' }, bar, text),
    update(analysis) {
      bar.value = analysis.progress ?? 0;
      const stage = analysis.stage ? ` · ${analysis.stage}` : '';
      text.textContent = `${STATUS_TEXT[analysis.status] || analysis.status} ` +
        `${Math.round(analysis.progress ?? 0)} %${stage}`;
    },
  };
}

/** A summary card: label, value, optional detail. */
export function card(label, value, detail, testid) {
  return h('div', { class: 'stat-card', 'data-testid': testid },
    h('span', { class: 'stat-label' }, label),
    h('span', { class: 'stat-value' }, value),
    detail ? h('span', { class: 'stat-detail' }, detail) : null);
}

/** Read a form's named controls into an object, numbers converted where type=number. */
export function formValues(form) {
  const values = {};
  for (const el of form.elements) {
    if (!el.name) continue;
    if (el.value === '') continue;
    values[el.name] = el.type === 'number' ? Number(el.value) : el.value;
  }
  return values;
}
