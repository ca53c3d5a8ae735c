"""Batched quaternion and rotation helpers. Quaternions are (x, y, z, w), as in PyBullet.

Everything is written elementwise (no BLAS), so a drone's result does not depend on the batch it is in.
"""

from __future__ import annotations

import numpy as np


def quat_to_rot(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (body to world) of unit quaternions ``q`` (N, 4) -> (N, 3, 3)."""
    x, y, z, w = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    R = np.empty((q.shape[0], 3, 3))
    R[:, 0, 0] = 1.0 - 2.0 * (yy + zz)
    R[:, 0, 1] = 2.0 * (xy - wz)
    R[:, 0, 2] = 2.0 * (xz + wy)
    R[:, 1, 0] = 2.0 * (xy + wz)
    R[:, 1, 1] = 1.0 - 2.0 * (xx + zz)
    R[:, 1, 2] = 2.0 * (yz - wx)
    R[:, 2, 0] = 2.0 * (xz - wy)
    R[:, 2, 1] = 2.0 * (yz + wx)
    R[:, 2, 2] = 1.0 - 2.0 * (xx + yy)
    return R


def quat_to_rpy(q: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw (extrinsic XYZ, as PyBullet's getEulerFromQuaternion) of ``q`` (N, 4) -> (N, 3), rad."""
    x, y, z, w = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    rpy = np.empty((q.shape[0], 3))
    rpy[:, 0] = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    rpy[:, 1] = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    rpy[:, 2] = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return rpy


def rpy_to_quat(rpy: np.ndarray) -> np.ndarray:
    """Quaternions (x, y, z, w) of roll, pitch, yaw angles (N, 3) -> (N, 4); inverse of :func:`quat_to_rpy`."""
    hr, hp, hy = rpy[:, 0] / 2.0, rpy[:, 1] / 2.0, rpy[:, 2] / 2.0
    cr, sr, cp, sp, cy, sy = np.cos(hr), np.sin(hr), np.cos(hp), np.sin(hp), np.cos(hy), np.sin(hy)
    q = np.empty((rpy.shape[0], 4))
    q[:, 0] = sr * cp * cy - cr * sp * sy
    q[:, 1] = cr * sp * cy + sr * cp * sy
    q[:, 2] = cr * cp * sy - sr * sp * cy
    q[:, 3] = cr * cp * cy + sr * sp * sy
    return q


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b of (N, 4) quaternions in (x, y, z, w) order."""
    ax, ay, az, aw = a[:, 0], a[:, 1], a[:, 2], a[:, 3]
    bx, by, bz, bw = b[:, 0], b[:, 1], b[:, 2], b[:, 3]
    out = np.empty_like(a)
    out[:, 0] = aw * bx + bw * ax + ay * bz - az * by
    out[:, 1] = aw * by + bw * ay + az * bx - ax * bz
    out[:, 2] = aw * bz + bw * az + ax * by - ay * bx
    out[:, 3] = aw * bw - ax * bx - ay * by - az * bz
    return out


def integrate_quat(q: np.ndarray, omega_body: np.ndarray, dt: float) -> np.ndarray:
    """Exponential-map update q <- q * exp(omega dt / 2) for body-frame rates ``omega_body`` (N, 3), rad/s.

    Uses the Taylor form of sin(|w| dt/2)/|w| for small rates (as Bullet does), then renormalises.
    """
    speed = np.sqrt(np.sum(omega_body * omega_body, axis=1))  # (N,)
    half = 0.5 * dt
    small = speed < 1e-3
    safe = np.where(small, 1.0, speed)
    scale = np.where(small, half - (dt**3 / 48.0) * speed * speed, np.sin(half * speed) / safe)
    dq = np.empty_like(q)
    dq[:, :3] = omega_body * scale[:, None]
    dq[:, 3] = np.cos(half * speed)
    out = quat_mul(q, dq)
    out /= np.sqrt(np.sum(out * out, axis=1))[:, None]
    return out


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (N, 3) arrays, elementwise (no BLAS)."""
    out = np.empty_like(a)
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


def wrap_angle(x: np.ndarray) -> np.ndarray:
    """Wrap angles to [-pi, pi), rad: ``(x + pi) % (2 pi) - pi``.

    The modulo is only evaluated where ``x + pi`` lies outside [0, 2 pi); inside, it is the identity, so the
    result is bit for bit that of the formula, at a fraction of the cost of numpy's float remainder.
    """
    a = np.add(x, np.pi)
    outside = (a < 0.0) | (a >= 2.0 * np.pi)
    if np.ndim(a) == 0:
        return np.remainder(a, 2.0 * np.pi) - np.pi if outside else a - np.pi
    out = a - np.pi
    if outside.any():
        out[outside] = np.remainder(a[outside], 2.0 * np.pi) - np.pi
    return out
