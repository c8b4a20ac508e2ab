"""Compiled forward kinematics of a tree of 1-DOF joints (numba), extracted from a Pinocchio model.

Pinocchio parses the URDF and stays the reference (tests compare against it); the per-sample
poses and Jacobians run here, so that a log's kinematics and a streaming add_joints cost a few
microseconds instead of a Python round trip per Pinocchio call.

Joint i (parent lambda(i), placement X_i in the parent joint's frame, motion subspace
S_i = [v; w] in its own frame, Pinocchio's order) moves as

    oM_i = oM_lambda(i) X_i Exp(S_i q_i)         (revolute, prismatic, helical: any constant S)

and a frame F on joint i sits at oM_F = oM_i X_F. The LOCAL_WORLD_ALIGNED Jacobian of F's
origin p_F has, for each joint k on the path root -> i, the column

    J_w = R_k w_k,   J_v = R_k v_k + J_w x (p_F - p_k).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .numba_cache import interpreted, njit


@dataclass(frozen=True)
class ChainModel:
    """The arrays of a kinematic tree; joint 0 is the root (universe), joints in topological order."""

    parent: np.ndarray          # (nj,) int64, parent[0] = -1
    R_parent_joint: np.ndarray  # (nj, 3, 3) placement of joint i in its parent joint's frame
    p_parent_joint: np.ndarray  # (nj, 3)
    S_joint: np.ndarray         # (nj, 6) motion subspace [v, w] of joint i in its frame (0 for the root)
    q_index: np.ndarray         # (nj,) int64 column of q (-1 for the root)
    nq: int

    @classmethod
    def from_pinocchio(cls, model) -> "ChainModel":
        nj = model.njoints
        parent = np.array([-1] + [int(model.parents[i]) for i in range(1, nj)], np.int64)
        R = np.array([np.asarray(model.jointPlacements[i].rotation) for i in range(nj)])
        p = np.array([np.asarray(model.jointPlacements[i].translation) for i in range(nj)])
        S = np.zeros((nj, 6))
        q_index = np.full(nj, -1, np.int64)
        for i in range(1, nj):
            joint = model.joints[i]
            data = joint.createData()
            joint.calc(data, np.zeros(joint.nq))
            S[i] = np.asarray(data.S).reshape(6)
            q_index[i] = joint.idx_q
        return cls(parent, R, p, S, q_index, int(model.nq))

    def frame(self, model, frame_id: int) -> tuple[int, np.ndarray, np.ndarray]:
        """(parent joint, R_joint_frame, p_joint_frame) of a Pinocchio frame."""
        f = model.frames[frame_id]
        return int(f.parentJoint), np.asarray(f.placement.rotation).copy(), np.asarray(f.placement.translation).copy()


@njit(cache=True, internal=True, inline="always")
def _exp_twist(v, w, q, R, p):
    """(R, p) = Exp([v, w] q) in SE(3), written into R (3, 3) and p (3,)."""
    x, y, z = w[0] * q, w[1] * q, w[2] * q
    th2 = x * x + y * y + z * z
    th = np.sqrt(th2)
    if th < 1e-6:
        a, b, c = 1.0 - th2 / 6.0, 0.5 - th2 / 24.0, 1.0 / 6.0 - th2 / 120.0
    else:
        a, b, c = np.sin(th) / th, (1.0 - np.cos(th)) / th2, (th - np.sin(th)) / (th2 * th)
    # K = hat(w q), K^2 = (w q)(w q)^T - th^2 I
    K = ((0.0, -z, y), (z, 0.0, -x), (-y, x, 0.0))
    u = (x, y, z)
    vq = (v[0] * q, v[1] * q, v[2] * q)
    for i in range(3):
        acc = 0.0
        for j in range(3):
            K2 = u[i] * u[j] - (th2 if i == j else 0.0)
            eye = 1.0 if i == j else 0.0
            R[i, j] = eye + a * K[i][j] + b * K2
            acc += (eye + b * K[i][j] + c * K2) * vq[j]
        p[i] = acc


@njit(cache=True, internal=True, inline="always")
def _compose(Ra, pa, Rb, pb, R, p):
    """(R, p) = (Ra, pa) (Rb, pb), into R and p (distinct from the inputs)."""
    for i in range(3):
        acc = pa[i]
        for j in range(3):
            acc += Ra[i, j] * pb[j]
            s = 0.0
            for k in range(3):
                s += Ra[i, k] * Rb[k, j]
            R[i, j] = s
        p[i] = acc


if interpreted():       # the interpreted core (numba_cache.interpret_uncompiled): NumPy's products, not loops
    def _compose(Ra, pa, Rb, pb, R, p):     # noqa: F811
        R[:] = Ra @ Rb
        p[:] = pa + Ra @ pb


@njit(cache=True, internal=True)
def _joint_poses(q, parent, R_pj, p_pj, S, q_index, Ro, po, Rx, px, Rm, pm):
    """World (root) poses of all joints into Ro (nj, 3, 3), po (nj, 3); Rx, px, Rm, pm: work arrays."""
    Ro[0] = R_pj[0]
    po[0] = p_pj[0]
    for i in range(1, parent.shape[0]):
        _compose(Ro[parent[i]], po[parent[i]], R_pj[i], p_pj[i], Rx, px)
        _exp_twist(S[i, :3], S[i, 3:], q[q_index[i]], Rm, pm)
        _compose(Rx, px, Rm, pm, Ro[i], po[i])


@njit(cache=True, internal=True)
def _frame_jacobian(joint, p_frame, Ro, po, parent, S, q_index, J):
    """J (6, nq) = LOCAL_WORLD_ALIGNED Jacobian [J_v; J_w] of a point p_frame on joint `joint`."""
    J[:] = 0.0
    k = joint
    while k > 0:
        c = q_index[k]
        w0 = Ro[k, 0, 0] * S[k, 3] + Ro[k, 0, 1] * S[k, 4] + Ro[k, 0, 2] * S[k, 5]
        w1 = Ro[k, 1, 0] * S[k, 3] + Ro[k, 1, 1] * S[k, 4] + Ro[k, 1, 2] * S[k, 5]
        w2 = Ro[k, 2, 0] * S[k, 3] + Ro[k, 2, 1] * S[k, 4] + Ro[k, 2, 2] * S[k, 5]
        r0, r1, r2 = p_frame[0] - po[k, 0], p_frame[1] - po[k, 1], p_frame[2] - po[k, 2]
        for i in range(3):
            J[i, c] = Ro[k, i, 0] * S[k, 0] + Ro[k, i, 1] * S[k, 1] + Ro[k, i, 2] * S[k, 2]
        J[0, c] += w1 * r2 - w2 * r1
        J[1, c] += w2 * r0 - w0 * r2
        J[2, c] += w0 * r1 - w1 * r0
        J[3, c], J[4, c], J[5, c] = w0, w1, w2
        k = parent[k]


@njit(cache=True, internal=True, inline="always")
def _sole_sample(q, parent, R_pj, p_pj, S, q_index, imu_joint, R_j_imu, p_j_imu, sole_joint, R_j_sole, p_j_sole,
                 work, p_out, R_out, Jp, Jr):
    """One joint vector q: p_imu_sole (F, 3), R_imu_sole (F, 3, 3), J_pos and J_rot (F, 3, nq) into the
    given arrays (the formulas of robot.py's docstring); work: _work's arrays. Inlined: called, it counted
    references to the 13 arrays at each sample (a fifth of a joints reading's kinematics in the streaming filter)."""
    Ro, po, Rx, px, Rm, pm, Ri, pi, Rs, ps, Ji, Js, dp = work
    nq = Ji.shape[1]
    _joint_poses(q, parent, R_pj, p_pj, S, q_index, Ro, po, Rx, px, Rm, pm)
    _compose(Ro[imu_joint], po[imu_joint], R_j_imu, p_j_imu, Ri, pi)
    _frame_jacobian(imu_joint, pi, Ro, po, parent, S, q_index, Ji)
    for f in range(sole_joint.shape[0]):
        jf = sole_joint[f]
        _compose(Ro[jf], po[jf], R_j_sole[f], p_j_sole[f], Rs, ps)
        _frame_jacobian(jf, ps, Ro, po, parent, S, q_index, Js)
        for i in range(3):
            dp[i] = ps[i] - pi[i]
        for i in range(3):
            p_out[f, i] = Ri[0, i] * dp[0] + Ri[1, i] * dp[1] + Ri[2, i] * dp[2]
            for j in range(3):
                R_out[f, i, j] = Ri[0, i] * Rs[0, j] + Ri[1, i] * Rs[1, j] + Ri[2, i] * Rs[2, j]
        for c in range(nq):
            # R_i^T (Jv_s - Jv_i + (p_s - p_i) x Jw_i) and R_i^T (Jw_s - Jw_i)
            a0 = Js[0, c] - Ji[0, c] + dp[1] * Ji[5, c] - dp[2] * Ji[4, c]
            a1 = Js[1, c] - Ji[1, c] + dp[2] * Ji[3, c] - dp[0] * Ji[5, c]
            a2 = Js[2, c] - Ji[2, c] + dp[0] * Ji[4, c] - dp[1] * Ji[3, c]
            b0, b1, b2 = Js[3, c] - Ji[3, c], Js[4, c] - Ji[4, c], Js[5, c] - Ji[5, c]
            for i in range(3):
                Jp[f, i, c] = Ri[0, i] * a0 + Ri[1, i] * a1 + Ri[2, i] * a2
                Jr[f, i, c] = Ri[0, i] * b0 + Ri[1, i] * b1 + Ri[2, i] * b2


@njit(cache=True)
def _work(nj, nq):
    """_sole_sample's work arrays, views of one allocation (it runs at every joints reading)."""
    buf = np.empty(12 * nj + 51 + 12 * nq)
    a, b, c = 9 * nj, 12 * nj, 12 * nj + 48           # (nj, 3, 3), (nj, 3), four (3, 3) and (3,), two (6, nq), (3,)
    return (buf[0:a].reshape((nj, 3, 3)), buf[a:b].reshape((nj, 3)),
            buf[b:b + 9].reshape((3, 3)), buf[b + 9:b + 12], buf[b + 12:b + 21].reshape((3, 3)), buf[b + 21:b + 24],
            buf[b + 24:b + 33].reshape((3, 3)), buf[b + 33:b + 36], buf[b + 36:b + 45].reshape((3, 3)),
            buf[b + 45:b + 48], buf[c:c + 6 * nq].reshape((6, nq)), buf[c + 6 * nq:c + 12 * nq].reshape((6, nq)),
            buf[c + 12 * nq:c + 12 * nq + 3])


@njit(cache=True, opt=3)
def sole_kinematics_batch(Q, parent, R_pj, p_pj, S, q_index, imu_joint, R_j_imu, p_j_imu, sole_joint, R_j_sole,
                          p_j_sole):
    """For joint vectors Q (N, nq): p_imu_sole (N, F, 3), R_imu_sole (N, F, 3, 3), J_pos and J_rot (N, F, 3, nq)."""
    N, nq = Q.shape
    F = sole_joint.shape[0]
    p_out, R_out = np.empty((N, F, 3)), np.empty((N, F, 3, 3))
    Jp, Jr = np.empty((N, F, 3, nq)), np.empty((N, F, 3, nq))
    work = _work(parent.shape[0], nq)
    for n in range(N):
        _sole_sample(Q[n], parent, R_pj, p_pj, S, q_index, imu_joint, R_j_imu, p_j_imu, sole_joint, R_j_sole,
                     p_j_sole, work, p_out[n], R_out[n], Jp[n], Jr[n])
    return p_out, R_out, Jp, Jr


@njit(cache=True, opt=3)
def sole_measurements_batch(Q, parent, R_pj, p_pj, S, q_index, imu_joint, R_j_imu, p_j_imu, sole_joint, R_j_sole,
                            p_j_sole, var_q):
    """What the estimators take of each joints reading Q (N, nq), without keeping J_rot: p_imu_sole (N, F, 3),
    the sole normals R_imu_sole e3 (N, F, 3), the encoder-noise covariances var_q J J^T of the position and
    rotation (N, F, 3, 3), J_pos (N, F, 3, nq) and R_imu_sole (N, F, 3, 3)."""
    N, nq = Q.shape
    F = sole_joint.shape[0]
    p_out, n_out = np.empty((N, F, 3)), np.empty((N, F, 3))
    cov_p, cov_r = np.empty((N, F, 3, 3)), np.empty((N, F, 3, 3))
    Jp, R_out = np.empty((N, F, 3, nq)), np.empty((N, F, 3, 3))
    # (the first row typed, not the literal 0: one compilation for this call and the stream's)
    sole_measurements_into(Q, parent, R_pj, p_pj, S, q_index, imu_joint, R_j_imu, p_j_imu, sole_joint, R_j_sole,
                           p_j_sole, var_q, np.int64(0), p_out, n_out, cov_p, cov_r, Jp, R_out)
    return p_out, n_out, cov_p, cov_r, Jp, R_out


def kept_work(n_joints: int, n_feet: int, nq: int) -> tuple:
    """(sole_measurements_rows' work arrays, J_rot's room (F, 3, nq)) for a chain of n_joints joints, made once by a
    caller that computes reading after reading."""
    return _work(n_joints, nq), np.empty((n_feet, 3, nq))


@njit(cache=True, internal=True, opt=3)
def sole_measurements_into(Q, parent, R_pj, p_pj, S, q_index, imu_joint, R_j_imu, p_j_imu, sole_joint, R_j_sole,
                           p_j_sole, var_q, row0, p_out, n_out, cov_p, cov_r, Jp, R_out):
    """sole_measurements_batch's arrays of Q (N, nq) into rows row0 .. row0 + N of the given ones (the streaming
    filter's buffers)."""
    sole_measurements_rows(Q, parent, R_pj, p_pj, S, q_index, imu_joint, R_j_imu, p_j_imu, sole_joint, R_j_sole, p_j_sole,
                       var_q, row0, p_out, n_out, cov_p, cov_r, Jp, R_out, _work(parent.shape[0], Q.shape[1]),
                       np.empty((sole_joint.shape[0], 3, Q.shape[1])))


@njit(cache=True, internal=True, opt=3)
def sole_measurements_rows(Q, parent, R_pj, p_pj, S, q_index, imu_joint, R_j_imu, p_j_imu, sole_joint, R_j_sole,
                       p_j_sole, var_q, row0, p_out, n_out, cov_p, cov_r, Jp, R_out, work, Jr):
    """sole_measurements_into with its work arrays (_work) and J_rot's room (F, 3, nq) given."""
    N, nq = Q.shape
    F = sole_joint.shape[0]
    for k in range(N):
        n = row0 + k
        _sole_sample(Q[k], parent, R_pj, p_pj, S, q_index, imu_joint, R_j_imu, p_j_imu, sole_joint, R_j_sole,
                     p_j_sole, work, p_out[n], R_out[n], Jp[n], Jr)
        R1 = R_out[n]
        for f in range(F):
            for i in range(3):
                n_out[n, f, i] = R1[f, i, 2]
                for j in range(3):
                    a = b = 0.0
                    for c in range(nq):
                        a += Jp[n, f, i, c] * Jp[n, f, j, c]
                        b += Jr[f, i, c] * Jr[f, j, c]
                    cov_p[n, f, i, j], cov_r[n, f, i, j] = var_q * a, var_q * b
