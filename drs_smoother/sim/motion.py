"""Analytic rigid motions: pose, twist and acceleration in closed form.

A scalar `Signal` is offset + slope t + sum of sinusoids, with exact first
and second derivatives. A rotation is a product of elementary rotations
R(t) = Exp(a_1(t) e_1) Exp(a_2(t) e_2) ...; its angular velocity and
acceleration, in the parent frame, follow the recurrence (P_i the product of
the first i factors, u_i = P_{i-1} e_i):

    w_i = w_{i-1} + u_i a_i'            alpha_i = alpha_{i-1} + (w_{i-1} x u_i) a_i' + u_i a_i''

`compose` chains a child motion onto a parent motion (the usual transport
theorem), which is how the base's world motion is built from the surface's.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..lie import so3_exp


@dataclass(frozen=True)
class Signal:
    """offset + slope t + sum_k amp_k sin(omega_k t + phase_k); units of the quantity it drives."""

    offset: float = 0.0
    slope: float = 0.0
    sines: tuple[tuple[float, float, float], ...] = ()  # (amplitude, omega rad/s, phase rad)

    def evaluate(self, t: np.ndarray):
        """(value, first derivative, second derivative) at times t."""
        t = np.asarray(t, dtype=float)
        x = self.offset + self.slope * t
        dx = np.full_like(t, self.slope)
        ddx = np.zeros_like(t)
        for amp, om, ph in self.sines:
            s, c = np.sin(om * t + ph), np.cos(om * t + ph)
            x = x + amp * s
            dx = dx + amp * om * c
            ddx = ddx - amp * om * om * s
        return x, dx, ddx


@dataclass(frozen=True)
class MotionState:
    """Pose of a frame in its parent with the parent-frame twist and acceleration (leading axis: time)."""

    R: np.ndarray      # (N, 3, 3) orientation
    p: np.ndarray      # (N, 3) origin position (m)
    w: np.ndarray      # (N, 3) angular velocity (rad/s), parent frame
    v: np.ndarray      # (N, 3) origin velocity (m/s), parent frame
    alpha: np.ndarray  # (N, 3) angular acceleration (rad/s^2), parent frame
    a: np.ndarray      # (N, 3) origin acceleration (m/s^2), parent frame


@dataclass(frozen=True)
class RigidMotion:
    """R(t) = prod Exp(angle_i(t) axis_i); p(t) = (x(t), y(t), z(t)) + R(t) offset: the rotations turn
    about the point (x, y, z), which the frame's origin sits `offset` away from."""

    rotations: tuple[tuple[tuple[float, float, float], Signal], ...] = ()
    translation: tuple[Signal, Signal, Signal] = (Signal(), Signal(), Signal())
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)   # the frame's origin in the rotating frame (m)
    # a constant turn of the whole motion about the world's vertical (rad): the same surface placed at another
    # heading (gravity along z: an IMU on it reads the same)
    heading_rad: float = 0.0

    def state(self, t: np.ndarray) -> MotionState:
        s = self._state(t)
        if self.heading_rad == 0.0:
            return s
        Rz = so3_exp(np.array([0.0, 0.0, self.heading_rad]))
        turn = lambda x: x @ Rz.T      # noqa: E731  (N, 3) world vectors
        return MotionState(Rz @ s.R, turn(s.p), turn(s.w), turn(s.v), turn(s.alpha), turn(s.a))

    def _state(self, t: np.ndarray) -> MotionState:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        n = len(t)
        P = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
        w = np.zeros((n, 3))
        alpha = np.zeros((n, 3))
        for axis, sig in self.rotations:
            e = np.asarray(axis, dtype=float)
            e = e / np.linalg.norm(e)
            ang, dang, ddang = sig.evaluate(t)
            u = P @ e
            alpha = alpha + np.cross(w, u) * dang[:, None] + u * ddang[:, None]
            w = w + u * dang[:, None]
            P = P @ so3_exp(ang[:, None] * e)
        vals = [s.evaluate(t) for s in self.translation]
        p = np.stack([v[0] for v in vals], axis=1)
        v = np.stack([v[1] for v in vals], axis=1)
        a = np.stack([v[2] for v in vals], axis=1)
        pivot = MotionState(P, p, w, v, alpha, a)
        if not any(self.offset):
            return pivot
        zero = np.zeros((n, 3))
        fixed = MotionState(np.broadcast_to(np.eye(3), (n, 3, 3)).copy(), np.broadcast_to(self.offset, (n, 3)).copy(),
                            zero, zero, zero, zero)
        return compose(pivot, fixed)


def compose(parent: MotionState, child: MotionState) -> MotionState:
    """Motion of a child frame in the grandparent frame from parent-in-grandparent and child-in-parent."""
    RA = parent.R
    r = np.einsum("nij,nj->ni", RA, child.p)
    RvB = np.einsum("nij,nj->ni", RA, child.v)
    RwB = np.einsum("nij,nj->ni", RA, child.w)
    wA = parent.w
    return MotionState(
        R=RA @ child.R,
        p=parent.p + r,
        w=wA + RwB,
        v=parent.v + np.cross(wA, r) + RvB,
        alpha=parent.alpha + np.cross(wA, RwB) + np.einsum("nij,nj->ni", RA, child.alpha),
        a=(parent.a + np.cross(parent.alpha, r) + np.cross(wA, np.cross(wA, r)) + 2 * np.cross(wA, RvB)
           + np.einsum("nij,nj->ni", RA, child.a)),
    )


def point_velocity(parent: MotionState, r_parent_point: np.ndarray, v_in_parent: np.ndarray | None = None):
    """World velocity of a point at parent-frame coordinates r (N, 3) moving at v_in_parent (N, 3) in the parent."""
    r = np.einsum("nij,nj->ni", parent.R, r_parent_point)
    v = parent.v + np.cross(parent.w, r)
    if v_in_parent is not None:
        v = v + np.einsum("nij,nj->ni", parent.R, v_in_parent)
    return v
