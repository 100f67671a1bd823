// Which what-if points the trade-off charts and the recommendation count as periodic.
import assert from 'node:assert/strict';
import test from 'node:test';

import { isPeriodic, periodicityNote } from '../../../frontend/js/charts/tradeoff.js';

test('a point is periodic only when its document says periodic: true', () => {
  assert.equal(isPeriodic({ status: 'complete', periodic: true, global_error: 0.5 }), true);
  assert.equal(isPeriodic({ periodic: true }), true); // no status: a complete point
  assert.equal(isPeriodic({ status: 'complete', periodic: false, global_error: 7.5 }), false);
  assert.equal(isPeriodic({ status: 'incomplete', periodic: true }), false);
});

test('a point without the flag is of unknown periodicity, not periodic', () => {
  assert.equal(isPeriodic({ status: 'complete', global_error: 0.5 }), false);
  assert.equal(isPeriodic({ status: 'complete', periodic: null, global_error: 0.5 }), false);
  assert.equal(isPeriodic({}), false);
});

test('a stiffness label says what is known of its gait', () => {
  assert.equal(periodicityNote({ status: 'complete', periodic: true, global_error: 0.5 }), '');
  assert.equal(periodicityNote({ status: 'complete', periodic: false, global_error: 7.46 }),
    'not periodic, E = 7.5');
  assert.equal(periodicityNote({ status: 'complete', periodic: false, search: { global_error: 12.3 } }),
    'not periodic, E = 12.3');
  assert.equal(periodicityNote({ status: 'incomplete', periodic: false }), 'no complete cycle');
  assert.equal(periodicityNote({ status: 'complete', global_error: 0.5 }), 'periodicity not reported');
  assert.equal(periodicityNote({ status: 'complete', periodic: null }), 'periodicity not reported');
});
