"""`--rerun OUT.rrd`: a run as a Rerun recording (the optional rerun-sdk package).

Entities on the timeline "time" (s, the log's clock): world/estimate/base (the estimated base pose,
with axes), world/estimate/support (the support contact point) and world/estimate/feet (the soles
by leg kinematics from the estimated base), world/truth/base and
world/truth/feet (with groundtruth.csv, groundtruth_feet.csv), world/surface (surface.csv's pose,
a deck-sized plate), the estimated and true paths as line strips, and plots/ (velocity and
yaw, estimated and true). World frame, z up.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .errors import DrsError
from .estimates import Estimate
from .evaluation import euler_zyx
from .lie import quat_wxyz_to_rotation
from .streams import WalkingLog

TIMELINE = "time"
SURFACE_PLATE_M = (4.0, 4.0, 0.01)
PATH_POINTS = 5000            # line-strip vertices (evenly thinned)


def require_rerun():
    """The rerun module, or one line on how to install it."""
    try:
        import rerun
    except ImportError:
        raise DrsError("--rerun: needs the rerun-sdk package (pip install 'drs-smoother[rerun]')") from None
    return rerun


def write_rrd(path: str | Path, log: WalkingLog, est: Estimate, name: str, truth=None) -> Path:
    """Write the recording of one estimate of `log`: truth (a logs.GroundTruth in the estimate's frame; by
    default the log's groundtruth.csv) drawn when there is one; the feet from the log's kinematics at the
    estimated base pose."""
    from .atomic import atomic_path
    rr = require_rerun()
    path = Path(path)
    with atomic_path(path) as tmp:
        rec = rr.RecordingStream(application_id="drs-smoother", recording_id=f"{name}-{path.stem}")
        rec.save(str(tmp))
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        _pose(rec, rr, "world/estimate/base", est.t, est.p_world_base, est.quat_world_base_wxyz)
        rec.log("world/estimate/base", rr.TransformAxes3D(0.3), static=True)
        _path(rec, rr, "world/estimate/path", est.p_world_base, (31, 119, 180))
        if est.d_world is not None:
            ok = np.isfinite(est.d_world).all(axis=1)
            rec.send_columns("world/estimate/support", indexes=[rr.TimeColumn(TIMELINE, duration=est.t[ok])],
                             columns=rr.Points3D.columns(positions=est.d_world[ok]))
        _scalars(rec, rr, "plots/speed/estimate", est.t, np.linalg.norm(est.v_world_base, axis=1))
        _scalars(rec, rr, "plots/yaw_deg/estimate", est.t,
                 np.degrees(euler_zyx(quat_wxyz_to_rotation(est.quat_world_base_wxyz))[:, 2]))
        feet = feet_world(log, est)
        if feet is not None:
            t_kin, p_feet = feet
            rec.send_columns("world/estimate/feet", indexes=[rr.TimeColumn(TIMELINE, duration=t_kin)],
                             columns=rr.Points3D.columns(positions=p_feet.reshape(-1, 3)).partition(
                                 [p_feet.shape[1]] * len(t_kin)))
        gt = log.groundtruth if truth is None else truth
        if gt is not None:
            _pose(rec, rr, "world/truth/base", gt.t, gt.p_world_base, gt.quat_world_base_wxyz)
            rec.log("world/truth/base", rr.TransformAxes3D(0.2), static=True)
            _path(rec, rr, "world/truth/path", gt.p_world_base, (40, 40, 40))
            _scalars(rec, rr, "plots/speed/truth", gt.t, np.linalg.norm(gt.v_world_base, axis=1))
            _scalars(rec, rr, "plots/yaw_deg/truth", gt.t,
                     np.degrees(euler_zyx(quat_wxyz_to_rotation(gt.quat_world_base_wxyz))[:, 2]))
        if log.groundtruth_feet is not None and truth is None:
            f = log.groundtruth_feet
            rec.send_columns("world/truth/feet", indexes=[rr.TimeColumn(TIMELINE, duration=f.t)],
                             columns=rr.Points3D.columns(positions=f.p_world_sole.reshape(-1, 3)).partition(
                                 [f.p_world_sole.shape[1]] * len(f.t)))
        if log.surface is not None:
            s = log.surface
            _pose(rec, rr, "world/surface", s.t, s.p_world_surface, s.quat_world_surface_wxyz)
            rec.log("world/surface/plate", rr.Boxes3D(half_sizes=[0.5 * np.array(SURFACE_PLATE_M)],
                                                      centers=[[0.0, 0.0, -0.5 * SURFACE_PLATE_M[2]]],
                                                      colors=[(150, 150, 150, 120)]), static=True)
        rec.flush()
        rec.disconnect()
    return path


def feet_world(log: WalkingLog, est: Estimate):
    """(t, (J, F, 3)) the soles in the world at the kinematics samples inside the estimate's span: the
    log's leg kinematics at the latest estimated base pose (None without joints.csv or feet.csv)."""
    from .inekf.inputs import kinematics_from_log
    if log.joints is None and log.feet is None:
        return None
    kin = kinematics_from_log(log, 0.0, 0.0)
    keep = (kin.t >= est.t[0]) & (kin.t <= est.t[-1])
    if not keep.any():
        return None
    i = np.clip(np.searchsorted(est.t, kin.t[keep], side="right") - 1, 0, len(est.t) - 1)
    R = est.R_world_base[i]
    return kin.t[keep], np.einsum("jab,jfb->jfa", R, kin.p_base_sole[keep]) + est.p_world_base[i][:, None, :]


def _pose(rec, rr, entity, t, p, q_wxyz) -> None:
    rec.send_columns(entity, indexes=[rr.TimeColumn(TIMELINE, duration=t)],
                     columns=rr.Transform3D.columns(translation=p, quaternion=q_wxyz[:, [1, 2, 3, 0]]))


def _path(rec, rr, entity, p, color) -> None:
    from .report import thin_indices
    i = thin_indices(len(p), PATH_POINTS)
    rec.log(entity, rr.LineStrips3D([p[i]], colors=[color], radii=[0.005]), static=True)


def _scalars(rec, rr, entity, t, y) -> None:
    rec.send_columns(entity, indexes=[rr.TimeColumn(TIMELINE, duration=t)], columns=rr.Scalars.columns(scalars=y))
