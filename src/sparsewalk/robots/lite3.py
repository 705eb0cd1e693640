"""DEEP Robotics Lite3 constants.

Figures come from the maker's published ``Lite3.urdf`` (MPL-2.0) and the maker's public legged_gym
config for Lite3; the MJCF next to this file (``lite3.xml``) is our own, written from those figures.
"""

from __future__ import annotations

from pathlib import Path

MJCF_PATH = Path(__file__).with_name("lite3.xml")

LEG_NAMES = ("FL", "FR", "HL", "HR")
"""Legs in joint order: front-left, front-right, hind-left, hind-right."""

JOINT_TYPES = ("HipX", "HipY", "Knee")
JOINT_NAMES = tuple(f"{leg}_{j}_joint" for leg in LEG_NAMES for j in JOINT_TYPES)
"""The 12 actuated joints, in the order used by actions, observations and the ONNX metadata."""

ACTUATOR_NAMES = tuple(f"{leg}_{j}" for leg in LEG_NAMES for j in JOINT_TYPES)
FOOT_GEOMS = tuple(f"{leg}_foot" for leg in LEG_NAMES)
FOOT_SITES = tuple(f"{leg}_foot_site" for leg in LEG_NAMES)
THIGH_GEOMS = tuple(f"{leg}_thigh" for leg in LEG_NAMES)
SHANK_GEOMS = tuple(f"{leg}_shank" for leg in LEG_NAMES)
TORSO_BODY = "TORSO"
CAMERA_SITE = "head_camera"
DEPTH_CAMERA = "head_depth"
"""The MJCF camera of the head depth sensor (the oracle renders through it)."""

# Default pose (action = 0), from the maker's legged_gym config: HipX 0.0, HipY -1.0, Knee 1.8 rad.
DEFAULT_POSE = tuple(v for _ in LEG_NAMES for v in (0.0, -1.0, 1.8))


def _tensor(values):
    import torch

    return torch.tensor(values, dtype=torch.float32)


DEFAULT_POSE_TENSOR = _tensor(DEFAULT_POSE)

# Joint ranges from the URDF [rad].
JOINT_RANGES = {
    "HipX": (-0.523, 0.523),
    "HipY": (-2.67, 0.314),
    "Knee": (0.524, 2.792),
}
JOINT_LOWER = tuple(JOINT_RANGES[j][0] for _ in LEG_NAMES for j in JOINT_TYPES)
JOINT_UPPER = tuple(JOINT_RANGES[j][1] for _ in LEG_NAMES for j in JOINT_TYPES)

KP = 20.0
"""PD stiffness [N m/rad] (maker's legged_gym config)."""
KD = 0.7
"""PD damping [N m s/rad] (maker's legged_gym config)."""
TORQUE_LIMIT = 30.0
"""Joint effort limit [N m] (URDF)."""
ACTION_SCALE = 0.25
"""Joint-target offset per unit action [rad] (maker's legged_gym config)."""

THIGH_LENGTH = 0.20
SHANK_LENGTH = 0.21012
FOOT_RADIUS = 0.022

TOTAL_MASS_URDF = 5.6056 + 4 * (0.55 + 0.86 + 0.153 + 0.02)
"""Sum of the URDF link masses [kg] = 11.9376."""


def default_base_height() -> float:
    """Base height [m] implied by the default pose with the feet on flat ground (about 0.276 m).

    The maker's config also names 0.32 m as initial height and base-height target, but the default
    pose cannot reach it; we use this kinematic figure for spawning and as the height reference.
    """
    import math

    hip_y, knee = DEFAULT_POSE[1], DEFAULT_POSE[2]
    # HipY and Knee rotate about -y: the thigh leans back by -hip_y, the shank forward by knee + hip_y.
    return (
        THIGH_LENGTH * math.cos(-hip_y)
        + SHANK_LENGTH * math.cos(knee + hip_y)
        + FOOT_RADIUS
    )
