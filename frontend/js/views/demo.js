// Model demo (seed Appendix G, Fig. G1): stature, mass, sex, AFO stiffness and side in; the
// predicted periodic gait out, animated, with its joint-angle curves and gait outputs.
import { runSimulation } from '../api.js';
import { field, h, mount } from '../dom.js';
import { GAIT_METRICS, K_AFO_MAX, num } from '../format.js';
import { PERIODIC_E_MAX, isPeriodicGait } from '../gait/limitations.js';
import { gaitViewer } from '../gait/viewer.js';
import { card, formValues } from './widgets.js';

export async function demoView(main, signal) {
  let viewer = null;
  const error = h('p', { class: 'form-error', role: 'alert' });
  const run = h('button', { type: 'submit', class: 'primary' }, 'Simulate');
  const status = h('p', { class: 'muted', 'aria-live': 'polite' });
  const out = h('div');
  const form = h('form', { class: 'card form-grid', 'aria-labelledby': 'demo-form-title' },
    h('h2', { id: 'demo-form-title' }, 'Inputs'),
    field('Stature (m)', h('input', { name: 'stature_m', type: 'number', step: 0.01, min: 1.0, max: 2.3, value: 1.78, required: true })),
    field('Body mass (kg)', h('input', { name: 'mass_kg', type: 'number', step: 0.1, min: 20, max: 250, value: 68.4, required: true })),
    field('Sex', h('select', { name: 'sex' }, h('option', { value: 'male' }, 'male'), h('option', { value: 'female' }, 'female'))),
    field('AFO stiffness (Nm/deg)', h('input', { name: 'k_afo_nm_per_deg', type: 'number', step: 0.1, min: 0, max: K_AFO_MAX, value: 3.4 }),
      `0–${K_AFO_MAX}, the model's range; the clinical range is 0–8.2.`),
    field('AFO side', h('select', { name: 'afo_side' }, h('option', { value: 'left' }, 'left'),
      h('option', { value: 'right' }, 'right'), h('option', { value: 'none' }, 'none'))),
    field('Cycle starts with toe-off of', h('select', { name: 'start_side' },
      h('option', { value: 'right' }, 'right'), h('option', { value: 'left' }, 'left'))),
    run, error);
  form.addEventListener('submit', async (event) => {
    event.preventDefault();
    error.textContent = '';
    run.disabled = true;
    status.textContent = 'Searching the periodic gait…';
    try {
      const result = await runSimulation(formValues(form), (job) => {
        status.textContent = job.status === 'queued'
          ? 'Queued: waiting for a worker…'
          : `Searching the periodic gait… ${num(job.progress, 0)} %`;
      }, { signal });
      viewer?.destroy();
      viewer = null;
      if (result.status !== 'complete') {
        status.textContent = '';
        mount(out, h('p', { class: 'notice', role: 'alert' },
          `No complete gait cycle for these inputs (${result.phase ?? ''}: ${result.reason ?? 'incomplete'}).`));
        return;
      }
      const periodic = isPeriodicGait(result);
      status.textContent = periodic
        ? `Periodic gait found, global error E = ${num(result.global_error, 2)}.`
        : `Search done: no periodic gait, smallest global error E = ${num(result.global_error, 2)}.`;
      viewer = gaitViewer(result, { title: periodic ? 'Predicted gait' : 'Closest gait (not periodic)' });
      mount(out,
        periodic ? null : h('p', { class: 'notice', role: 'note', 'data-testid': 'demo-not-periodic' },
          h('strong', {}, 'No periodic gait found for these inputs. '),
          `The search's smallest global error is E = ${num(result.global_error, 2)} (a periodic `
          + `gait has E ≤ ${num(PERIODIC_E_MAX, 0)}): the cycle below does not end where it `
          + 'started, so its outputs are the model\'s best guess, not a prediction.'),
        h('div', { class: 'cards', 'data-testid': 'demo-outputs' }, GAIT_METRICS.map((m) =>
          card(`${m.label} (${m.unit})`, num(result.gait?.[m.key], m.digits)))),
        h('section', { class: 'card', 'aria-label': 'Animation' }, viewer.root));
    } catch (e) {
      if (e.name === 'AbortError') return; // the page was left
      status.textContent = '';
      error.textContent = e.message;
      // the results below were for other inputs: do not leave them under the error
      viewer?.destroy();
      viewer = null;
      mount(out);
    } finally {
      run.disabled = false;
    }
  });
  mount(main,
    h('div', { class: 'page-head' }, h('h1', {}, 'Model demo'),
      h('p', { class: 'muted' }, 'The forward PPCLMP model for a subject of your choosing, ' +
        'as in the dissertation\'s web demo (Appendix G): default lumped parameters, periodic gait.')),
    form, status, out);
  return { destroy: () => viewer?.destroy() };
}
