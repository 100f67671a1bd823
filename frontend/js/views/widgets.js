// Small shared page pieces: status badges, cards, forms.
import { api } from '../api.js';
import { announceNext, field, h, redrawPage } from '../dom.js';
import { differenceText } from '../format.js';

const STATUS_TEXT = {
  queued: 'Queued', running: 'Analysing', succeeded: 'Analysed', failed: 'Failed',
};

/** Whether an analysis status is one that has not ended (queued or running). */
export function inFlight(status) {
  return status === 'queued' || status === 'running';
}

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

/** A button that analyses the session again for the patient's record as it is now
 * (POST /sessions/{id}/analyses) and then shows the session page again, which follows the new
 * analysis; a refusal (409: one is running, or nothing would change) is shown beside it. */
export function reanalyseButton(sessionId, label = 'Re-analyse for the current record') {
  const error = h('span', { class: 'reanalyse-error', role: 'alert' });
  const button = h('button', { type: 'button', 'data-testid': 'reanalyse' }, label);
  button.addEventListener('click', async () => {
    button.disabled = true;
    error.textContent = '';
    try {
      const answer = await api.reanalyse(sessionId);
      announceNext(`Analysing the session again (${differenceText(answer.reason)}).`); // after the redraw
      if (location.hash === `#/sessions/${sessionId}`) {
        redrawPage();
      } else {
        location.hash = `#/sessions/${sessionId}`;
      }
    } catch (e) {
      error.textContent = ` ${e.message}`;
      button.disabled = false;
    }
  });
  return h('span', { class: 'reanalyse no-print' }, button, error);
}

/** The measured segment lengths a patient's record may give (blank: the model estimates them
 * from the stature, Table 2-1); the service checks each against the stature. */
export const SEGMENT_FIELDS = [
  ['upper_leg_m', 'Upper leg (m)'], ['lower_leg_m', 'Lower leg (m)'],
  ['ankle_height_m', 'Ankle height (m)'], ['foot_length_m', 'Foot length (m)'],
];

/** The fields of the body the model is built from and the AFO side, for the new-patient and
 * the record forms, filled from `values` (a patient) when given; with `segments`, the measured
 * segment lengths too. */
export function bodyFields(values = {}, { segments = false } = {}) {
  const number = (name, attrs) => h('input', { name, type: 'number', ...attrs, value: values[name] ?? '' });
  const select = (name, options) => {
    const el = h('select', { name, required: true }, options.map((o) => h('option', { value: o }, o)));
    if (values[name]) el.value = values[name];
    return el;
  };
  // step 'any': the API keeps any precision, and a stored 70.25 kg must not block the form
  return [
    field('Stature (m)', number('stature_m', { step: 'any', min: 1.0, max: 2.3, required: true })),
    field('Body mass (kg)', number('mass_kg', { step: 'any', min: 20, max: 250, required: true })),
    field('Sex', select('sex', ['female', 'male'])),
    field('AFO side', select('afo_side', ['left', 'right'])),
    segments ? SEGMENT_FIELDS.map(([name, label]) => field(label,
      number(name, { step: 'any', min: 0.01, max: 1 }), 'measured; blank: estimated from the stature'))
      : null,
  ];
}
