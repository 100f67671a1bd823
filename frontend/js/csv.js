// CSV export of a session's cycle results and summary (RFC 4180 quoting). Pure functions.

/** Quote one CSV cell when needed. */
export function csvCell(value) {
  if (value === null || value === undefined) return '';
  if (typeof value === 'number') return Number.isFinite(value) ? String(value) : '';
  if (typeof value === 'object') return csvCell(JSON.stringify(value)); // never "[object Object]"
  const s = String(value);
  return /[",\r\n]/.test(s) ? `"${s.replace(/"/g, '""')}"` : s;
}

export function csvLine(values) {
  return values.map(csvCell).join(',');
}

/** Worst |residual| / tolerance of a cycle, or null. */
export function worstResidualRatio(cycle) {
  const residuals = cycle.constraint_residuals || {};
  const tolerances = cycle.tolerances || {};
  let worst = null;
  for (const [name, r] of Object.entries(residuals)) {
    const tol = tolerances[name];
    if (r === null || r === undefined || !tol) continue;
    const ratio = Math.abs(r) / tol;
    worst = worst === null ? ratio : Math.max(worst, ratio);
  }
  return worst;
}

/** The six joint columns of the model's joint arrays (theta_deg order: hip, knee, ankle of
 * the left leg, then of the right). */
export const JOINT_NAMES = ['hip_left', 'knee_left', 'ankle_left', 'hip_right', 'knee_right', 'ankle_right'];

/**
 * A cycle's gait outputs as flat columns: nested objects become `key_sub` columns and arrays
 * `key_<joint>` (six joint values) or `key_<i>`, so no cell is "[object Object]" or a list.
 * E.g. {peak_theta_deg: {max: [6 values]}} -> peak_theta_deg_max_hip_left, ...
 */
export function flattenGait(gait, prefix = '', out = {}) {
  for (const [key, value] of Object.entries(gait || {})) {
    const name = prefix ? `${prefix}_${key}` : key;
    if (Array.isArray(value)) {
      const names = value.length === JOINT_NAMES.length ? JOINT_NAMES : value.map((_, i) => String(i));
      flattenGait(Object.fromEntries(value.map((v, i) => [names[i], v])), name, out);
    } else if (value !== null && typeof value === 'object') {
      flattenGait(value, name, out);
    } else {
      out[name] = value;
    }
  }
  return out;
}

function gaitKeys(flat) {
  const keys = [];
  for (const g of flat) {
    for (const key of Object.keys(g)) if (!keys.includes(key)) keys.push(key);
  }
  return keys;
}

function residualKeys(cycles) {
  const keys = [];
  for (const c of cycles) {
    for (const key of Object.keys(c.constraint_residuals || {})) if (!keys.includes(key)) keys.push(key);
  }
  return keys;
}

/** One row per cycle: index, feasible, every gait output, every constraint residual. */
export function cyclesCsv(cycles) {
  const flat = cycles.map((c) => flattenGait(c.gait));
  const gk = gaitKeys(flat);
  const rk = residualKeys(cycles);
  const header = ['cycle_index', 'feasible', ...gk, ...rk.map((k) => `residual_${k}`)];
  const rows = cycles.map((c, i) => csvLine([
    c.index, c.feasible ? 'true' : 'false',
    ...gk.map((k) => flat[i][k]), ...rk.map((k) => c.constraint_residuals?.[k]),
  ]));
  return [csvLine(header), ...rows].join('\r\n') + '\r\n';
}

/** One row per summarised metric: metric, mean, sd, n, basis (summary.basis: "measured" by
 * the IMU, "constrained" by its constraints, or the "model" estimate, as the cards and FHIR's
 * Observation.method say; empty for a summary from before it was recorded); then the counts. */
export function summaryCsv(summary) {
  const basis = summary.basis || {};
  const lines = [csvLine(['metric', 'mean', 'sd', 'n', 'basis'])];
  for (const [metric, stat] of Object.entries(summary.gait || {})) {
    lines.push(csvLine([metric, stat.mean, stat.sd, stat.n, basis[metric] ?? '']));
  }
  lines.push(csvLine(['n_cycles', summary.n_cycles, '', '', '']));
  lines.push(csvLine(['n_feasible', summary.n_feasible, '', '', '']));
  for (const [metric, value] of Object.entries(summary.si_of_means || {})) {
    lines.push(csvLine([`${metric}_of_means`, value, '', '', basis[metric] ?? '']));
  }
  return lines.join('\r\n') + '\r\n';
}

/** Both tables in one file, separated by a blank line, with a title line each. */
export function sessionCsv(results) {
  return `# cycles\r\n${cyclesCsv(results.cycles || [])}\r\n# summary\r\n${summaryCsv(results.summary || {})}`;
}

/** Offer `text` as a download called `filename` (browser only). */
export function download(filename, text, type = 'text/csv') {
  const url = URL.createObjectURL(new Blob([text], { type: `${type};charset=utf-8` }));
  const a = document.createElement('a');
  a.href = url;
  a.download = filename;
  document.body.append(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(url), 1000);
}
