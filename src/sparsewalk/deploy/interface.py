"""The robot side of deployment: what an adapter must implement.

The runner (:mod:`sparsewalk.deploy.runner`) talks to a robot only through :class:`RobotInterface`. Units:
rad, rad/s, metres, seconds; the body frame is x forward, y left, z up; quaternions are (w, x, y, z) and
rotate body vectors into the world frame. Joint arrays follow the policy's ``joint_names`` metadata order.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np


@dataclass
class Imu:
    ang_vel: np.ndarray
    """(3,) body-frame angular velocity [rad/s]."""
    quat: np.ndarray
    """(4,) orientation (w, x, y, z), body to world."""
    stamp: float
    """Time of the reading [s], on the adapter's clock (:meth:`RobotInterface.now`)."""


@dataclass
class Joints:
    pos: np.ndarray
    """(12,) joint positions [rad], in the policy's joint order."""
    vel: np.ndarray
    """(12,) joint velocities [rad/s]."""
    stamp: float


@dataclass
class DepthFrame:
    depth: np.ndarray
    """(H_src, W_src) metric z-depth [m]; 0 where the sensor has no value."""
    fx: float
    fy: float
    cx: float
    cy: float
    """Intrinsics of ``depth`` in pixels (principal point from the top-left corner)."""
    stamp: float


@dataclass
class Heightmaps:
    """Terrain heights around the robot from a mapping source outside the policy (MoCap plus a terrain
    model on a real robot), for policies trained on ground-truth maps (preset hmap_gt). Grids, frame and
    height reference follow the policy's ``heightmaps`` metadata."""

    body: np.ndarray
    """(33, 17) H^b: x-major, yaw-aligned base frame, h(p) - z_base [m]."""
    feet: np.ndarray
    """(4, 5, 5) H^f around each foot, in the policy's leg order."""
    stamp: float


@dataclass
class RobotInfo:
    joint_names: list[str]
    control_hz: float
    """Rate at which the adapter expects joint targets."""


class RobotInterface(Protocol):
    """A robot, real or simulated, as the 50 Hz runner sees it."""

    def info(self) -> RobotInfo:
        """Joint order and control rate; checked against the policy's metadata at start-up."""

    def now(self) -> float:
        """The adapter's clock [s] (stamps are on it)."""

    def read_imu(self) -> Imu: ...

    def read_joints(self) -> Joints: ...

    def read_depth(self) -> DepthFrame | None:
        """The latest depth frame (None if the robot has no camera or none has arrived yet)."""

    # Optional: only policies trained on ground-truth heightmaps (hmap_gt) call it; an adapter without a
    # mapping source leaves it out and such a policy is refused at start-up.
    # def read_heightmaps(self) -> Heightmaps | None: ...

    def write_targets(self, targets: np.ndarray, kp: np.ndarray, kd: np.ndarray) -> None:
        """PD joint-position targets (12,) [rad] with gains (12,) [N m/rad], [N m s/rad]."""

    def damp(self) -> None:
        """Damping mode: zero stiffness, some damping, no targets (the safe stop)."""

    def wait_until(self, t: float) -> None:
        """Block (or advance the simulation) until the adapter's clock reaches ``t``."""
