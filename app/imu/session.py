"""The in-memory IMU session: validated samples in canonical units and the seed's sensor frame.

Sensor frame while standing (seed Fig. 3-1): x anterior, z superior, y = z x x (to the
subject's left; the pitch axis). Units: seconds, m/s^2, deg/s, micro-tesla, degrees.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from datetime import datetime
from typing import Any

import numpy as np

PLACEMENTS = ("afo_calf",)
SIDES = ("left", "right")


@dataclass(frozen=True)
class SessionMetadata:
    """What the device says about the recording (all optional except the placement)."""

    device_serial: str | None = None
    sample_rate_hz: float | None = None
    placement: str = "afo_calf"
    side: str | None = None
    firmware: str | None = None
    start_time: str | None = None
    """As the file gives it (trimmed of spaces and tabs)."""
    start_time_utc: datetime | None = None
    """``start_time`` read as an instant in UTC (a value without an offset is UTC); set by
    ``app.imu.io`` whenever ``start_time`` is."""
    places: Mapping[str, Mapping[str, Any]] = field(
        default_factory=dict, compare=False, hash=False, repr=False
    )
    """Where the file gives each key (``app.imu.io``): CSV ``{"field": key, "row": line}``,
    JSON ``{"field": "metadata.<key>"}``."""

    def place(self, key: str) -> dict[str, Any]:
        """The location of metadata ``key`` for an :class:`app.errors.InputError`."""
        return dict(self.places.get(key, {"field": key}))

    def to_dict(self) -> dict:
        return {
            "device_serial": self.device_serial,
            "sample_rate_hz": self.sample_rate_hz,
            "placement": self.placement,
            "side": self.side,
            "firmware": self.firmware,
            "start_time": self.start_time,
        }


@dataclass(frozen=True)
class ImuSession:
    """A validated IMU recording. Arrays are read-only float64, one row per sample."""

    t_s: np.ndarray
    acc_m_s2: np.ndarray
    gyr_deg_s: np.ndarray
    mag_uT: np.ndarray | None = None  # noqa: N815 (unit micro-tesla)
    euler_deg: np.ndarray | None = None
    """Columns yaw, pitch, roll (degrees), when the device reported Euler angles."""
    quat_wxyz: np.ndarray | None = None
    """Unit quaternion sensor -> world (x forward, y left, z up), when reported."""
    metadata: SessionMetadata = field(default_factory=SessionMetadata)
    source_name: str = "session"

    def __post_init__(self) -> None:
        for name in ("t_s", "acc_m_s2", "gyr_deg_s", "mag_uT", "euler_deg", "quat_wxyz"):
            value = getattr(self, name)
            if value is not None:
                value.setflags(write=False)

    @property
    def n_samples(self) -> int:
        return int(self.t_s.shape[0])

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0]) if self.n_samples > 1 else 0.0

    @property
    def sample_rate_hz(self) -> float:
        """Measured rate: 1 / median sample interval."""
        return float(1.0 / np.median(np.diff(self.t_s)))

    @property
    def has_orientation(self) -> bool:
        return self.euler_deg is not None or self.quat_wxyz is not None

    def orientation_pitch_deg(self) -> np.ndarray | None:
        """Device-reported shank pitch (rotation about sensor y; seed Eq. 3-7 sign), or None."""
        if self.euler_deg is not None:
            return np.asarray(self.euler_deg[:, 1], dtype=float)
        if self.quat_wxyz is not None:
            return quaternion_pitch_deg(self.quat_wxyz)
        return None

    def orientation_yaw_deg(self) -> np.ndarray | None:
        """Device-reported heading (rotation about world z), or None."""
        if self.euler_deg is not None:
            return np.asarray(self.euler_deg[:, 0], dtype=float)
        if self.quat_wxyz is not None:
            w, x, y, z = self.quat_wxyz.T
            return np.degrees(np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))
        return None

    def slice(self, start: int, stop: int) -> ImuSession:
        """Samples [start, stop) as a new session (same metadata)."""

        def cut(a: np.ndarray | None) -> np.ndarray | None:
            return None if a is None else np.array(a[start:stop])

        return ImuSession(
            t_s=np.array(self.t_s[start:stop]),
            acc_m_s2=np.array(self.acc_m_s2[start:stop]),
            gyr_deg_s=np.array(self.gyr_deg_s[start:stop]),
            mag_uT=cut(self.mag_uT),
            euler_deg=cut(self.euler_deg),
            quat_wxyz=cut(self.quat_wxyz),
            metadata=self.metadata,
            source_name=self.source_name,
        )


def quaternion_pitch_deg(quat_wxyz: np.ndarray) -> np.ndarray:
    """Pitch of a Z-Y-X (yaw-pitch-roll) decomposition: asin(2 (w y - x z)), in degrees."""
    w, x, y, z = np.asarray(quat_wxyz, dtype=float).T
    return np.degrees(np.arcsin(np.clip(2.0 * (w * y - x * z), -1.0, 1.0)))


def euler_to_quaternion(
    yaw_deg: np.ndarray, pitch_deg: np.ndarray, roll_deg: np.ndarray
) -> np.ndarray:
    """Unit quaternions (n x 4, w x y z) of R = Rz(yaw) Ry(pitch) Rx(roll)."""
    cy, sy = np.cos(np.radians(yaw_deg) / 2), np.sin(np.radians(yaw_deg) / 2)
    cp, sp = np.cos(np.radians(pitch_deg) / 2), np.sin(np.radians(pitch_deg) / 2)
    cr, sr = np.cos(np.radians(roll_deg) / 2), np.sin(np.radians(roll_deg) / 2)
    return np.column_stack(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )
