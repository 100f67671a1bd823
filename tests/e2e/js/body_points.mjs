// Reads {anthropometry, states: [{theta, hip}]} as JSON on stdin, prints the dashboard's
// bodyPoints of each state as JSON (used by test_geometry_matches_model.py).
import { bodyPoints } from '../../../frontend/js/gait/geometry.js';

let input = '';
process.stdin.on('data', (chunk) => { input += chunk; });
process.stdin.on('end', () => {
  const { anthropometry, states } = JSON.parse(input);
  process.stdout.write(JSON.stringify(states.map((s) => bodyPoints(anthropometry, s.theta, s.hip))));
});
