"""GTSAM's LeggedFixedLagSmoother and LeggedInvariantEKF as outside peers: our use of them is right
(flat floor), and they show the static-foothold assumption on a running belt."""
import gtsam
import numpy as np
import pytest

from drs_smoother.evaluation import groundtruth_at
from drs_smoother.lie import quat_wxyz_to_rotation
from drs_smoother.peers import PEERS, legged_peer
from drs_smoother.sim import SimConfig, simulate


def _run(scenario, kind):
    log = simulate(SimConfig(scenario=scenario, duration_s=5.0, seed=1))[0]
    gt = log.groundtruth
    nav0 = gtsam.NavState(gtsam.Rot3(quat_wxyz_to_rotation(gt.quat_world_base_wxyz[0])),
                          gt.p_world_base[0], gt.v_world_base[0])
    res = legged_peer(log, nav0, np.eye(9) * 1e-4, kind)
    truth = groundtruth_at(gt, res.t)
    dv = np.linalg.norm(res.v - truth.v, axis=1)
    return res, dv, np.linalg.norm(res.p[-1] - truth.p[-1])


@pytest.mark.parametrize("kind", PEERS)
def test_peer_tracks_a_static_floor(kind):
    res, dv, drift = _run("flat", kind)
    assert np.sqrt(np.mean(dv[res.t > 1.0] ** 2)) < 0.08 and drift < 0.1
    assert res.seconds > 0 and len(res.t) > 200


@pytest.mark.parametrize("kind", PEERS)
def test_peer_assumes_stationary_footholds(kind):
    """On the running belt (0.4 m/s) its velocity is off by about the belt speed."""
    res, dv, drift = _run("rocking-treadmill", kind)
    assert 0.3 < np.mean(dv[res.t > 1.0]) < 0.6 and drift > 1.0
