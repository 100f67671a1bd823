// Reads a forward result ({anthropometry, trajectory, start_side, diagnostics}) as JSON on
// stdin, prints the dashboard's swingPenetration and clearanceNote of it as JSON (used by
// test_model_limitations.py to check the drawn depth against the model's own diagnostic).
import { clearanceNote, swingPenetration } from '../../../frontend/js/gait/limitations.js';

let input = '';
process.stdin.on('data', (chunk) => { input += chunk; });
process.stdin.on('end', () => {
  const doc = JSON.parse(input);
  const estimate = swingPenetration(doc.anthropometry, doc.trajectory, doc.start_side);
  process.stdout.write(JSON.stringify({ estimate, note: clearanceNote(estimate, doc.diagnostics) }));
});
