"""An in-memory stand-in of the afogait REST API (routes and shapes of app/api), served to the
browser through Playwright's request interception, for UI tests that need no service."""

from __future__ import annotations

import itertools
import json
import re
import uuid
from datetime import UTC, datetime, timedelta
from urllib.parse import parse_qs, urlsplit

from app.analysis.whatif import by_objective, recommend
from app.api.service import ANALYSED_FOR_ANOTHER_BODY
from tests.e2e import fixtures

_ids = itertools.count(1)


def _id() -> str:
    return str(uuid.UUID(int=next(_ids)))


def _now(offset_days: float = 0.0) -> str:
    return (datetime(2026, 12, 1, 9, 30, tzinfo=UTC) + timedelta(days=offset_days)).isoformat()


class MockApi:
    """State: patients, AFOs, devices, sessions with an analysis that advances on every poll."""

    def __init__(self) -> None:
        self.patients: dict[str, dict] = {}
        self.afos: dict[str, dict] = {}
        self.devices: dict[str, dict] = {}
        self.sessions: dict[str, dict] = {}
        self.analyses: dict[str, dict] = {}
        self.whatifs: dict[str, dict] = {}
        self.calls: list[str] = []
        self.simulated: dict | None = None
        self.simulations: dict[str, dict] = {}
        self.simulation_polls = 0
        self.whatif_request: dict | None = None
        # a test's change to the what-if document the next sweep answers (periodic, basis)
        self.whatif_edit = None
        self.patched: dict | None = None
        # the error the next analysis polled to its end fails with, instead of succeeding
        self.fail_next_analysis: str | None = None

    # ---- seeding -------------------------------------------------------------------------
    def add_patient(self, name: str, mrn: str, afo_side: str = "left") -> dict:
        p = {"id": _id(), "mrn": mrn, "display_name": name, "stature_m": 1.78, "mass_kg": 68.4,
             "sex": "male", "afo_side": afo_side, "upper_leg_m": None, "lower_leg_m": None,
             "ankle_height_m": None, "foot_length_m": None, "created_at": _now(),
             "updated_at": _now()}
        self.patients[p["id"]] = p
        return p

    def add_afo(self, patient_id: str, label: str, k: float) -> dict:
        a = {"id": _id(), "patient_id": patient_id, "label": label, "stiffness_nm_per_deg": k,
             "source": None, "created_at": _now()}
        self.afos[a["id"]] = a
        return a

    def add_device(self, patient_id: str, afo_id: str, serial: str) -> dict:
        d = {"id": _id(), "patient_id": patient_id, "afo_id": afo_id, "serial": serial,
             "created_at": _now(), "revoked_at": None, "last_seen_at": None}
        self.devices[d["id"]] = d
        return d

    def add_session(self, device: dict, day: float, *, done: bool = True, si: float = 5.0) -> dict:
        s = {"id": _id(), "patient_id": device["patient_id"], "device_id": device["id"],
             "afo_id": device["afo_id"], "sha256": uuid.uuid4().hex * 2, "size_bytes": 1000,
             "content_type": "text/csv", "source_name": f"walk-{int(day)}.csv", "meta": {},
             "recorded_at": _now(day), "uploaded_at": _now(day)}
        cycles = fixtures.cycles()
        summary = fixtures.summary(cycles)
        summary["gait"]["si_step_length_pct"]["mean"] = si
        a = {"id": _id(), "kind": "session", "patient_id": s["patient_id"], "session_id": s["id"],
             "status": "succeeded" if done else "queued", "progress": 100.0 if done else 0.0,
             "stage": None, "error": None, "model_version": "mock", "parameters": {},
             "n_tasks": len(cycles), "attempts": 1, "created_at": s["uploaded_at"],
             "started_at": None, "finished_at": None, "timings": {}}
        s["_analysis"] = a["id"]  # the latest analysis
        s["_done"] = a["id"] if done else None  # the newest succeeded one (what reads use)
        s["_results"] = {"cycles": cycles, "summary": summary}
        self.sessions[s["id"]] = s
        self.analyses[a["id"]] = a
        return s

    # ---- routing -------------------------------------------------------------------------
    def handle(self, route) -> None:
        request = route.request
        parts = urlsplit(request.url)
        path = parts.path.removeprefix("/api/v1/")
        query = {k: v[0] for k, v in parse_qs(parts.query).items()}
        self.calls.append(f"{request.method} {path}")
        try:
            status, body = self.dispatch(request.method, path, query, request)
        except KeyError:
            status, body = 404, {"title": "Not found", "detail": "not found"}
        route.fulfill(status=status, content_type="application/json", body=json.dumps(body))

    def dispatch(self, method: str, path: str, query: dict, request) -> tuple[int, object]:
        if (method, path) == ("POST", "auth/token"):
            form = parse_qs(request.post_data or "")
            if form.get("password", [""])[0] != "secret":
                return 400, {"detail": "invalid_grant"}
            return 200, {"access_token": "mock-token", "token_type": "bearer", "expires_in": 3600,
                         "scope": "read write"}
        if request.headers.get("authorization") != "Bearer mock-token":
            return 401, {"detail": "not authenticated"}
        body = json.loads(request.post_data) if request.post_data and "json" in (
            request.headers.get("content-type") or "") else None
        for pattern, handler in self.routes():
            m = re.fullmatch(pattern, f"{method} {path}")
            if m:
                return handler(*m.groups(), query=query, body=body)
        return 404, {"detail": f"no mock for {method} {path}"}

    def routes(self):
        return [
            (r"GET me", lambda **_: (200, {
                "kind": "user", "id": _id(), "email": "c@x", "role": "clinician",
                "organisation": {"id": _id(), "name": "Clinic"}})),
            (r"GET patients", self.list_patients),
            (r"POST patients", self.create_patient),
            (r"GET patients/([\w-]+)", lambda pid, **_: (200, self.patients[pid])),
            (r"PATCH patients/([\w-]+)", self.update_patient),
            (r"GET patients/([\w-]+)/afos", lambda pid, **_: (200, self._of(self.afos, pid))),
            (r"POST patients/([\w-]+)/afos", lambda pid, body, **_: (201, self.add_afo(
                pid, body["label"], body["stiffness_nm_per_deg"]))),
            (r"GET patients/([\w-]+)/devices", lambda pid, **_: (200, self._of(self.devices, pid))),
            (r"POST patients/([\w-]+)/devices", self.create_device),
            (r"POST devices/([\w-]+)/revoke", self.revoke),
            (r"POST devices/([\w-]+)/sessions", self.upload),
            (r"GET patients/([\w-]+)/sessions", self.list_sessions),
            (r"GET patients/([\w-]+)/trends", self.trends),
            (r"GET analyses/([\w-]+)", self.poll),
            (r"GET sessions/([\w-]+)", self.session_detail),
            (r"POST sessions/([\w-]+)/analyses", self.reanalyse),
            (r"GET sessions/([\w-]+)/results", self.results),
            (r"GET sessions/([\w-]+)/cycles/(\d+)/trajectory", lambda sid, i, **_: (200, {
                "session_id": sid, "index": int(i), "trajectory": fixtures.trajectory(),
                "anthropometry": fixtures.ANTHROPOMETRY,
                **fixtures.trajectory_sides(self.patients[self.sessions[sid]["patient_id"]])})),
            (r"POST patients/([\w-]+)/whatif", self.start_whatif),
            (r"GET whatif/([\w-]+)", lambda aid, **_: (200, self.whatifs[aid])),
            (r"POST simulate", self.simulate),
            (r"GET simulations/([\w-]+)", self.poll_simulation),
        ]

    @staticmethod
    def _of(table: dict, patient_id: str) -> list[dict]:
        return [row for row in table.values() if row["patient_id"] == patient_id]

    @staticmethod
    def _public(doc: dict) -> dict:
        return {k: v for k, v in doc.items() if not k.startswith("_")}

    def list_patients(self, query, **_):
        q = query.get("q", "").lower()
        rows = sorted((p for p in self.patients.values()
                       if q in p["display_name"].lower() or q in p["mrn"].lower()),
                      key=lambda p: p["display_name"])
        limit, offset = int(query.get("limit", 50)), int(query.get("offset", 0))
        items = [{**p, "latest_session": self._latest(p["id"])}
                 for p in rows[offset:offset + limit]]
        return 200, {"items": items, "total": len(rows), "limit": limit, "offset": offset}

    def _latest(self, pid):
        """The service's latest_session: newest session, analysis status, headline means."""
        mine = [s for s in self.sessions.values() if s["patient_id"] == pid]
        if not mine:
            return None
        s = max(mine, key=lambda s: s["uploaded_at"])
        a = self.analyses[s["_analysis"]]
        g = s["_results"]["summary"]["gait"] if s["_done"] else {}
        return {"id": s["id"], "uploaded_at": s["uploaded_at"], "recorded_at": s["recorded_at"],
                "analysis_id": a["id"], "analysis_status": a["status"], "progress": a["progress"],
                **{k: (g.get(k) or {}).get("mean") for k in
                   ("si_step_length_pct", "si_swing_time_pct", "walking_speed_m_s")}}

    def create_patient(self, body, **_):
        p = self.add_patient(body["display_name"], body["mrn"], body["afo_side"])
        p.update(stature_m=body["stature_m"], mass_kg=body["mass_kg"], sex=body["sex"])
        return 201, p

    def create_device(self, pid, body, **_):
        d = self.add_device(pid, body["afo_id"], body["serial"])
        return 201, {**d, "token": "dev-" + uuid.uuid4().hex}

    def revoke(self, did, **_):
        self.devices[did]["revoked_at"] = _now(30)
        return 200, self.devices[did]

    def upload(self, did, **_):
        s = self.add_session(self.devices[did], 20, done=False)
        return 202, {"session_id": s["id"], "analysis_id": s["_analysis"], "status": "queued",
                     "duplicate": False}

    def list_sessions(self, pid, query, **_):
        rows = sorted(({**self._public(s), "latest_analysis": self.analyses[s["_analysis"]],
                        "analysed_for_another_body": s.get("_analysed_for_another_body")}
                       for s in self.sessions.values() if s["patient_id"] == pid),
                      key=lambda s: s["uploaded_at"], reverse=True)
        limit = int(query.get("limit", 50))
        return 200, {"items": rows[:limit], "total": len(rows), "limit": limit, "offset": 0}

    def trends(self, pid, **_):
        points = []
        for s in sorted(self.sessions.values(), key=lambda s: s["recorded_at"] or s["uploaded_at"]):
            if s["patient_id"] != pid or not s["_done"]:  # as the API: the newest succeeded
                continue
            a = self.analyses[s["_done"]]
            summary = s["_results"]["summary"]
            g = summary["gait"]
            points.append({"session_id": s["id"], "analysis_id": a["id"],
                           "date": s["recorded_at"] or s["uploaded_at"],
                           "recorded_at": s["recorded_at"],
                           "n_cycles": summary["n_cycles"], "n_feasible": summary["n_feasible"],
                           **{k: (g.get(k) or {}).get("mean") for k in fixtures.GAIT_KEYS},
                           **{f"{k}_sd": (g.get(k) or {}).get("sd") for k in fixtures.GAIT_KEYS}})
        return 200, {"patient_id": pid, "sessions": points}

    def poll(self, aid, **_):
        a = self.analyses[aid]
        if a["status"] in ("queued", "running"):
            a["progress"] = min(100.0, a["progress"] + 35.0)
            a["status"] = "succeeded" if a["progress"] >= 100 else "running"
            a["stage"] = None if a["status"] == "succeeded" else "cycles"
            if a["status"] == "succeeded" and self.fail_next_analysis:
                a["status"], a["error"] = "failed", self.fail_next_analysis
                self.fail_next_analysis = None
            s = self.sessions.get(a.get("session_id") or "")
            if s is not None and a["status"] == "succeeded":
                # as the API: reads move to it, and it is of the record as it is now
                s["_done"] = a["id"]
                s.pop("_analysed_for_another_body", None)
        return 200, a

    def results(self, sid, **_):
        s = self.sessions[sid]
        if not s["_done"]:  # as the API: 409 before any analysis succeeded
            a = self.analyses[s["_analysis"]]
            return 409, {"title": "Conflict", "status": 409,
                         "detail": f"the analysis is {a['status']}"}
        return 200, s["_results"]

    def session_detail(self, sid, **_):
        s = self.sessions[sid]
        a = self.analyses[s["_analysis"]]
        return 200, {**self._public(s), "latest_analysis": a,
                     "summary": s["_results"]["summary"] if s["_done"] else None,
                     "analysed_for_another_body": s.get("_analysed_for_another_body"),
                     "reanalysis_reason": (None if a["status"] in ("queued", "running")
                                           else self._reanalysis_reason(s))}

    FILE_FAILURES = ("the session cannot be analysed", "no complete gait cycle")

    def _reanalysis_reason(self, s: dict) -> str | None:
        """As the API (app.api.service._reanalysis_reason): what a new analysis would change;
        a failure on the file is not retried for the same record."""
        latest = self.analyses[s["_analysis"]]
        if s.get("_analysed_for_another_body"):
            return s["_analysed_for_another_body"]
        if latest["status"] == "failed" and not (latest["error"] or "").startswith(
                self.FILE_FAILURES):
            return "its latest analysis failed"
        return None

    BODY_KEYS = ("stature_m", "mass_kg", "sex", "afo_side", "upper_leg_m", "lower_leg_m",
                 "ankle_height_m", "foot_length_m")

    def update_patient(self, pid, body, **_):
        """As the API: the fields sent are stored; the patient's sessions were analysed for the
        body as it was (the API compares each analysis's parameters with the record)."""
        self.patched = body
        p = self.patients[pid]
        differs = "; ".join(f"{k} {p[k]} then, {body[k]} now" for k in self.BODY_KEYS
                            if k in body and body[k] != p[k])
        p.update(body)
        if differs:
            for s in self.sessions.values():
                if s["patient_id"] == pid:
                    s["_analysed_for_another_body"] = "; ".join(
                        x for x in (s.get("_analysed_for_another_body"), differs) if x)
        return 200, p

    def reanalyse(self, sid, **_):
        """As the API: 409 while an analysis runs or when the latest is of the record as it
        is; else a new queued analysis (polled to success like an upload's), with the reason."""
        s = self.sessions[sid]
        latest = self.analyses[s["_analysis"]]
        if latest["status"] in ("queued", "running"):
            return 409, {"title": "Conflict", "status": 409,
                         "detail": f"the session's analysis is {latest['status']}"}
        reason = self._reanalysis_reason(s)
        if reason is None and latest["status"] == "failed":
            return 409, {"title": "Conflict", "status": 409,
                         "detail": f"analysis {latest['id']} failed on the session's file; a "
                                   "new one would fail the same way"}
        if reason is None:
            return 409, {"title": "Conflict", "status": 409,
                         "detail": f"analysis {latest['id']} already analysed the session for "
                                   "the patient's record as it is now, with this model"}
        a = {**latest, "id": _id(), "status": "queued", "progress": 0.0, "error": None}
        self.analyses[a["id"]] = a
        s["_analysis"] = a["id"]  # _analysed_for_another_body stays until it succeeds
        return 202, {"analysis_id": a["id"], "status": "queued", "session_id": sid,
                     "reason": reason}

    def simulate(self, body, **_):
        """A job (202), as the service answers without an initial state."""
        self.simulated = body
        if body.get("k_afo_nm_per_deg", 0) > 20:  # the service's schema bound (the model's)
            return 422, {"title": "Unprocessable", "detail": [{
                "loc": ["body", "k_afo_nm_per_deg"],
                "msg": "Input should be less than or equal to 20"}]}
        job = {"id": _id(), "status": "queued", "progress": 0.0, "stage": None, "error": None,
               "model_version": "mock", "parameters": body, "created_at": _now(),
               "started_at": None, "finished_at": None, "timings": {}, "result": None}
        self.simulations[job["id"]] = job
        return 202, job

    def poll_simulation(self, jid, **_):
        self.simulation_polls += 1
        job = self.simulations[jid]
        if job["status"] != "succeeded":
            job["progress"] = min(100.0, job["progress"] + 50.0)
            job["status"] = "succeeded" if job["progress"] >= 100 else "running"
        if job["status"] == "succeeded":
            body = job["parameters"]
            job["result"] = {
                **fixtures.whatif([body.get("k_afo_nm_per_deg", 0.0)])["results"][0],
                "global_error": 0.8, "start_side": body.get("start_side", "right")}
        return 200, job

    def start_whatif(self, pid, body, **_):
        # as the API (app/api/service.py): a chosen session without fitted parameters is
        # refused unless the model's defaults are asked for explicitly
        chosen = self.sessions.get(body.get("session_id") or "")
        if (chosen is not None and chosen["_results"]["summary"]["n_feasible"] == 0
                and body.get("lumped_parameters_basis") != "population_defaults"):
            return 422, {"title": "Unprocessable Content", "status": 422,
                         "detail": f"session {chosen['id']} has an analysis with no feasible "
                                   "cycles; it has no fitted lumped parameters",
                         "errors": [{"message": "no fitted parameters", "field": "session_id"}]}
        if (chosen is not None and chosen.get("_analysed_for_another_body")
                and body.get("lumped_parameters_basis") != "population_defaults"):
            # as the API: the session was analysed before a PATCH of the patient's body or side
            detail = (f"session {chosen['id']} was analysed for another body or AFO side than "
                      "the patient's record now gives (stature_m 1.78 then, 1.6 now): its "
                      "fitted lumped parameters are not this patient's")
            return 422, {"title": "Unprocessable Content", "status": 422, "detail": detail,
                         "errors": [{"message": ANALYSED_FOR_ANOTHER_BODY,
                                     "field": "session_id"}]}
        aid = _id()
        self.analyses[aid] = {
            "id": aid,
            "kind": "whatif",
            "patient_id": pid,
            "session_id": None,
            "status": "queued",
            "progress": 0.0,
            "stage": None,
            "error": None,
        }
        self.whatif_request = body
        doc = fixtures.whatif(body["stiffnesses_nm_per_deg"], body["objective"])
        if self.whatif_edit:
            self.whatif_edit(doc)
        # the recommendation by the service's own rule, on the (edited) points
        others = doc.get("alternative_gaits", [])
        doc["recommendation"] = recommend(doc["results"], body["objective"], alternatives=others)
        doc["by_objective"] = by_objective(doc["results"], None, others)
        self.whatifs[aid] = doc
        return 202, {"analysis_id": aid, "status": "queued"}


def example_clinic(afo_stiffness_nm_per_deg: float) -> tuple[MockApi, dict, list[dict]]:
    """The browser tests' clinic: Ana (left AFO of the given stiffness, one device, three
    analysed sessions 5 days apart with step-length SIs 12, 9 and 6.5 %) and Bo (right)."""
    api = MockApi()
    ana = api.add_patient("Ana Example", "MRN-001")
    api.add_patient("Bo Other", "MRN-002", "right")
    afo = api.add_afo(ana["id"], "Carbon AFO", afo_stiffness_nm_per_deg)
    device = api.add_device(ana["id"], afo["id"], "IMU-0001")
    sessions = [api.add_session(device, day, si=si) for day, si in ((0, 12.0), (5, 9.0), (10, 6.5))]
    return api, ana, sessions
