// CSV export of a session's cycle results and summary (RFC 4180 quoting). Pure functions.

/** Quote one CSV cell when needed. */
export function csvCell(value) {
  if (value === null || value === undefined) return '';
  if (typeof value === 'number') return Number.isFinite(value) ? String(value) : '';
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

function gaitKeys(cycles) {
  const keys = [];
  for (const c of cycles) {
    for (const key of Object.keys(c.gait || {})) if (!keys.includes(key)) keys.push(key);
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
  const gk = gaitKeys(cycles);
  const rk = residualKeys(cycles);
  const header = ['cycle_index', 'feasible', ...gk, ...rk.map((k) => `residual_${k}`)];
  const rows = cycles.map((c) => csvLine([
    c.index, c.feasible ? 'true' : 'false',
    ...gk.map((k) => c.gait?.[k]), ...rk.map((k) => c.constraint_residuals?.[k]),
  ]));
  return [csvLine(header), ...rows].join('\r\n') + '\r\n';
}

/** One row per summarised metric: metric, mean, sd, n; then the counts. */
export function summaryCsv(summary) {
  const lines = [csvLine(['metric', 'mean', 'sd', 'n'])];
  for (const [metric, stat] of Object.entries(summary.gait || {})) {
    lines.push(csvLine([metric, stat.mean, stat.sd, stat.n]));
  }
  lines.push(csvLine(['n_cycles', summary.n_cycles, '', '']));
  lines.push(csvLine(['n_feasible', summary.n_feasible, '', '']));
  for (const [metric, value] of Object.entries(summary.si_of_means || {})) {
    lines.push(csvLine([`${metric}_of_means`, value, '', '']));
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
