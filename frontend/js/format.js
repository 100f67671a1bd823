// Number and date formatting for the dashboard. Pure functions (also used by node tests).

/** Format a number with `digits` decimals; '–' for missing values. */
export function num(value, digits = 2) {
  if (value === null || value === undefined || Number.isNaN(value)) return '–';
  return Number(value).toFixed(digits);
}

/** An AFO stiffness as the sweep and the server's reasons name it (Python's ``:g``, 6
 * significant digits), with at least one decimal ("2.05", "3.075", "2.0625", "6.0"), so "2.05"
 * is not shown as "2.0" beside a reason that says 2.05; '–' for missing values. */
export function stiffnessText(k) {
  if (k === null || k === undefined || Number.isNaN(k)) return '–';
  const text = String(Number(Number(k).toPrecision(6)));
  return text.includes('.') || text.includes('e') ? text : `${text}.0`;
}

/** "mean ± sd" from a {mean, sd} object; the mean alone when there is no SD (one cycle). */
export function meanSd(stat, digits = 2) {
  if (!stat || stat.mean === null || stat.mean === undefined) return '–';
  if (stat.sd === null || stat.sd === undefined || Number.isNaN(stat.sd)) return num(stat.mean, digits);
  return `${num(stat.mean, digits)} ± ${num(stat.sd, digits)}`;
}

/** Fewer feasible cycles than this and a session mean is flagged as unreliable. */
export const FEW_CYCLES = 3;

/** "n = 7", or with fewer than FEW_CYCLES "n = 1, no SD" / "n = 2, few cycles"; '' without n. */
export function nText(n) {
  if (typeof n !== 'number') return '';
  if (n < 2) return `n = ${n}, no SD`;
  if (n < FEW_CYCLES) return `n = ${n}, few cycles`;
  return `n = ${n}`;
}

/** A compact local date-time, e.g. "2026-12-12 19:16". */
export function dateTime(iso) {
  if (!iso) return '–';
  const d = new Date(iso);
  if (Number.isNaN(d.getTime())) return String(iso);
  const pad = (n) => String(n).padStart(2, '0');
  return `${d.getFullYear()}-${pad(d.getMonth() + 1)}-${pad(d.getDate())} ` +
    `${pad(d.getHours())}:${pad(d.getMinutes())}`;
}

/** "Carbon AFO · 3.4 Nm/deg" of an AFO ({label, stiffness_nm_per_deg}); says when unknown. */
export function afoText(afo, afoSide) {
  if (!afo) return afoSide === 'none' ? 'no AFO' : 'AFO not known';
  return `${afo.label} · ${num(afo.stiffness_nm_per_deg, 1)} Nm/deg`;
}

/** Gait metrics shown in summaries and tables: key, label, unit, decimals. */
export const GAIT_METRICS = [
  { key: 'walking_speed_m_s', label: 'Walking speed', unit: 'm/s', digits: 2 },
  { key: 'si_step_length_pct', label: 'SI step length', unit: '%', digits: 1 },
  { key: 'si_swing_time_pct', label: 'SI swing time', unit: '%', digits: 1 },
  { key: 'step_length_left_m', label: 'Step length L', unit: 'm', digits: 3 },
  { key: 'step_length_right_m', label: 'Step length R', unit: 'm', digits: 3 },
  { key: 'swing_time_left_s', label: 'Swing time L', unit: 's', digits: 3 },
  { key: 'swing_time_right_s', label: 'Swing time R', unit: 's', digits: 3 },
  { key: 'stance_time_left_s', label: 'Stance time L', unit: 's', digits: 3 },
  { key: 'stance_time_right_s', label: 'Stance time R', unit: 's', digits: 3 },
  { key: 'cycle_time_s', label: 'Cycle time', unit: 's', digits: 3 },
  { key: 'energy_j', label: 'Energy', unit: 'J', digits: 1 },
];

/** Normal bands the seed cites (Section 2.5, refs 67-68). */
export const NORMAL_BANDS = {
  si_step_length_pct: [0, 10],
  si_swing_time_pct: [0, 9],
};

/** The AFO stiffnesses the API accepts (Nm/deg): the model's range (app/model/cycle.py
 * K_AFO_RANGE_NM_PER_DEG; the API's schemas check the same bound). */
export const K_AFO_MAX = 20;

/** Parse "0, 1.5, 3" into numbers; throws a message naming the bad entry. */
export function parseStiffnesses(text) {
  const parts = text.split(/[\s,;]+/).filter(Boolean);
  if (!parts.length) throw new Error('Enter at least one stiffness.');
  const values = parts.map((p) => {
    const v = Number(p);
    if (!Number.isFinite(v) || v < 0 || v > K_AFO_MAX) {
      throw new Error(`"${p}" is not a stiffness between 0 and ${K_AFO_MAX} Nm/deg.`);
    }
    return v;
  });
  return [...new Set(values)].sort((a, b) => a - b);
}

/** The record's fields as a clinician reads them: label and unit. */
const RECORD_FIELDS = {
  stature_m: ['stature', 'm'], mass_kg: ['body mass', 'kg'], sex: ['sex', ''],
  afo_side: ['AFO side', ''], upper_leg_m: ['upper leg', 'm'], lower_leg_m: ['lower leg', 'm'],
  ankle_height_m: ['ankle height', 'm'], foot_length_m: ['foot length', 'm'],
  k_afo_nm_per_deg: ['AFO stiffness', 'Nm/deg'],
};

/** The API's "what differs" text ("stature_m 1.72 then, 1.7 now; afo_side left then, right
 * now", app.api.service) in the record's words and units ("stature 1.72 m then, 1.7 m now;
 * AFO side left then, right now"); a segment that was not given reads "estimated". Parts it
 * does not know (the model's build, a failed analysis) are kept as they are. */
export function differenceText(text) {
  if (!text) return '';
  return String(text).split('; ').map((part) => {
    const m = part.match(/^(\w+) (.+) then, (.+) now$/);
    const known = m && RECORD_FIELDS[m[1]];
    if (!known) return part;
    const [label, unit] = known;
    const value = (v) => (v === 'None' || v === 'null' ? 'estimated' : unit ? `${v} ${unit}` : v);
    return `${label} ${value(m[2])} then, ${value(m[3])} now`;
  }).join('; ');
}
