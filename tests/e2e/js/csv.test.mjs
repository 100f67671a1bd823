// CSV export and input parsing of the dashboard (node --test).
import assert from 'node:assert/strict';
import { test } from 'node:test';

import { csvCell, cyclesCsv, sessionCsv, summaryCsv, worstResidualRatio } from '../../../frontend/js/csv.js';
import { meanSd, nText, num, parseStiffnesses, stiffnessText } from '../../../frontend/js/format.js';

test('cells are quoted per RFC 4180', () => {
  assert.equal(csvCell('a,b'), '"a,b"');
  assert.equal(csvCell('say "hi"'), '"say ""hi"""');
  assert.equal(csvCell(null), '');
  assert.equal(csvCell(Number.NaN), '');
  assert.equal(csvCell(1.5), '1.5');
});

const cycles = [
  { index: 0, feasible: true, gait: { step_length_left_m: 0.6, si_step_length_pct: 3 },
    constraint_residuals: { swing_time_s: 0.001, pitch_hs_deg: -0.5 }, tolerances: { swing_time_s: 0.01, pitch_hs_deg: 1 } },
  { index: 1, feasible: false, gait: null, constraint_residuals: { swing_time_s: 0.05, pitch_hs_deg: null },
    tolerances: { swing_time_s: 0.01, pitch_hs_deg: 1 } },
];

test('one row per cycle with gait outputs and residuals', () => {
  const lines = cyclesCsv(cycles).trim().split('\r\n');
  assert.equal(lines[0], 'cycle_index,feasible,step_length_left_m,si_step_length_pct,residual_swing_time_s,residual_pitch_hs_deg');
  assert.equal(lines[1], '0,true,0.6,3,0.001,-0.5');
  assert.equal(lines[2], '1,false,,,0.05,');
});

test('worst residual over tolerance', () => {
  assert.equal(worstResidualRatio(cycles[0]), 0.5);
  assert.ok(Math.abs(worstResidualRatio(cycles[1]) - 5) < 1e-12);
  assert.equal(worstResidualRatio({}), null);
});

test('summary rows and the combined file', () => {
  const summary = { n_cycles: 2, n_feasible: 1, gait: { step_length_left_m: { mean: 0.6, sd: null, n: 1 } },
    si_of_means: { si_step_length_pct: 3 } };
  const lines = summaryCsv(summary).trim().split('\r\n');
  assert.deepEqual(lines, ['metric,mean,sd,n,basis', 'step_length_left_m,0.6,,1,', 'n_cycles,2,,,',
    'n_feasible,1,,,', 'si_step_length_pct_of_means,3,,,']);
  const all = sessionCsv({ cycles, summary });
  assert.ok(all.startsWith('# cycles\r\ncycle_index'));
  assert.ok(all.includes('\r\n# summary\r\nmetric,mean,sd,n,basis'));
});

test('each summary row says whether the IMU measured it or the model estimated it', () => {
  const summary = { n_cycles: 3, n_feasible: 3,
    gait: { swing_time_left_s: { mean: 0.45, sd: 0.01, n: 3 }, swing_time_right_s: { mean: 0.36, sd: 0.02, n: 3 } },
    si_of_means: { si_swing_time_pct: 22.2 },
    basis: { swing_time_left_s: 'measured', swing_time_right_s: 'model', si_swing_time_pct: 'model' } };
  const lines = summaryCsv(summary).trim().split('\r\n');
  assert.equal(lines[1], 'swing_time_left_s,0.45,0.01,3,measured');
  assert.equal(lines[2], 'swing_time_right_s,0.36,0.02,3,model');
  assert.equal(lines.at(-1), 'si_swing_time_pct_of_means,22.2,,,model');
});

test('formatting and stiffness parsing', () => {
  assert.equal(num(1.234, 1), '1.2');
  assert.equal(num(null), '–');
  // stiffnesses as the sweep names them: 2.05 is not "2.0" beside a reason saying 2.05
  assert.deepEqual([2.05, 3.075, 5.125, 6, 0, 3.4, 8.2, 2.0625].map(stiffnessText),
    ['2.05', '3.075', '5.125', '6.0', '0.0', '3.4', '8.2', '2.0625']);
  assert.equal(stiffnessText(null), '–');
  assert.equal(meanSd({ mean: 1, sd: 0.25 }, 2), '1.00 ± 0.25');
  assert.deepEqual(parseStiffnesses('3, 0 ,1.5;3'), [0, 1.5, 3]);
  assert.throws(() => parseStiffnesses('1, -2'), /"-2"/);
  assert.throws(() => parseStiffnesses('abc'), /"abc"/);
  assert.throws(() => parseStiffnesses('  '), /at least one/);
});

test('nested gait outputs become their own columns, never "[object Object]"', () => {
  const nested = [{ index: 0, feasible: true, constraint_residuals: {},
    gait: { si_step_length_pct: 3, rom_deg: [40, 60, 30, 41, 61, 31],
      peak_theta_deg: { max: [20, 62, 12, 21, 63, 13], min: [-20, 0, -12, -21, 1, -13] }, pair: [1, 2] } }];
  const [header, row] = cyclesCsv(nested).trim().split('\r\n');
  const cols = header.split(',');
  assert.ok(cols.includes('rom_deg_hip_left') && cols.includes('rom_deg_ankle_right'), header);
  assert.ok(cols.includes('peak_theta_deg_max_hip_left'), header);
  assert.ok(cols.includes('peak_theta_deg_min_ankle_right'), header);
  assert.ok(cols.includes('pair_0') && cols.includes('pair_1'), header);
  assert.ok(!cols.includes('peak_theta_deg'), header);
  const cells = row.split(',');
  assert.equal(cells.length, cols.length);
  assert.equal(cells[cols.indexOf('peak_theta_deg_min_knee_right')], '1');
  assert.ok(!row.includes('[object Object]') && !row.includes('"'), row);
  assert.equal(csvCell({ a: 1 }), '"{""a"":1}"');
});

test('a mean over one cycle has no "± –"; n is flagged below three', () => {
  assert.equal(meanSd({ mean: 0.7, sd: null, n: 1 }, 1), '0.7');
  assert.equal(nText(1), 'n = 1, no SD');
  assert.equal(nText(2), 'n = 2, few cycles');
  assert.equal(nText(7), 'n = 7');
  assert.throws(() => parseStiffnesses('25'), /between 0 and 20/);
  assert.deepEqual(parseStiffnesses('20, 0'), [0, 20]);
});

test('what differs is told in the record\'s words and units', async () => {
  const { differenceText } = await import('../../../frontend/js/format.js');
  assert.equal(differenceText('stature_m 1.72 then, 1.7 now; afo_side left then, right now'),
    'stature 1.72 m then, 1.7 m now; AFO side left then, right now');
  assert.equal(differenceText('upper_leg_m None then, 0.45 now'), 'upper leg estimated then, 0.45 m now');
  assert.equal(differenceText('mass_kg 68.0 then, 72.5 now; model ppclmp-1 then, ppclmp-2 now'),
    'body mass 68.0 kg then, 72.5 kg now; model ppclmp-1 then, ppclmp-2 now');
  assert.equal(differenceText('its latest analysis failed'), 'its latest analysis failed');
  assert.equal(differenceText(null), '');
});
