"""afogait: PPCLMP gait model, IMU inverse mode and clinical service for AFO wearers."""

__version__ = "0.1.0"
