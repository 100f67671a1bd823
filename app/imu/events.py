"""Toe-off and heel strike of the instrumented (AFO) leg from the shank pitch rate.

Rule (shank-gyroscope family: Aminian et al. 2002, Salarian et al. 2004, Greene et al. 2010;
the choice is argued in docs/imu.md). With ``s = -dtheta/dt`` the forward-swing rate of the
shank (seed Eq. 3-7 sign, so ``s > 0`` while the shank swings forward):

1. mid-swing = peaks of ``s`` low-passed at 5 Hz, at least 0.5 s apart, above an adaptive
   threshold ``max(min_midswing, 0.4 x median candidate peak)`` (Greene's adaptive idea);
2. toe-off = the last minimum of ``s`` (15 Hz low-pass) with a prominence of at least
   ``min_prominence`` in the 0.7 s before mid-swing (the deepest point when there is none);
3. heel strike = the first minimum of ``s`` after mid-swing with a prominence of at least
   ``min_prominence`` and ``s <= hs_max_forward_rate`` (0: the shank no longer swings
   forward, as at initial contact, where the seed's Table 3-5 rates are positive, i.e.
   ``s < 0``); a shallow dip while the shank still swings forward (a terminal-swing knee
   extension stop) is skipped; when ``s`` falls below that level without a prominent
   minimum (it keeps falling into stance), its deepest point within ``hs_fallback_window_s``
   of the crossing; otherwise the first prominent minimum;

each moved to the nearest minimum of a 30 Hz low-pass (filtering shifts an asymmetric
minimum towards its flatter side) and refined to sub-sample time by a parabola;

5. when the resultant acceleration has a sharp impact peak (prominence >= 15 m/s^2, half-
   height width <= 40 ms) between mid-swing and 50 ms after the gyroscope's heel strike, the
   largest such peak is the heel strike: the seed's resultant-acceleration rule (its
   reference [114]), searched only where the gyroscope says the swing ends (from the sample
   where ``s`` reaches ``hs_max_forward_rate``, less one impact width: a terminal-swing
   knee-stop knock before it is not the heel strike).
6. toe-off timing by the end of the push-off: when the resultant acceleration (30 Hz) falls
   step-like (at least 150 m/s^3, above half that rate for at most 30 ms) within 0.15 s of the
   gyroscope's toe-off, before the shank starts its forward swing (``s <= 0``) and at least
   80 ms after the other leg's heel strike (the pitch-rate step of
   :mod:`app.imu.contralateral`, which starts the double stance this toe-off ends; within
   0.1 s of it when no such heel strike is found), the most
   prominent such fall is the toe-off: the instant the ground stops pushing the leg (the
   seed's resultant-acceleration signal, its reference [114], read at the end of the push-off
   peak rather than at the peak). Without such a fall (smooth or marker-derived data) rule 2
   stands. Docs/imu.md gives the measurements that led to it.

The seed instead uses resultant-acceleration peaks (its reference [114]); those peaks are
sharp at heel strike but ambiguous at toe-off and depend on the shoe, the sensor position and
the strap; the pitch-rate minima are read from the same signal the constraints are read from.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.signal import butter, filtfilt, find_peaks

from app.imu.contralateral import ContralateralRules, contralateral_events, impact_time


@dataclass(frozen=True)
class EventConfig:
    """Thresholds of the event rules (degrees per second, seconds)."""

    min_midswing_deg_s: float = 50.0
    adaptive_fraction: float = 0.4
    min_step_interval_s: float = 0.5
    to_window_s: float = 0.7
    hs_window_s: float = 0.6
    min_prominence_deg_s: float = 10.0
    hs_max_forward_rate_deg_s: float | None = 0.0
    """A heel-strike minimum of ``s`` must lie at or below this forward-swing rate (the shank
    has stopped swinging forward); ``None``: the first prominent minimum (the rule before
    2026-12-12)."""
    hs_fallback_window_s: float = 0.15
    """When ``s`` falls below ``hs_max_forward_rate_deg_s`` without a prominent minimum, the
    heel strike is its deepest point within this time after the crossing."""
    midswing_lowpass_hz: float = 5.0
    event_lowpass_hz: float = 15.0
    impact_prominence_m_s2: float = 15.0
    impact_max_width_s: float = 0.04
    impact_after_hs_s: float = 0.05
    to_rule: str = "last"
    """``last``: the last clear minimum before mid-swing; ``deepest``: the window's minimum."""
    refine_lowpass_hz: float = 30.0
    refine_window_s: float = 0.04
    """A minimum found on the 15 Hz signal is moved to the 30 Hz signal's minimum within this
    distance: low-pass filtering shifts an asymmetric minimum towards its flatter side."""
    to_push_off_window_s: float | None = 0.15
    """Rule 6: with the resultant acceleration, the toe-off is the most prominent step-like
    fall of the (30 Hz low-passed) resultant acceleration within this distance of the
    gyroscope's toe-off, when that fall is at least ``to_push_off_min_fall_m_s3``; None: the
    gyroscope's toe-off. (0.1 s until 2026-12-24: a stiff AFO that holds the shank still at
    toe-off puts the gyroscope's toe-off up to 0.12 s late, docs/imu.md.)"""
    to_push_off_unbounded_window_s: float = 0.1
    """... reaching only this far back when no heel strike of the other leg is found (the
    window before 2026-12-24), so that a soft contralateral strike's spike is not reached."""
    to_push_off_after_contralateral_s: float | None = 0.08
    """... and no earlier than this after the other leg's heel strike (the largest pitch-rate
    step between the previous heel strike and the gyroscope's toe-off,
    :func:`app.imu.contralateral.contralateral_events`): that impact's own sharp fall and
    ringing in the resultant acceleration are not a push-off end. None: no such bound."""
    to_push_off_min_fall_m_s3: float = 150.0
    """A push-off end falls at least this fast (1.5 m/s^2 per 10 ms)."""
    to_push_off_max_width_s: float = 0.03
    """... and is step-like: its fall rate stays above half its peak for at most this long
    (a step through the 30 Hz low-pass measures 19 ms, a 30 ms ramp 27 ms; the smooth decline
    of a swinging pendulum 40-50 ms)."""


DEFAULT_EVENTS = EventConfig()

CONTRALATERAL_LOOKBACK_S = 0.6
"""For the first stride (no previous heel strike): how far before the gyroscope's toe-off
rule 6's bound looks for the other leg's heel strike."""


@dataclass(frozen=True)
class StrideEvents:
    """Events around each detected mid-swing (NaN where a rule found nothing)."""

    midswing_t_s: np.ndarray
    midswing_peak_deg_s: np.ndarray
    to_t_s: np.ndarray
    hs_t_s: np.ndarray
    to_clear: np.ndarray
    """True when the toe-off minimum lies inside its window (not on the edge)."""
    hs_clear: np.ndarray


def _lowpass(x: np.ndarray, fs: float, fc: float) -> np.ndarray:
    if fc >= 0.45 * fs or x.size < 16:
        return x.copy()
    b, a = butter(2, fc / (fs / 2.0))
    return filtfilt(b, a, x, padlen=min(3 * max(len(a), len(b)), x.size - 1))


def _refine(t: np.ndarray, y: np.ndarray, i: int) -> float:
    """Sub-sample time of the extremum at index i (parabola through i-1, i, i+1)."""
    if i <= 0 or i >= y.size - 1:
        return float(t[i])
    y0, y1, y2 = y[i - 1], y[i], y[i + 1]
    den = y0 - 2.0 * y1 + y2
    if den == 0.0:
        return float(t[i])
    delta = 0.5 * (y0 - y2) / den
    delta = float(np.clip(delta, -0.5, 0.5))
    dt = float(t[i + 1] - t[i]) if delta > 0 else float(t[i] - t[i - 1])
    return float(t[i] + delta * dt)


def detect_strides(
    t_s: np.ndarray,
    pitch_rate_deg_s: np.ndarray,
    config: EventConfig | None = None,
    acc_norm_m_s2: np.ndarray | None = None,
) -> StrideEvents:
    """Mid-swing, toe-off and heel strike of every stride of the instrumented leg.

    With ``acc_norm_m_s2`` (resultant acceleration) a sharp impact peak between mid-swing and
    the gyroscope's heel strike (+50 ms) gives the heel-strike time instead (rule 5).
    """
    cfg = config or DEFAULT_EVENTS
    t = np.asarray(t_s, dtype=float)
    rate = np.asarray(pitch_rate_deg_s, dtype=float)
    s_raw = -rate
    fs = 1.0 / float(np.median(np.diff(t)))
    s_msw = _lowpass(s_raw, fs, cfg.midswing_lowpass_hz)
    s = _lowpass(s_raw, fs, cfg.event_lowpass_hz)
    s_fine = _lowpass(s_raw, fs, cfg.refine_lowpass_hz)
    w_ref = max(round(cfg.refine_window_s * fs), 1)

    def refine(i: int) -> float:
        a, b = max(i - w_ref, 0), min(i + w_ref + 1, s.size)
        k = a + int(np.argmin(s_fine[a:b]))
        return _refine(t, s_fine, k)

    cand, props = find_peaks(
        s_msw, height=cfg.min_midswing_deg_s, distance=max(int(cfg.min_step_interval_s * fs), 1)
    )
    if cand.size:
        level = max(
            cfg.min_midswing_deg_s, cfg.adaptive_fraction * float(np.median(props["peak_heights"]))
        )
        cand = cand[s_msw[cand] >= level]
    n = cand.size
    fall = None
    if acc_norm_m_s2 is not None and cfg.to_push_off_window_s is not None:
        fall = _push_off_candidates(np.asarray(acc_norm_m_s2, dtype=float), fs, cfg)
        w_fall = max(round(cfg.to_push_off_window_s * fs), 1)
        w_unbounded = max(round(min(cfg.to_push_off_unbounded_window_s,
                                    cfg.to_push_off_window_s) * fs), 1)
    to_t = np.full(n, np.nan)
    hs_t = np.full(n, np.nan)
    to_ok = np.zeros(n, dtype=bool)
    hs_ok = np.zeros(n, dtype=bool)
    w_imp = round(cfg.impact_after_hs_s * fs)
    w_to = round(cfg.to_window_s * fs)
    w_hs = round(cfg.hs_window_s * fs)
    for j, m in enumerate(cand.tolist()):  # Python ints (the sample indices)
        lo = max(m - w_to, 0)
        if j > 0:
            lo = max(lo, int(cand[j - 1]) + 1)
        if m - lo >= 2:
            seg = -s[lo : m + 1]
            peaks, _ = find_peaks(seg, prominence=cfg.min_prominence_deg_s)
            if peaks.size and cfg.to_rule == "last":  # the last clear minimum before mid-swing
                i = lo + int(peaks[-1])
                to_ok[j] = True
            else:  # fall back to the deepest point of the window
                i = lo + int(np.argmax(seg))
            to_t[j] = refine(i)
            if fall is not None:
                # only while the shank has not started its forward swing (s <= 0: Table
                # 3-5's toe-off rates are positive theta-dot, as at the gyroscope's minimum)
                hi_f = min(i + w_fall, m)
                swinging = np.flatnonzero(s[i : hi_f + 1] > 0.0)
                if swinging.size:
                    hi_f = i + int(swinging[0]) - 1
                lo_f = i - w_fall
                if cfg.to_push_off_after_contralateral_s is not None:
                    bound = _after_contralateral(
                        t, rate, hs_t[j - 1] if j > 0 else math.nan, t[i],
                        cfg.to_push_off_after_contralateral_s)
                    # no heel strike of the other leg found: only as far back as before
                    # 2026-12-24, where its impact spike cannot be reached
                    lo_f = max(lo_f, i - w_unbounded if bound is None else bound)
                push_off = _push_off_end(*fall, t, lo_f, hi_f)
                if push_off is not None:
                    to_t[j] = push_off
        hi = min(m + w_hs, s.size - 1)
        if j + 1 < n:
            hi = min(hi, int(cand[j + 1]) - 1)
        if hi - m >= 2:
            seg = -s[m : hi + 1]
            peaks, _ = find_peaks(seg, prominence=cfg.min_prominence_deg_s)
            first = int(peaks[0]) if peaks.size else None
            imp_lo = m
            if cfg.hs_max_forward_rate_deg_s is not None:
                level = -cfg.hs_max_forward_rate_deg_s
                crossed = np.flatnonzero(seg >= level)
                if crossed.size:  # rule 5 looks for the impact from the crossing on (less
                    # an impact's width): a terminal-swing knee-stop knock comes before it
                    imp_lo = max(m + int(crossed[0]) - round(cfg.impact_max_width_s * fs), m)
                stopped = peaks[seg[peaks] >= level]
                if stopped.size:
                    first = int(stopped[0])
                else:  # s keeps falling into stance: its deepest point shortly after the
                    # crossing (a shallow noise minimum there would be too early, see docs)
                    below = np.flatnonzero(seg >= level)
                    if below.size:
                        a = int(below[0])
                        b = min(a + max(round(cfg.hs_fallback_window_s * fs), 1), seg.size - 1)
                        first = a + int(np.argmax(seg[a : b + 1]))
            if first is not None:
                i = m + first
                hs_ok[j] = bool(peaks.size)
                hs_t[j] = refine(i)
                if acc_norm_m_s2 is not None:
                    impact = _impact(acc_norm_m_s2, t, imp_lo, i + w_imp, cfg, fs)
                    if impact is not None:
                        hs_t[j] = impact
    return StrideEvents(
        midswing_t_s=t[cand],
        midswing_peak_deg_s=s_msw[cand],
        to_t_s=to_t,
        hs_t_s=hs_t,
        to_clear=to_ok,
        hs_clear=hs_ok,
    )


def _after_contralateral(
    t: np.ndarray, rate: np.ndarray, prev_hs_s: float, to_s: float, delay_s: float
) -> int | None:
    """First sample index at which rule 6 may look for the push-off end: ``delay_s``
    (``EventConfig.to_push_off_after_contralateral_s``) after the other leg's heel strike as
    :func:`app.imu.contralateral.contralateral_events` (default rules) finds it between the
    previous heel strike and rule 2's toe-off sample ``to_s`` (first stride:
    :func:`~app.imu.contralateral.impact_time` from ``CONTRALATERAL_LOOKBACK_S`` before
    ``to_s``); None when none is found. Provisional: the cycles' own search
    (``session_contralateral_events``) runs up to the final toe-off on the raw gyroscope."""
    if math.isfinite(prev_hs_s):
        t_contra = contralateral_events(t, rate, prev_hs_s, to_s).t_heel_strike_s
    else:
        rules = ContralateralRules()
        t_contra, _ = impact_time(t, rate, to_s - CONTRALATERAL_LOOKBACK_S,
                                  to_s - rules.margin_before_toe_off_s, rules)
    if t_contra is None:
        return None
    return int(np.searchsorted(t, t_contra + float(delay_s)))


def _impact(
    acc_norm: np.ndarray, t: np.ndarray, lo: int, hi: int, cfg: EventConfig, fs: float
) -> float | None:
    """Time of the largest sharp resultant-acceleration peak in [lo, hi], or None."""
    hi = min(hi, acc_norm.size - 1)
    if hi - lo < 3:
        return None
    seg = np.asarray(acc_norm[lo : hi + 1], dtype=float)
    peaks, _ = find_peaks(
        seg,
        prominence=cfg.impact_prominence_m_s2,
        width=(None, max(cfg.impact_max_width_s * fs, 1.0)),
        rel_height=0.5,
    )
    if not peaks.size:
        return None
    k = int(peaks[int(np.argmax(seg[peaks]))])
    return _refine(t, acc_norm, lo + k)


def _push_off_candidates(
    acc_norm: np.ndarray, fs: float, cfg: EventConfig
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sharp falls of the resultant acceleration (push-off ends).

    Returns (fall rate between samples k and k+1 in m/s^3, candidate indices k, their
    prominences). A candidate is a peak of the fall rate (30 Hz low-pass) of at least
    ``to_push_off_min_fall_m_s3`` that stays above half its value for at most
    ``to_push_off_max_width_s`` (a step, not the smooth decline of a pendulum swing).
    """
    a_lp = _lowpass(acc_norm, fs, cfg.refine_lowpass_hz)
    fall = -np.diff(a_lp) * fs
    max_w = max(cfg.to_push_off_max_width_s * fs, 1.0)
    k, props = find_peaks(fall, height=cfg.to_push_off_min_fall_m_s3, prominence=0.0)
    prom = props["prominences"]
    sharp = np.array([_half_value_width(fall, int(x)) <= max_w for x in k], dtype=bool)
    k, prom = k[sharp], prom[sharp]
    return fall, k, prom


def _half_value_width(y: np.ndarray, k: int) -> float:
    """Samples (interpolated) around the peak ``k`` over which ``y`` stays above y[k] / 2."""
    half = 0.5 * y[k]
    a = k
    while a > 0 and y[a - 1] > half:
        a -= 1
    b = k
    while b < y.size - 1 and y[b + 1] > half:
        b += 1
    left = a - ((y[a] - half) / (y[a] - y[a - 1]) if a > 0 else 0.0)
    right = b + ((y[b] - half) / (y[b] - y[b + 1]) if b < y.size - 1 else 0.0)
    return float(right - left)


def _push_off_end(
    fall: np.ndarray, cand: np.ndarray, prom: np.ndarray, t: np.ndarray, lo: int, hi: int
) -> float | None:
    """Time of the most prominent push-off candidate in samples [lo, hi], or None.

    Timed by a parabola through the fall rates around it, on the sample midpoints.
    """
    inside = (cand >= lo) & (cand <= hi)
    if not inside.any():
        return None
    k = int(cand[inside][int(np.argmax(prom[inside]))])
    tk = 0.5 * (t[k] + t[k + 1])
    if 0 < k < fall.size - 1:
        y0, y1, y2 = fall[k - 1], fall[k], fall[k + 1]
        den = y0 - 2.0 * y1 + y2
        if den != 0.0:
            delta = float(np.clip(0.5 * (y0 - y2) / den, -0.5, 0.5))
            tk += delta * float(t[k + 1] - t[k])
    return float(tk)


def moving_rms(x: np.ndarray, window: int) -> np.ndarray:
    """Centred moving RMS over ``window`` samples (edges use the available samples)."""
    window = max(int(window), 1)
    sq = np.concatenate([[0.0], np.cumsum(np.asarray(x, dtype=float) ** 2)])
    n = x.shape[0]
    half = window // 2
    lo = np.clip(np.arange(n) - half, 0, n)
    hi = np.clip(np.arange(n) + window - half, 0, n)
    return np.sqrt((sq[hi] - sq[lo]) / np.maximum(hi - lo, 1))


def runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) index pairs of the True runs of ``mask``."""
    m = np.concatenate([[False], np.asarray(mask, dtype=bool), [False]])
    d = np.diff(m.astype(np.int8))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist(), strict=True))
