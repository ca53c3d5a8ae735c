"""The batched simulator state: rigid bodies plus the velocity-PID memory, drone dimension first.

One :class:`SimState` holds everything that determines the next control step, so ``state.copy()`` is a full
checkpoint: stepping a copy with another action gives the counterfactual next state (the "clean next
state" of the paper's expected-state loss).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from asgard.errors import ConfigError, check_array
from asgard.sim.rotations import quat_to_rot, quat_to_rpy, rpy_to_quat


@dataclass
class SimState:
    """State of N drones. All arrays are float64 (``contact`` bool), world frame unless noted."""

    pos: np.ndarray
    """(N, 3) position of the body origin, m."""
    quat: np.ndarray
    """(N, 4) orientation, unit quaternion (x, y, z, w), body to world."""
    vel: np.ndarray
    """(N, 3) linear velocity, m/s."""
    ang_vel: np.ndarray
    """(N, 3) angular velocity in the body frame, rad/s."""
    rpm: np.ndarray
    """(N, 4) motor speeds applied during the last control step, rpm."""
    pid_int_rot: np.ndarray
    """(N, 3) velocity-PID attitude-error integrator, rad s."""
    pid_last_rpy: np.ndarray
    """(N, 3) roll, pitch, yaw seen by the PID at its previous call, rad (for its rate term)."""
    contact: np.ndarray
    """(N,) bool: the drone touched the ground plane during the last control step."""
    quat_prev: np.ndarray
    """(N, 4) orientation (x, y, z, w) at the start of the last physics step; equal to ``quat`` for a fresh state.
    PyBullet caches a body's child-link frames at the start of each physics step, and the reference rotates the
    propeller forces with that cache, so its forces lag one step behind the body; the simulator's
    ``SimConfig.reference_force_timing`` reproduces that with this field (see :mod:`asgard.sim.dynamics`)."""

    @property
    def n(self) -> int:
        """Number of drones."""
        return self.pos.shape[0]

    @classmethod
    def create(
        cls,
        pos: np.ndarray,
        rpy: np.ndarray | None = None,
        vel: np.ndarray | None = None,
        ang_vel: np.ndarray | None = None,
        rpm: np.ndarray | float = 0.0,
    ) -> SimState:
        """Build a state for N drones at ``pos`` (N, 3), with optional roll/pitch/yaw, velocity and rates.

        Shapes are checked and every value must be finite (:class:`ConfigError` otherwise).
        """
        pos = check_array("pos", pos, (None, 3)).copy()
        n = pos.shape[0]
        if n == 0:
            raise ConfigError("pos must hold at least one drone (got shape (0, 3))")
        rpy = np.zeros((n, 3)) if rpy is None else check_array("rpy", rpy, (n, 3))
        vel = np.zeros((n, 3)) if vel is None else check_array("vel", vel, (n, 3)).copy()
        ang_vel = np.zeros((n, 3)) if ang_vel is None else check_array("ang_vel", ang_vel, (n, 3)).copy()
        rpm_arr = check_array("rpm", np.broadcast_to(np.asarray(rpm, dtype=float), (n, 4)), (n, 4)).copy()
        quat = rpy_to_quat(rpy)
        return cls(
            pos=pos,
            quat=quat,
            vel=vel,
            ang_vel=ang_vel,
            rpm=rpm_arr,
            pid_int_rot=np.zeros((n, 3)),
            pid_last_rpy=np.array(rpy, dtype=float),
            contact=np.zeros(n, dtype=bool),
            quat_prev=quat.copy(),  # as PyBullet leaves its link cache when it loads or places a body
        )

    @classmethod
    def stack(cls, states: tuple[SimState, ...] | list[SimState]) -> SimState:
        """One state holding the drones of ``states`` in order (copies): drones are independent, so a batch of
        several states steps in one pass."""
        if not states:
            raise ConfigError("SimState.stack needs at least one state")
        return cls(**{f.name: np.concatenate([getattr(s, f.name) for s in states]) for f in fields(cls)})

    def copy(self) -> SimState:
        """Deep copy of every array (cheap: a few small memcpy's)."""
        return SimState(**{f.name: getattr(self, f.name).copy() for f in fields(self)})

    def reset(self, mask: np.ndarray, other: SimState) -> None:
        """Overwrite the drones selected by the boolean ``mask`` (N,) with the matching rows of ``other``.

        ``other`` holds either N drones (rows taken where ``mask`` is set) or exactly ``mask.sum()`` drones.
        """
        mask = np.asarray(mask)
        if mask.shape != (self.n,) or mask.dtype != bool:
            raise ConfigError(f"reset mask must be a bool array of shape ({self.n},), got {mask.dtype} {mask.shape}")
        k = int(mask.sum())
        if other.n not in (self.n, k):
            raise ConfigError(f"reset source holds {other.n} drones; expected {self.n} or mask.sum()={k}")
        for f in fields(self):
            src = getattr(other, f.name)
            getattr(self, f.name)[mask] = src[mask] if other.n == self.n and k != self.n else src

    def select(self, mask_or_index: np.ndarray) -> SimState:
        """A new state holding the selected drones (copies)."""
        return SimState(**{f.name: getattr(self, f.name)[mask_or_index].copy() for f in fields(self)})

    # ---- views used by tasks and observations ----
    def rot(self) -> np.ndarray:
        """(N, 3, 3) rotation matrices, body to world."""
        return quat_to_rot(self.quat)

    def rpy(self) -> np.ndarray:
        """(N, 3) roll, pitch, yaw, rad."""
        return quat_to_rpy(self.quat)

    def ang_vel_world(self) -> np.ndarray:
        """(N, 3) angular velocity in the world frame (what PyBullet's getBaseVelocity reports), rad/s."""
        return np.einsum("nij,nj->ni", self.rot(), self.ang_vel)

    def kinematics(self) -> np.ndarray:
        """(N, 12) the paper's physical state o_t: [x, y, z, roll, pitch, yaw, vx, vy, vz, wx, wy, wz].

        Angular velocity is world frame, as in gym-pybullet-drones' KIN observation.
        """
        return np.concatenate([self.pos, self.rpy(), self.vel, self.ang_vel_world()], axis=1)

    def finite(self) -> np.ndarray:
        """(N,) bool: every float entry of the drone is finite."""
        ok = np.ones(self.n, dtype=bool)
        for f in fields(self):
            arr = getattr(self, f.name)
            if arr.dtype != bool:
                ok &= np.all(np.isfinite(arr.reshape(self.n, -1)), axis=1)
        return ok
