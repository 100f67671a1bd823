"""``afogait synth``: a synthetic IMU session from the forward model, with its truth.

Writes the session (canonical CSV, or JSON when ``-o`` ends in ``.json``) and ``--truth``
(per-cycle events, shank pitch at the events, gait outputs, and a ``summary`` shaped like
``afogait analyze``'s: ``summary.gait.<metric>.mean/sd``). See docs/imu.md.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
from pathlib import Path

from app.commands.common import check_seed, progress_bar
from app.errors import InputError
from app.imu.synthetic import ImuNoise, session_to_csv, session_to_json


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``synth`` subcommand."""
    p = subparsers.add_parser(
        "synth",
        help="simulate what the AFO-calf IMU records over N forward-model gait cycles",
        description=(
            "String N forward-model cycles together (cycle-to-cycle variability in the initial "
            "state and lumped parameters), after a standing lead-in, and record them with a "
            "simulated IMU on the AFO calf (accelerometer with gravity, gyroscope, BNO055-style "
            "orientation, noise, bias)."
        ),
    )
    p.add_argument("--stature", type=float, required=True, help="stature in m")
    p.add_argument("--mass", type=float, required=True, help="body mass in kg")
    p.add_argument("--sex", choices=["male", "female"], required=True)
    p.add_argument("--k-afo", type=float, default=0.0, help="AFO stiffness in Nm/deg (0: none)")
    p.add_argument("--afo-side", choices=["left", "right"], required=True)
    p.add_argument("--cycles", type=int, default=40)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--rate", type=float, default=100.0, help="sampling rate in Hz (10-2000)")
    p.add_argument("--orientation", choices=["euler", "quaternion", "none"], default="euler")
    p.add_argument("--lead-in", type=float, default=3.0, help="standing before walking, s")
    p.add_argument("--state-sd", type=float, default=1.0,
                   help="SD of the initial-angle perturbation per cycle, deg")
    p.add_argument("--params-cv", type=float, default=0.05,
                   help="coefficient of variation of the lumped parameters per cycle")
    p.add_argument("--noise-scale", type=float, default=1.0,
                   help="multiply every noise and bias figure (0: perfect sensor)")
    p.add_argument("--noise-acc", type=float, default=None, help="accelerometer noise, m/s^2")
    p.add_argument("--noise-gyr", type=float, default=None, help="gyroscope noise, deg/s")
    p.add_argument("--noise-gyr-bias", type=float, default=None, help="gyro bias SD, deg/s")
    p.add_argument("--noise-orientation", type=float, default=None, help="orientation noise, deg")
    p.add_argument("--initial", default=None,
                   help="JSON {theta_deg: [6], thetadot_deg_s: [6]} to start from "
                   "(default: the model's periodic-state search)")
    p.add_argument("--anthropometry", default=None,
                   help="JSON of measured link lengths and masses (the simulate "
                   "'anthropometry' object); default: from stature, mass and sex")
    p.add_argument("-o", "--output", required=True, help="session file (.csv or .json)")
    p.add_argument("--truth", required=True, help="truth JSON file")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


RATE_RANGE_HZ = (10.0, 2000.0)
"""Sampling rates ``synth`` records at (docs/imu.md): an IMU on a calf, not a lab rig."""


def _finite_non_negative(value: float, field: str) -> float:
    if not math.isfinite(value) or value < 0:
        raise InputError(f"{value!r} must be a finite number >= 0", field=field)
    return value


def _check_numbers(args: argparse.Namespace) -> None:
    lo, hi = RATE_RANGE_HZ
    if not (math.isfinite(args.rate) and lo <= args.rate <= hi):
        raise InputError(f"{args.rate!r} Hz is outside [{lo:g}, {hi:g}] Hz", field="rate")
    for field in ("lead_in", "state_sd", "params_cv"):
        _finite_non_negative(getattr(args, field), field)
    check_seed(args.seed)
    for value, field in ((args.stature, "stature_m"), (args.mass, "mass_kg")):
        if not math.isfinite(value):
            raise InputError(f"{value!r} must be a finite number", field=field)
    if not math.isfinite(args.k_afo):
        raise InputError(f"{args.k_afo!r} must be a finite number", field="k_afo")


def _output_paths(args: argparse.Namespace) -> tuple[Path, Path]:
    """The session and truth paths, checked before anything is simulated or written: each in
    an existing, writable folder, not a folder itself, and not the same file."""
    paths = []
    for field, name in (("output", args.output), ("truth", args.truth)):
        path = Path(name)
        if path.is_dir() or name.endswith(("/", "\\")):
            raise InputError(f"{name} is a folder; give a file name", field=field)
        folder = path.parent
        if not folder.is_dir():
            raise InputError(f"folder {folder} does not exist", field=field)
        if not os.access(folder, os.W_OK | os.X_OK):
            raise InputError(f"folder {folder} is not writable", field=field)
        paths.append(path)
    out, truth = paths
    if out.resolve() == truth.resolve():
        raise InputError("the session and the truth would be the same file", field="truth")
    return out, truth


def _write_all(files: list[tuple[Path, str]]) -> None:
    """Write every file or none: each to a temporary file beside it (with the permissions a
    plain open() would give, 0o666 less the umask), then renamed into place once all are
    written; a failure removes the temporaries and any file this run created (a file that
    existed before is left, overwritten only if its own rename succeeded)."""
    umask = os.umask(0)
    os.umask(umask)
    temps: list[tuple[Path, Path]] = []
    created: list[Path] = []
    try:
        for path, text in files:
            fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp",
                                            dir=path.parent)
            temps.append((Path(tmp_name), path))
            with os.fdopen(fd, "w", encoding="utf-8") as f:  # closes fd whatever fails next
                os.fchmod(f.fileno(), 0o666 & ~umask)
                f.write(text)
        for tmp, path in temps:
            existed = path.exists()
            os.replace(tmp, path)
            if not existed:
                created.append(path)
    except OSError as exc:
        for tmp, _ in temps:
            tmp.unlink(missing_ok=True)
        for path in created:  # a session without its truth is half an output
            path.unlink(missing_ok=True)
        raise InputError(f"cannot write {exc.filename or 'the output'}: {exc.strerror}",
                         field="output") from None


def _noise(args: argparse.Namespace) -> ImuNoise:
    _finite_non_negative(args.noise_scale, "noise_scale")
    noise = ImuNoise().scaled(args.noise_scale) if args.noise_scale > 0 else ImuNoise.none()
    overrides = {
        "acc_noise_m_s2": args.noise_acc,
        "gyr_noise_deg_s": args.noise_gyr,
        "gyr_bias_deg_s": args.noise_gyr_bias,
        "orientation_noise_deg": args.noise_orientation,
    }
    for key, value in overrides.items():
        if value is not None:
            _finite_non_negative(value, key)
            noise = type(noise)(**{**noise.__dict__, key: value})
    return noise


def run(args: argparse.Namespace) -> int:
    from app.imu.forward import SynthConfig, synthesize_session

    _check_numbers(args)
    out, truth_path = _output_paths(args)
    initial = None
    if args.initial:
        try:
            initial = json.loads(Path(args.initial).read_text())
        except (OSError, ValueError) as exc:
            raise InputError(f"cannot read the initial state: {exc}", field="initial") from None
    anthropometry = None
    if args.anthropometry:
        try:
            anthropometry = json.loads(Path(args.anthropometry).read_text())
        except (OSError, ValueError) as exc:
            raise InputError(f"cannot read the anthropometry: {exc}",
                             field="anthropometry") from None
    cfg = SynthConfig(
        initial_state=initial,
        anthropometry=anthropometry,
        stature_m=args.stature,
        mass_kg=args.mass,
        sex=args.sex,
        k_afo_nm_per_deg=args.k_afo,
        afo_side=args.afo_side,
        cycles=args.cycles,
        seed=args.seed,
        sample_rate_hz=args.rate,
        noise=_noise(args),
        orientation=None if args.orientation == "none" else args.orientation,
        standing_s=args.lead_in,
        state_sd_deg=args.state_sd,
        params_cv=args.params_cv,
    )
    with progress_bar("synth", enabled=not args.quiet and sys.stderr.isatty()) as report:
        result = synthesize_session(cfg, progress=report)
    if out.suffix.lower() == ".json":
        session_text = json.dumps(session_to_json(result.session))
    else:
        session_text = session_to_csv(result.session)
    _write_all([(out, session_text),
                (truth_path, json.dumps(result.truth, indent=1, allow_nan=False))])
    n = len(result.truth["cycles"])
    print(f"wrote {out} ({result.session.duration_s:.1f} s, {n} cycles) and {args.truth}",
          file=sys.stderr)
    return 0
