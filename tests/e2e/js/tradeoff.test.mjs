// Which what-if points the trade-off charts and the recommendation count as periodic.
import assert from 'node:assert/strict';
import test from 'node:test';

import { isPeriodic } from '../../../frontend/js/charts/tradeoff.js';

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
