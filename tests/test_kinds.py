"""The measurement-kind registry: the stream enum, the order on equal stamps and the loop's dispatch come
from it, and a kind the package does not have is one module plus one registry line (tests/height_kind.py)."""
import numpy as np
import pytest

import height_kind
from drs_smoother import FilterConfig, OnlineFilter, SimConfig, log_events, send, simulate
from drs_smoother.inekf.events import PRIORITY, Stream
from drs_smoother.inekf.kinds import REGISTRY, MeasurementKinds, imu


@pytest.fixture(scope="module")
def short_log():
    return simulate(SimConfig(scenario="ship", duration_s=3.0, seed=4))[0]


def test_the_enum_and_the_order_come_from_the_registry():
    assert [s.name for s in Stream] == ["CONTACTS", "SURFACE", "FOOT_VELOCITY", "IMU", "KINEMATICS", "CAMERA_POSE",
                                       "FOOT_FORCE"]
    assert [PRIORITY[s] for s in Stream] == [0, 0, 0, 1, 2, 2, 0]
    from drs_smoother.inekf import engine
    assert [entry[0] for entry in engine.DISPATCH] == list(range(len(REGISTRY)))
    assert [entry[1] for entry in engine.DISPATCH] == [False, False, False, True, True, True, False]
    with pytest.raises(TypeError, match="CODE 3, but it is entry 0"):
        MeasurementKinds((imu,))
    with pytest.raises(KeyError, match="no measurement kind 'sonar'"):
        REGISTRY.code("sonar")


def _stream(log, kinds, height_every=None, height_std=0.01, flat_feet=False):
    """The log through an OnlineFilter with these kinds; with height_every, the true base height every that
    many IMU samples (noise of height_std)."""
    f = OnlineFilter(log.metadata.setup(), FilterConfig(estimate_bias=False, flat_feet=flat_feet),
                     robot=log.robot_model(), kinds=kinds)
    rng = np.random.default_rng(5)
    gt = log.groundtruth
    n_imu = 0
    for t, kind, row in zip(*log_events(log, log.joints.t)):
        send(f, log, t, kind, row)
        if kind == int(Stream.IMU):
            n_imu += 1
            if height_every and n_imu % height_every == 0:
                z = np.interp(t, gt.t, gt.p_world_base[:, 2]) + height_std * rng.standard_normal()
                f.add("base_height", t, z, height_std)
    return f


def test_a_new_kind_is_one_module_and_one_registry_line(short_log):
    kinds = REGISTRY.extended(height_kind)
    assert kinds.labels[-1] == "base_height" and kinds.stream.BASE_HEIGHT == 7
    plain, unused = _stream(short_log, REGISTRY), _stream(short_log, kinds)
    # registered but never measured: the same filter
    np.testing.assert_array_equal(plain.estimate().p, unused.estimate().p)
    np.testing.assert_array_equal(plain.estimate().P, unused.estimate().P)
    assert unused.stats.extra == {"updates_height": 0}
    # measured: the height, unobservable from the legs and the IMU (the start is p = 0, the base stands
    # about a metre up), follows the altimeter; the new kind's counters and innovations are in the statistics
    measured = _stream(short_log, kinds, height_every=40)
    z_true = short_log.groundtruth.p_world_base[-1, 2]
    assert abs(plain.estimate().p[0, 2] - z_true) > 0.5
    assert abs(measured.estimate().p[0, 2] - z_true) < 0.03
    n = measured.stats.extra["updates_height"]
    assert n == len(short_log.imu.t) // 40
    nis, _, rows = measured.stats.innovations["base height"]
    assert rows == n and nis > 0
    with pytest.raises(Exception, match="finite and positive std"):
        measured.add("base_height", 10.0, 1.0, 0.0)
    # with the flat foot in the state: its update passes the state's rotations (x.Rf; the loop refuses one that
    # moves the flat foot's column), the height followed as well
    flat = _stream(short_log, kinds, height_every=40, flat_feet=True)
    assert abs(flat.estimate().p[0, 2] - z_true) < 0.03 and flat.stats.extra["updates_height"] == n
