"""Figures of docs/model.md from docs/figures/model_report.json and ablation.json.

    .venv/bin/python scripts/model_report.py && .venv/bin/python scripts/model_ablation.py
    .venv/bin/python scripts/make_model_figures.py

joint_angles.png: hip/knee/ankle over one cycle (pilot, no AFO / 3.4 / 6.9 Nm/deg on the left)
with the no-AFO phase bands (seed Figs. 2-6..2-8); whatif.png: trade-off curves over AFO
stiffness (seed Fig. 5-1); ablation.png: complete cycles and smallest E per switched-off
addition.
"""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from app.model.anthropometry import pilot_subject
from app.model.cycle import run_forward
from app.model.parameters import DEFAULT_LUMPED_PARAMETERS, ModelOptions
from app.model.state import InitialState

FIG = Path("docs/figures")
BANDS = {"swing": "#cfe8ff", "double_stance": "#ffe3c4"}


def joint_angles(report: dict) -> None:
    a = pilot_subject()
    fig, axes = plt.subplots(3, 2, figsize=(10, 8), sharex=True)
    runs = []
    for name, k in (("NAFO", 0.0), ("AFO1", 3.4), ("AFO2", 6.9)):
        entry = report.get(f"table_2_7_{name}")
        if not entry:
            continue
        init = entry["search"]["initial_state"]
        r = run_forward(a, DEFAULT_LUMPED_PARAMETERS,
                        InitialState(tuple(init["theta_deg"]), tuple(init["thetadot_deg_s"]),
                                     "right"),
                        k_afo_nm_per_deg=k, afo_side="left" if k else "none",
                        options=ModelOptions())
        runs.append((name, k, r))
    if not runs:
        return
    base = runs[0][2]
    t_end = base.t_s[-1] or 1.0
    for col in range(2):
        for row in range(3):
            ax = axes[row, col]
            side = "left" if col == 0 else "right"
            # phase bands of the first run, from that leg's point of view
            start = 0
            for i in range(1, len(base.t_s) + 1):
                if i == len(base.t_s) or base.phase_labels[i] != base.phase_labels[start]:
                    lab = base.phase_labels[start]
                    kind = "double_stance" if lab.startswith("double") else (
                        "swing" if lab == f"swing_{side}" else None)
                    if kind:
                        ax.axvspan(100 * base.t_s[start] / t_end,
                                   100 * base.t_s[min(i, len(base.t_s) - 1)] / t_end,
                                   color=BANDS[kind], lw=0)
                    start = i
            for name, k, r in runs:
                if r.t_s[-1] <= 0:
                    continue
                ax.plot(100 * r.t_s / r.t_s[-1], r.theta_deg[:, 3 * col + row],
                        label=f"{name} ({k:g} Nm/deg), E={r.global_error:.1f}"
                        if r.global_error is not None else name)
            ax.set_ylabel(f"{side} {('hip', 'knee', 'ankle')[row]} (deg)")
    for ax in axes[-1]:
        ax.set_xlabel("% of cycle from right toe-off (bands: no-AFO swing / double stance)")
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(FIG / "joint_angles.png", dpi=110)
    plt.close(fig)


def whatif(report: dict) -> None:
    w = report.get("whatif")
    if not w:
        return
    t = w["trade_off"]
    k = t["k_afo"]
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6))
    axes[0].plot(k, t["si_step_length_pct"], "o-", label="SI step length")
    axes[0].plot(k, t["si_swing_time_pct"], "s-", label="SI swing time")
    axes[0].set_ylabel("symmetry index (%)")
    axes[0].legend(fontsize=8)
    axes[1].plot(k, t["step_length_left_m"], "o-", label="left (AFO)")
    axes[1].plot(k, t["step_length_right_m"], "s-", label="right")
    axes[1].set_ylabel("step length (m)")
    axes[1].legend(fontsize=8)
    axes[2].plot(k, t["walking_speed_m_s"], "o-")
    axes[2].set_ylabel("walking speed (m/s)")
    ax2 = axes[2].twinx()
    ax2.plot(k, t["global_error"], "x:", color="grey")
    ax2.set_ylabel("global error E", color="grey")
    for ax in axes:
        ax.set_xlabel("AFO stiffness (Nm/deg, left)")
    fig.tight_layout()
    fig.savefig(FIG / "whatif.png", dpi=110)
    plt.close(fig)


def ablation() -> None:
    path = FIG / "ablation.json"
    if not path.exists():
        return
    rows = json.loads(path.read_text())
    names = [r["variant"] for r in rows]
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5), sharey=True)
    axes[0].barh(names, [r["complete"] for r in rows])
    axes[0].set_xlabel("complete cycles of 6,480 (pilot, sensitivity grid)")
    axes[1].barh(names, [r.get("fast_search_E") or r.get("grid_min_E") or 0 for r in rows])
    axes[1].set_xlabel("smallest global error E found (fast search; grid if none)")
    axes[0].invert_yaxis()
    fig.tight_layout()
    fig.savefig(FIG / "ablation.png", dpi=110)
    plt.close(fig)


def main() -> None:
    FIG.mkdir(parents=True, exist_ok=True)
    report_path = FIG / "model_report.json"
    report = json.loads(report_path.read_text()) if report_path.exists() else {}
    joint_angles(report)
    whatif(report)
    ablation()


if __name__ == "__main__":
    main()
