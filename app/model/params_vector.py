"""Packing of anthropometry, lumped parameters, AFO and options into the kernel's vector."""

from __future__ import annotations

import math

import numpy as np

from app.model import dynamics as d
from app.model.anthropometry import Anthropometry
from app.model.parameters import LumpedParameters, ModelOptions, similarity_ratios

G_M_S2 = 9.81
SIDES = {"left": 0, "right": 1}


def parameter_vector(
    anthropometry: Anthropometry,
    params: LumpedParameters,
    *,
    k_afo_nm_per_deg: float,
    afo_side: str,
    options: ModelOptions,
) -> np.ndarray:
    """The float vector P of :mod:`app.model.dynamics` (SI units, radians)."""
    a = anthropometry
    P = np.zeros(d.NP)
    P[d.P_L1] = a.upper_leg_m
    P[d.P_L2] = a.lower_leg_m
    P[d.P_M1] = a.upper_leg_kg
    P[d.P_M2] = a.lower_leg_kg
    P[d.P_M3] = a.foot_kg
    P[d.P_M4] = a.upper_body_kg
    P[d.P_H] = a.ankle_height_m
    P[d.P_LHEEL] = a.heel_length_m
    P[d.P_LTOE] = a.toe_length_m
    P[d.P_G] = G_M_S2
    P[d.P_M0] = a.body_mass_kg
    h = a.ankle_height_m
    lt = a.toe_length_m
    lh = a.heel_length_m
    # foot: uniform plate between heel and toe, sole to ankle height (centroid, inertia)
    P[d.P_AC], P[d.P_BC] = d.eform(0.5 * (lt - lh), -0.5 * h)
    P[d.P_IF] = a.foot_kg * ((lt + lh) ** 2 + h**2) / 12.0
    P[d.P_AT], P[d.P_BT] = d.eform(lt, -h)
    P[d.P_AHL], P[d.P_BHL] = d.eform(-lh, -h)
    P[d.P_AHA], P[d.P_BHA] = d.eform(lh, h)
    P[d.P_ATA], P[d.P_BTA] = d.eform(-lt, h)
    unit = 1.0 if options.lumped_unit == "nm_per_rad" else 180.0 / math.pi
    for s, side in enumerate((1, 2)):
        k12, k22, r32, k13, k23 = params.side(side)
        P[d.P_K + 5 * s + 0] = k12 * unit
        P[d.P_K + 5 * s + 1] = k22 * unit
        P[d.P_K + 5 * s + 2] = r32
        P[d.P_K + 5 * s + 3] = k13 * unit
        P[d.P_K + 5 * s + 4] = k23 * unit
    if afo_side in SIDES:
        P[d.P_KAFO + SIDES[afo_side]] = k_afo_nm_per_deg * 180.0 / math.pi
    torque = time = 1.0  # the constants' scale factors (ModelOptions.constants_scaling)
    if options.constants_scaling == "similarity":
        length, mass = similarity_ratios(a)
        torque, time = mass * length, math.sqrt(length)
    P[d.P_STOPK] = options.knee_stop_k_nm_per_rad * torque
    P[d.P_STOPC] = options.knee_stop_c_nms_per_rad * torque * time
    P[d.P_STOPRAMP] = math.radians(options.knee_stop_ramp_deg)
    P[d.P_STOPPUSHONLY] = 1.0 if options.knee_stop_push_only else 0.0
    P[d.P_HSGUARDHIP] = 1.0 if options.heel_strike_guard == "ahead_of_hip" else 0.0
    P[d.P_KNEEREST] = math.radians(options.swing_knee_rest_deg)
    P[d.P_FADE] = math.radians(options.push_off_fade_deg)
    P[d.P_GASTRO] = options.gastrocnemius_knee_ratio
    P[d.P_HEELOFF] = 1.0 if options.stance_heel_off else 0.0
    P[d.P_PUSHRISE] = options.push_off_rise_s * time
    P[d.P_TAU] = options.swing_ankle_tau_s * time
    P[d.P_ANKLETARGET] = math.radians(options.swing_ankle_target_deg)
    P[d.P_HEELROCKER] = 1.0 if options.heel_strike == "heel_rocker" else 0.0
    P[d.P_PLASTIC] = 1.0 if options.impact == "plastic" else 0.0
    P[d.P_CONTHIPW] = (1.0 / a.leg_length_m**2 if options.continuity_hip_metric == "leg_lengths"
                       else 1.0)
    P[d.P_AFOLANDING] = 1.0 if options.afo_landing == "energy_balanced" else 0.0
    P[d.P_HIPBETWEEN] = 1.0 if options.hip_torque == "between_legs" else 0.0
    P[d.P_MAXLEG] = math.radians(options.max_leg_angle_deg)
    P[d.P_MAXT] = options.max_phase_time_s * time
    P[d.P_DT] = options.dt_s * time
    P[d.P_BAUM] = options.baumgarte_per_s / time
    return P
