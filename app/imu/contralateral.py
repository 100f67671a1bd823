"""The other leg's heel strike as the AFO shank's IMU sees it (a departure from the seed).

The seed's inverse problem (Chapter 3) uses three events of the instrumented (AFO) leg only:
its toe-off t0, heel strike t1 and next toe-off t2. The other leg's heel strike inside the AFO
leg's stance (the end of the AFO leg's single stance, the start of its push-off double stance)
also leaves a mark on the AFO shank, because in double stance both legs are one closed chain
through the pelvis: it is an impact, and the AFO shank (the back leg of the chain) has its
pitch rate cut by a step (on the ``afogait synth`` sessions 60-150 deg/s within one or two
100 Hz samples) with a spike in the resultant acceleration (30-70 m/s^2 against ~10).

:func:`contralateral_events` estimates its time per AFO cycle from the gyroscope's pitch rate:
the centroid of the largest pitch-rate drop beyond the local trend inside the AFO stance, away
from the AFO leg's own heel strike and toe-off, or ``None`` when the drop is smaller than
:attr:`ContralateralRules.min_drop_deg_s`. The inverse mode (``app.analysis.session``) turns
it into an extra constraint on the model's last double stance (``docs/inverse.md``,
"Contralateral heel strike"). ``app.imu.events`` rule 6 calls it too, before the cycle's
toe-off is final, to bound that toe-off: a provisional search up to rule 2's toe-off on the
pitch filter's bias-corrected rate; :func:`session_contralateral_events` searches again up to
the final toe-off on the raw gyroscope. The inputs differ, so that result is not reused
(docs/imu.md, rule 6).

The other leg's toe-off (the end of the first double stance) has no impact; it only kinks the
AFO shank's pitch rate (a step of ~80 deg/s^2 in its slope). Two hinge-fit detectors were
tried and not kept (docs/inverse.md): off by -112 to -188 ms and by +156 to +313 ms (medians)
on noise-free synthetic sessions, where the rate's own curvature and smaller events of the other
leg's swing outscore the kink; so the other leg's swing time is not measured directly.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np


@dataclass(frozen=True)
class ContralateralRules:
    """Where the events are looked for, and how strong their signatures must be."""

    margin_after_heel_strike_s: float = 0.06
    """The AFO leg's own heel-strike impact is excluded for this long after t1."""
    margin_before_toe_off_s: float = 0.04
    """And the AFO leg's push-off for this long before its next toe-off."""
    min_drop_deg_s: float = 30.0
    """Smallest pitch-rate drop (over the drop's samples) accepted as the other leg's impact."""
    drop_fraction: float = 0.25
    """Samples whose drop beyond the trend exceeds this fraction of the largest make up the
    impact."""
    trend_samples: int = 11
    """Running-median window (samples) of the one-sample rate changes: the local trend an
    impact is measured against (a smooth descent is not an impact)."""


@dataclass(frozen=True)
class ContralateralEvents:
    """The other leg's heel strike inside one AFO stance (session seconds; None: not found)
    and the AFO shank's pitch then (deg, Eq. 3-7 sign; None when not found or no pitch trace
    was given), and, when asked for, the AFO shank's pitch at a fraction of the way from the
    AFO heel strike to that heel strike (``shank_pitch_mid_support_deg``)."""

    t_heel_strike_s: float | None
    quality: dict[str, float]
    shank_pitch_deg: float | None = None
    shank_pitch_mid_support_deg: float | None = None

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "t_heel_strike_s": self.t_heel_strike_s,
            "shank_pitch_deg": self.shank_pitch_deg,
            "quality": dict(self.quality),
        }
        if self.shank_pitch_mid_support_deg is not None:
            out["shank_pitch_mid_support_deg"] = self.shank_pitch_mid_support_deg
        return out


def impact_time(t: np.ndarray, rate: np.ndarray, a: float, b: float,
                rules: ContralateralRules) -> tuple[float | None, float]:
    """Centroid time of the largest pitch-rate drop in (a, b) beyond the local trend (each
    one-sample change minus the running median of the changes over
    :attr:`ContralateralRules.trend_samples`), and the drop's size (deg/s)."""
    idx = np.flatnonzero((t > a) & (t < b))
    if idx.size < 4:
        return None, 0.0
    lo, hi = int(idx[0]), int(idx[-1])
    d = np.diff(rate[lo : hi + 1])  # d[k] = rate[lo + k + 1] - rate[lo + k]
    half = rules.trend_samples // 2
    padded = np.pad(d, half, mode="edge")
    trend = np.median(np.lib.stride_tricks.sliding_window_view(padded, 2 * half + 1), axis=1)
    excess = d - trend
    k = int(np.argmin(excess))
    if excess[k] >= 0:
        return None, 0.0
    cut = rules.drop_fraction * excess[k]
    j0 = k
    while j0 > 0 and excess[j0 - 1] < cut:
        j0 -= 1
    j1 = k
    while j1 < d.size - 1 and excess[j1 + 1] < cut:
        j1 += 1
    w = -excess[j0 : j1 + 1]
    mid = 0.5 * (t[lo + j0 : lo + j1 + 1] + t[lo + j0 + 1 : lo + j1 + 2])
    drop = float(w.sum())
    if drop < rules.min_drop_deg_s:
        return None, drop
    return float(np.sum(w * mid) / drop), drop


def contralateral_events(
    t_s: Sequence[float] | np.ndarray,
    pitch_rate_deg_s: Sequence[float] | np.ndarray,
    heel_strike_s: float,
    next_toe_off_s: float,
    rules: ContralateralRules | None = None,
) -> ContralateralEvents:
    """The other leg's toe-off and heel strike between the AFO leg's heel strike and its next
    toe-off, from the AFO shank's pitch rate (gyroscope, deg/s, any constant bias is harmless)."""
    r = rules or ContralateralRules()
    t = np.asarray(t_s, dtype=float)
    rate = np.asarray(pitch_rate_deg_s, dtype=float)
    hs, drop = impact_time(t, rate, heel_strike_s + r.margin_after_heel_strike_s,
                       next_toe_off_s - r.margin_before_toe_off_s, r)
    return ContralateralEvents(t_heel_strike_s=hs, quality={"impact_drop_deg_s": drop})


def session_contralateral_events(
    session: Any,
    cycles: Sequence[Mapping[str, Any]],
    rules: ContralateralRules | None = None,
    *,
    pitch_deg: Sequence[float] | np.ndarray | None = None,
    mid_support_fraction: float | None = None,
) -> list[ContralateralEvents]:
    """:func:`contralateral_events` for every AFO cycle (``CycleConstraints.to_dict()`` rows)
    of an :class:`~app.imu.session.ImuSession` (gyroscope axis 1: the pitch rate).

    ``pitch_deg``: the session's shank-pitch estimate on ``session.t_s`` (the one the cycles'
    constraints were read from, ``app.imu.pipeline``); with it each found heel strike also gets
    the AFO shank's pitch at that instant (linear interpolation; the pitch is continuous across
    the impact, only its rate jumps); with ``mid_support_fraction`` f as well, the pitch at
    ``t_hs + f (t_contralateral_hs - t_hs)`` (the inverse mode's ninth constraint,
    ``app.model.inverse.MID_SUPPORT_FRACTION``).

    Searches each cycle's final window (``t_heel_strike_s`` .. ``t_next_toe_off_s``) on the raw
    gyroscope; rule 6's earlier search (``app.imu.events``) is provisional, see the module."""
    t = np.asarray(session.t_s, dtype=float)
    rate = np.asarray(session.gyr_deg_s, dtype=float)[:, 1]
    pitch = None if pitch_deg is None else np.asarray(pitch_deg, dtype=float)
    if pitch is not None and pitch.shape != t.shape:
        raise ValueError(f"pitch trace has {pitch.shape} samples, the session {t.shape}")
    out = []
    for c in cycles:
        hs, to = float(c["t_heel_strike_s"]), float(c["t_next_toe_off_s"])
        if not (math.isfinite(hs) and math.isfinite(to) and hs < to):
            out.append(ContralateralEvents(None, {}))
            continue
        ev = contralateral_events(t, rate, hs, to, rules)
        t_contra = ev.t_heel_strike_s
        if pitch is not None and t_contra is not None:
            ev = replace(ev, shank_pitch_deg=float(np.interp(t_contra, t, pitch)))
            if mid_support_fraction is not None:
                at = hs + mid_support_fraction * (t_contra - hs)
                ev = replace(ev, shank_pitch_mid_support_deg=float(np.interp(at, t, pitch)))
        out.append(ev)
    return out
