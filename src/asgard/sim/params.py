"""Crazyflie 2.x in X configuration (CF2X): physical constants and the values derived from them.

The numbers are the facts of gym-pybullet-drones' ``assets/cf2x.urdf`` (see shared/reference); the derived
values (hover RPM, max RPM, max thrust, speed limit) are computed here, never typed in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from asgard.errors import ConfigError, check_positive


@dataclass(frozen=True)
class QuadrotorParams:
    """Physical parameters of one quadrotor (defaults: the CF2X of gym-pybullet-drones)."""

    mass: float = 0.027
    """Total mass, kg."""
    ixx: float = 1.4e-5
    """Moment of inertia about body x, kg m^2."""
    iyy: float = 1.4e-5
    """Moment of inertia about body y, kg m^2."""
    izz: float = 2.17e-5
    """Moment of inertia about body z, kg m^2."""
    arm: float = 0.0397
    """Arm length L (centre to motor), m. The propeller positions below are at L/sqrt(2) ~ 0.028 m per axis."""
    kf: float = 3.16e-10
    """Thrust coefficient: force per propeller = kf * rpm^2, N/rpm^2."""
    km: float = 7.94e-12
    """Yaw-torque coefficient: torque per propeller = km * rpm^2, N m/rpm^2."""
    thrust2weight: float = 2.25
    """Ratio of the maximum total thrust to the weight, dimensionless."""
    max_speed_kmh: float = 30.0
    """Airframe speed limit, km/h."""
    prop_radius: float = 2.31348e-2
    """Propeller radius, m."""
    gravity: float = 9.8
    """Gravitational acceleration, m/s^2 (the reference uses 9.8, not 9.81)."""
    collision_radius: float = 0.06
    """Radius of the collision cylinder, m."""
    collision_height: float = 0.025
    """Length of the collision cylinder (centred on the body origin), m."""
    prop_positions: tuple[tuple[float, float, float], ...] = (
        (0.028, -0.028, 0.0),
        (-0.028, -0.028, 0.0),
        (-0.028, 0.028, 0.0),
        (0.028, 0.028, 0.0),
    )
    """Propeller centres in the body frame (x forward, y left, z up), motors 0..3, m.
    Motor 0 front-right, 1 back-right, 2 back-left, 3 front-left (the official Crazyflie motor order)."""
    prop_spin: tuple[int, int, int, int] = (-1, 1, -1, 1)
    """Sign of each propeller's reaction torque about body z: yaw torque = km * sum(spin_i * rpm_i^2)."""

    def __post_init__(self) -> None:
        for name in ("mass", "ixx", "iyy", "izz", "arm", "kf", "km", "thrust2weight", "max_speed_kmh",
                     "prop_radius", "gravity", "collision_radius", "collision_height"):
            check_positive(f"QuadrotorParams.{name}", getattr(self, name))
        if self.thrust2weight <= 1.0:
            raise ConfigError(f"QuadrotorParams.thrust2weight={self.thrust2weight} must be > 1 to hover")
        pos = np.asarray(self.prop_positions, dtype=float)
        if pos.shape != (4, 3) or not np.all(np.isfinite(pos)):
            raise ConfigError(f"QuadrotorParams.prop_positions must be 4 finite (x, y, z) triples, got {pos.shape}")
        if tuple(sorted(self.prop_spin)) != (-1, -1, 1, 1):
            raise ConfigError(
                f"QuadrotorParams.prop_spin={self.prop_spin} must hold two +1 and two -1 (balanced yaw torque)"
            )

    # ---- derived values (computed, never typed in) ----
    @property
    def weight(self) -> float:
        """Weight m g, N."""
        return self.mass * self.gravity

    @property
    def hover_rpm(self) -> float:
        """Per-motor RPM whose total thrust equals the weight, rpm."""
        return math.sqrt(self.weight / (4.0 * self.kf))

    @property
    def max_rpm(self) -> float:
        """Per-motor RPM at thrust2weight times the weight, rpm."""
        return math.sqrt(self.thrust2weight * self.weight / (4.0 * self.kf))

    @property
    def max_thrust(self) -> float:
        """Total thrust at max RPM, N."""
        return 4.0 * self.kf * self.max_rpm**2

    @property
    def max_xy_torque(self) -> float:
        """Largest roll/pitch torque of the X layout, N m."""
        return 2.0 * self.arm * self.kf * self.max_rpm**2 / math.sqrt(2.0)

    @property
    def max_z_torque(self) -> float:
        """Largest yaw torque, N m."""
        return 2.0 * self.km * self.max_rpm**2

    @property
    def max_speed(self) -> float:
        """Airframe speed limit, m/s (the cap on any commanded speed)."""
        return self.max_speed_kmh / 3.6

    @property
    def speed_limit(self) -> float:
        """Speed of a unit velocity action (|gain| = 1): 3 % of the airframe limit, m/s (0.25 for CF2X)."""
        return 0.03 * self.max_speed

    @property
    def inertia(self) -> np.ndarray:
        """Diagonal of the inertia tensor, shape (3,), kg m^2."""
        return np.array([self.ixx, self.iyy, self.izz])
