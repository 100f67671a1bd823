// The dashboard's only data source: the afogait REST API (same origin, /api/v1).
// Every route the dashboard uses is named here, so a change of route is a one-line edit.

const BASE = '/api/v1';
const TOKEN_KEY = 'afogait.token';

export class ApiError extends Error {
  constructor(status, body) {
    super(problemMessage(status, body));
    this.status = status;
    this.body = body;
  }
}

/** Human-readable message from a JSON problem body (FastAPI `detail` or RFC 7807). */
function problemMessage(status, body) {
  if (body && typeof body === 'object') {
    if (typeof body.detail === 'string') return body.detail;
    if (Array.isArray(body.detail)) {
      return body.detail.map((d) => `${(d.loc || []).slice(1).join('.')}: ${d.msg}`).join('; ');
    }
    if (body.title || body.message) return [body.title, body.message].filter(Boolean).join(': ');
  }
  return `HTTP ${status}`;
}

export const auth = {
  get token() { return sessionStorage.getItem(TOKEN_KEY); },
  set token(value) {
    if (value) sessionStorage.setItem(TOKEN_KEY, value);
    else sessionStorage.removeItem(TOKEN_KEY);
  },
};

/** Called with no argument when the API answers 401 (set by the router). */
export const hooks = { onUnauthorised: null };

async function request(method, path, { json, form, body, headers = {}, signal } = {}) {
  const init = { method, headers: { Accept: 'application/json', ...headers }, signal };
  if (auth.token) init.headers.Authorization = `Bearer ${auth.token}`;
  if (json !== undefined) {
    init.headers['Content-Type'] = 'application/json';
    init.body = JSON.stringify(json);
  } else if (form) {
    init.body = new URLSearchParams(form);
  } else if (body !== undefined) {
    init.body = body;
  }
  const response = await fetch(path.startsWith('/') ? path : `${BASE}/${path}`, init);
  const type = response.headers.get('content-type') || '';
  const data = type.includes('json') ? await response.json().catch(() => null) : await response.text();
  if (!response.ok) {
    if (response.status === 401 && hooks.onUnauthorised) hooks.onUnauthorised();
    throw new ApiError(response.status, data);
  }
  return data;
}

const get = (path, opts) => request('GET', path, opts);
const post = (path, opts) => request('POST', path, opts);
const patch = (path, opts) => request('PATCH', path, opts);

export const api = {
  async login(username, password) {
    const data = await post('auth/token', { form: { grant_type: 'password', username, password } });
    auth.token = data.access_token;
    return data;
  },
  logout() { auth.token = null; },
  me: () => get('me'),

  patients: ({ search = '', limit = 50, offset = 0 } = {}) => {
    const q = new URLSearchParams({ limit, offset });
    if (search) q.set('q', search);
    return get(`patients?${q}`);
  },
  patient: (id) => get(`patients/${id}`),
  createPatient: (body) => post('patients', { json: body }),
  updatePatient: (id, body) => patch(`patients/${id}`, { json: body }),

  afos: (patientId) => get(`patients/${patientId}/afos`),
  createAfo: (patientId, body) => post(`patients/${patientId}/afos`, { json: body }),
  devices: (patientId) => get(`patients/${patientId}/devices`),
  createDevice: (patientId, body) => post(`patients/${patientId}/devices`, { json: body }),
  revokeDevice: (deviceId) => post(`devices/${deviceId}/revoke`, {}),

  /** Newest first ({items, total, limit, offset}). */
  sessions: (patientId, limit = 200) => get(`patients/${patientId}/sessions?limit=${limit}`),
  /** {patient_id, sessions: [trend point per analysed session, oldest first]}. */
  trends: (patientId) => get(`patients/${patientId}/trends`),
  /** Upload a session file on behalf of one of the patient's devices, as the clinician. */
  uploadSession: (deviceId, file) => {
    const body = new FormData();
    body.append('file', file, file.name);
    return post(`devices/${deviceId}/sessions`, { body });
  },

  session: (id) => get(`sessions/${id}`),
  /** Analyse a stored session again for the patient's record as it is now: 202
   * {analysis_id, status, session_id, reason}. */
  reanalyse: (id) => post(`sessions/${id}/analyses`, {}),
  results: (id) => get(`sessions/${id}/results`),
  trajectory: (id, index) => get(`sessions/${id}/cycles/${index}/trajectory`),
  analysis: (id) => get(`analyses/${id}`),

  startWhatif: (patientId, body) => post(`patients/${patientId}/whatif`, { json: body }),
  whatif: (analysisId) => get(`whatif/${analysisId}`),
  /** Without `initial_state`: 202 with a job ({id, status, progress, ...}) to poll; with it,
   * the simulate document at once. */
  simulate: (body) => post('simulate', { json: body }),
  /** A simulation job; `result` is the simulate document once `status` is 'succeeded'. */
  simulation: (id) => get(`simulations/${id}`),
};

/** Items of a list answer, paginated ({items}) or plain. */
export function itemsOf(data) {
  if (Array.isArray(data)) return data;
  return data?.items ?? [];
}

/**
 * Poll a job (`fetchJob(id)` -> {status, progress, error}) until it succeeds or fails;
 * `onProgress(job)` after each poll. Resolves with the final job; rejects on failure or abort.
 */
export async function waitForJob(fetchJob, id, onProgress,
  { intervalMs = 700, signal, failed = 'the job failed' } = {}) {
  for (;;) {
    if (signal?.aborted) throw new DOMException('aborted', 'AbortError');
    const job = await fetchJob(id);
    if (signal?.aborted) throw new DOMException('aborted', 'AbortError');
    onProgress?.(job);
    if (job.status === 'succeeded') return job;
    if (job.status === 'failed') {
      throw new Error(job.error || failed);
    }
    await sleep(intervalMs, signal);
  }
}

/** Resolve after `ms`; reject with an AbortError as soon as `signal` aborts. */
function sleep(ms, signal) {
  return new Promise((resolve, reject) => {
    if (signal?.aborted) {
      reject(new DOMException('aborted', 'AbortError'));
      return;
    }
    const timer = setTimeout(() => {
      signal?.removeEventListener('abort', onAbort);
      resolve();
    }, ms);
    function onAbort() {
      clearTimeout(timer);
      reject(new DOMException('aborted', 'AbortError'));
    }
    signal?.addEventListener('abort', onAbort, { once: true });
  });
}

/** Poll an analysis (session or what-if) until it succeeds or fails. */
export function waitForAnalysis(id, onProgress, options = {}) {
  return waitForJob(api.analysis, id, onProgress, { failed: 'analysis failed', ...options });
}

/** Run a simulation: the job is polled until done; resolves with the simulate document. */
export async function runSimulation(body, onProgress, options) {
  const answer = await api.simulate(body);
  if (answer?.id === undefined || answer?.status === undefined) return answer; // synchronous
  const job = await waitForJob(api.simulation, answer.id, onProgress,
    { failed: 'the simulation failed', ...options });
  return job.result;
}
