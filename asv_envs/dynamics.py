"""Compatibility import path of the first release; the code lives in `asv_envs.core.dynamics`."""

from .core.dynamics import CYBERSHIP2_LIMITS, N_PARAMS, PRESETS, VesselModel, VesselParams, accel_batch, body_accel, rk4_vessel  # noqa: F401
