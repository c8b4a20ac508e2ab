"""The streaming API: same estimates as the log path, buffered out-of-order arrivals, late rejection,
a stream that stops, and `drs-smoother replay`."""
import numpy as np
import pytest

from drs_smoother.cli import main
from drs_smoother.inekf import FilterConfig, OnlineFilter, run_filter
from drs_smoother.inekf.config import default_initial_state
from drs_smoother.inekf.filter import log_events, send
from drs_smoother.inekf.events import CONTACTS, IMU, KINEMATICS, SURFACE
from drs_smoother.inekf.loop_args import args_type
from drs_smoother.logs import write_log
from drs_smoother.sim import SimConfig, simulate
from drs_smoother.smoother.fixed_lag import OnlineFixedLag, smooth_fixed_lag
from drs_smoother.smoother.graph import SmootherConfig


@pytest.fixture(scope="module")
def log():
    return simulate(SimConfig(duration_s=4.0, seed=5))[0].without_groundtruth()


def _measurements(log):
    """[(t, kind, row)] of the log in time order (the order a robot would deliver them)."""
    times, kinds, rows = log_events(log, log.joints.t)
    return list(zip(times.tolist(), kinds.tolist(), rows.tolist()))


def _send(est, log, t, kind, r):
    """One measurement to an OnlineFilter or OnlineFixedLag, joints through add_joints (kinematics online)."""
    send(est if isinstance(est, OnlineFilter) else est.filter, log, t, kind, r)


class _Trace:
    """Records the filter's state after each IMU sample (a recorder, as the log runner uses)."""

    def __init__(self):
        self.t, self.p, self.v, self.P = [], [], [], []

    def imu(self, i, t, f):
        est = f.estimate()
        self.t.append(t)
        self.p.append(est.p[0].copy())
        self.v.append(est.v[0].copy())
        self.P.append(est.P[0].copy())

    def kinematics(self, j, t, f):
        pass


@pytest.mark.parametrize("contacts", ["support", "all"])
def test_streaming_filter_gives_the_log_path_estimates(log, contacts):
    """The same estimates as the log runner's, also with a contact column per foot (d and P replaced by the loop at
    every touchdown and lift-off: the streaming filter reads them back, LoopArgs.d_and_P)."""
    cfg = FilterConfig(contacts=contacts)
    ref = run_filter(log, cfg)
    f = OnlineFilter(log.metadata, cfg, robot=log.robot_model())
    seen = []
    for t, kind, r in _measurements(log):
        _send(f, log, t, kind, r)
        if kind == IMU and f.state is not None:
            est = f.estimate()
            seen.append((est.t, est.p[0].copy(), est.R[0].copy()))
    f.flush()
    # after the initialisation window every IMU sample's estimate is available as soon as it arrives
    t_seen = np.array([s[0] for s in seen])
    i = np.searchsorted(ref.t, t_seen)
    assert len(seen) > 0.7 * len(ref.t)
    np.testing.assert_allclose(np.array([s[1] for s in seen]), ref.p[0, i], atol=1e-9)
    np.testing.assert_allclose(np.array([s[2] for s in seen]), ref.R[0, i], atol=1e-9)
    final = f.estimate()
    np.testing.assert_allclose(final.p[0], ref.p[0, -1], atol=1e-9)
    np.testing.assert_allclose(final.std_world[0], ref.std_world[0, -1], rtol=1e-7, atol=1e-12)


def test_the_kept_loop_arguments_are_the_histories_and_the_states_own(log, monkeypatch):
    """The streaming filter keeps the loop's arguments (loop_args.LoopArgs) until a buffer is made or replaced or
    d and P change: at every loop call of a stream (IMU compaction, batches with and without kinematics, growing
    buffers, contact changes) they hold the very arrays and flags its histories and its state give then."""
    calls = []
    kept = OnlineFilter._loop_args

    def checked(self, out):
        args, key = kept(self, out)
        assert key == args_type(args)
        d, P, _, _, streams, outputs = args.fields()
        fresh = tuple(h.arrays() for h in self.histories)
        for mine, theirs in zip(streams, fresh):
            for a, b in zip(mine, theirs):
                # (the zeros' test last: a buffer's unset rows hold whatever memory held, NaNs among it)
                assert a is b or (isinstance(a, bool) and a == b) or (
                    isinstance(a, np.ndarray) and a.shape == b.shape and not a.any() and not b.any())
        assert d is self._state.d and P is self._state.P
        assert all(a is b for a, b in zip(outputs, out.loop()))
        calls.append(1)
        return args, key

    monkeypatch.setattr(OnlineFilter, "_loop_args", checked)
    f = OnlineFilter(log.metadata, FilterConfig(), robot=log.robot_model())
    for t, kind, r in _measurements(log):
        _send(f, log, t, kind, r)
        if kind == IMU:
            f.estimate()
    f.flush()
    assert len(calls) > 1000
    assert len(f._args) <= 2               # (one per scratch outputs)


def test_shuffled_arrivals_within_the_tolerance_give_the_same_result(log):
    cfg = FilterConfig()
    init = default_initial_state(log, cfg, False)
    tol = 0.01
    rng = np.random.default_rng(0)
    ms = _measurements(log)
    arrival = np.array([t for t, _, _ in ms]) + rng.uniform(0, 0.999 * tol, len(ms))
    shuffled = [ms[k] for k in np.argsort(arrival, kind="stable")]
    assert shuffled != ms                                     # really out of order
    traces = []
    for stream, tolerance in ((ms, 0.0), (shuffled, tol)):
        tr = _Trace()
        f = OnlineFilter(log.metadata, cfg, init, robot=log.robot_model(), tolerance_s=tolerance, recorder=tr)
        for t, kind, r in stream:
            _send(f, log, t, kind, r)
        f.flush()
        assert f.stats.late_rejected_total == 0
        traces.append(tr)
    a, b = traces
    np.testing.assert_array_equal(a.t, b.t)
    np.testing.assert_allclose(np.array(b.p), np.array(a.p), atol=1e-12)
    np.testing.assert_allclose(np.array(b.P), np.array(a.P), atol=1e-15)


def test_a_buffered_measurement_keeps_its_values_when_the_caller_reuses_its_arrays(log):
    """A robot fills the same arrays with every reading: a measurement waiting within the tolerance keeps its own."""
    cfg = FilterConfig()
    init = default_initial_state(log, cfg, False)
    gyro, accel, flags = np.empty(3), np.empty(3), np.empty(len(log.metadata.foot_names), bool)
    ends = []
    for reuse in (False, True):
        f = OnlineFilter(log.metadata, cfg, init, robot=log.robot_model(), tolerance_s=0.01)
        for t, kind, r in _measurements(log):
            if reuse and kind == IMU:
                gyro[:], accel[:] = log.imu.gyro_base[r], log.imu.accel_base[r]
                f.add_imu(t, gyro, accel)
            elif reuse and kind == CONTACTS:
                flags[:] = log.contacts.in_contact[r]
                f.add_contacts(t, flags)
            else:
                _send(f, log, t, kind, r)
        f.flush()
        ends.append(f.estimate())
    np.testing.assert_array_equal(ends[1].p, ends[0].p)
    np.testing.assert_array_equal(ends[1].P, ends[0].P)


def test_a_measurement_later_than_the_tolerance_is_rejected_and_reported(log):
    cfg = FilterConfig()
    init = default_initial_state(log, cfg, False)
    ms = _measurements(log)
    late = next(k for k, (t, kind, _) in enumerate(ms) if kind == KINEMATICS and t > 2.0)
    delayed = ms[:late] + ms[late + 1:late + 60] + [ms[late]] + ms[late + 60:]   # ~20 ms late, tolerance 5 ms
    without = ms[:late] + ms[late + 1:]
    out = []
    for stream in (delayed, without):
        f = OnlineFilter(log.metadata, cfg, init, robot=log.robot_model(), tolerance_s=0.005)
        for t, kind, r in stream:
            _send(f, log, t, kind, r)
        f.flush()
        out.append(f)
    f_late, f_ref = out
    assert f_late.stats.late_rejected == {"kinematics": 1} and not f_ref.stats.late_rejected
    assert "kinematics: measurement at t = " in f_late.warnings[0] and "rejected" in f_late.warnings[0]
    np.testing.assert_array_equal(f_late.estimate().p, f_ref.estimate().p)     # not applied, not reordered


def test_a_stream_that_stops_leaves_a_growing_covariance(log):
    f = OnlineFilter(log.metadata, FilterConfig(), robot=log.robot_model())
    for t, kind, r in _measurements(log):
        if t > 2.0 and kind != IMU:
            continue                                  # legs and contact sensors unplugged at 2 s
        _send(f, log, t, kind, r)
        if kind == IMU and abs(t - 2.0) < 1e-3:
            std_at_2 = f.estimate().std_world[0].copy()
    std_end = f.estimate().std_world[0]
    assert np.all(std_end[3:9] > 2 * std_at_2[3:9])          # velocity and position
    # and the IMU stops too: asked later, the filter predicts with the held sample
    later = f.estimate(f.t_cur + 1.0)
    assert later.t == pytest.approx(f.t_cur + 1.0)
    assert np.all(later.std_world[0][6:9] > std_end[6:9])


def test_streaming_fixed_lag_gives_the_log_path_estimates(log):
    cfg = SmootherConfig(keyframe_hz=25.0)
    init = default_initial_state(log, cfg.filter, False)
    ref = smooth_fixed_lag(log, cfg, 1.0, init, covariances=False)
    fl = OnlineFixedLag(log.metadata, cfg, 1.0, init, robot=log.robot_model(), covariances=None)
    for t, kind, r in _measurements(log):
        _send(fl, log, t, kind, r)
    fl.flush()
    assert len(fl.keyframes) == len(ref.t)
    np.testing.assert_allclose([k.t for k in fl.keyframes], ref.t)
    np.testing.assert_allclose(np.array([k.p for k in fl.keyframes]), ref.p, atol=1e-9)
    # each keyframe's estimate was there one IMU sample (event) or half a period (grid) after its time
    assert fl.estimate().t == ref.t[-1]


def test_replay_command_prints_the_latency_table(tmp_path, log, capsys):
    write_log(log, tmp_path / "log")
    assert main(["replay", str(tmp_path / "log"), "--speed", "0"]) == 0
    out = capsys.readouterr().out
    assert "imu" in out and "p99 [ms]" in out and "late measurements rejected: 0" in out
    assert main(["replay", str(tmp_path / "log"), "--estimator", "fixed-lag", "--speed", "0", "--json"]) == 0
    import json
    rep = json.loads(capsys.readouterr().out)
    assert rep["keyframes"]["n"] > 50
    n_all = len(log.imu.t) + len(log.joints.t) + len(log.contacts.t) + len(log.surface.t) + len(log.foot_velocity.t)
    assert rep["warmup_n"] + rep["streams"]["all"]["n"] == n_all           # every measurement timed


def test_replay_in_real_time_keeps_pace(tmp_path):
    short = simulate(SimConfig(duration_s=2.0, seed=6))[0].without_groundtruth()
    from drs_smoother.replay import replay
    rep = replay(short, "filter", speed=1.0)
    assert rep.log_s == pytest.approx(2.0, abs=0.01)
    # paced by the log's time stamps: never faster than real time (how much slower depends on the
    # machine's load; the latency figures are benchmarks, scripts/bench_latency.py, not tests)
    assert rep.wall_s >= 0.98 * rep.log_s
    n = sum(len(x.t) for x in (short.imu, short.joints, short.contacts, short.surface, short.foot_velocity))
    assert rep.warmup_n + rep.streams["all"].n == n and rep.warmup_s >= 1.0     # the 1 s initialisation


def test_bad_replay_flags(tmp_path, log, capsys):
    write_log(log, tmp_path / "log")
    with pytest.raises(SystemExit) as exc:
        main(["replay", str(tmp_path / "log"), "--estimator", "ukf"])
    assert exc.value.code == 2 and "--estimator" in capsys.readouterr().err
    assert main(["replay", str(tmp_path / "nowhere")]) == 1
    assert "log folder not found" in capsys.readouterr().err


def test_surface_history_is_causal_and_exact_for_a_constant_twist():
    from drs_smoother.inekf.histories import SurfaceHistory
    from drs_smoother.lie import rotation_to_quat_wxyz, so3_exp
    w, v = np.array([0.1, -0.2, 0.3]), np.array([0.5, 0.0, -0.1])
    h = SurfaceHistory(np.array([0, 0, -9.81]))
    for t in (0.0, 0.5):
        h.append(t, v * t, rotation_to_quat_wxyz(so3_exp(w * t)), v, w)
    R, p, _, _ = h.at(0.8)                                   # extrapolated with the twist
    np.testing.assert_allclose(R, so3_exp(w * 0.8), atol=1e-12)
    np.testing.assert_allclose(p, v * 0.8, atol=1e-12)
    before = h.at(0.3)[0].copy()
    h.append(1.0, np.zeros(3), [1.0, 0, 0, 0], np.zeros(3), np.zeros(3))   # a later, different sample
    np.testing.assert_array_equal(h.at(0.3)[0], before)         # changes nothing earlier
    level = SurfaceHistory(np.array([0, 0, -9.81]))
    rng = np.random.default_rng(0)
    for t in np.arange(0, 1, 0.01):
        q = rotation_to_quat_wxyz(so3_exp(rng.normal(size=3) * 1e-4))   # a level floor with orientation noise
        level.append(t, np.zeros(3), q, np.zeros(3), np.zeros(3))
    np.testing.assert_array_equal(level.smoothed_normal(0.9, 0.2, 1e-4), [0.0, 0.0, 1.0])


def test_bad_measurements_give_one_line_errors(log):
    from drs_smoother.errors import DrsError
    f = OnlineFilter(log.metadata, FilterConfig(), robot=log.robot_model())
    for call, msg in ((lambda: f.add_imu(0.0, [0, 0], [0, 0, 9.8]), "add_imu: gyro: expected shape (3,)"),
                      (lambda: f.add_contacts(0.0, [1, 0, 1]), "add_contacts: expected 2 flags (feet left, right)"),
                      (lambda: f.add_joints(0.0, np.zeros(3)), "add_joints: q: expected shape (12,)"),
                      (lambda: f.add_foot_velocity(0.0, np.full((2, 3), np.nan)), "add_foot_velocity: v_world: not finite"),
                      (lambda: f.add_surface(0.0, np.zeros(3), [1, 1, 0, 0], np.zeros(3), np.zeros(3)),
                       "add_surface: quaternion norm 1.414214 is not 1"),
                      (lambda: f.add_imu(float("nan"), np.zeros(3), np.zeros(3)), "imu: time stamp nan is not finite"),
                      (lambda: f.add_feet(0.0, np.zeros((2, 3))), "the proposed variant needs sole orientations")):
        with pytest.raises(DrsError, match=msg.replace("(", r"\(").replace(")", r"\)")):
            call()


def test_joints_readings_are_computed_with_their_batch_and_read_back_when_asked(log):
    """add_joints keeps the reading and computes the kinematics of a batch's readings in one compiled call before
    the loop: the same estimates as each reading's kinematics handed over by add_kinematics, last_kinematics the
    latest reading's; the contact model's step and probability are read from the loop's outputs when asked
    (after many batches: the latest sample's, as when asked at every sample); a batch that mixes a joints
    reading with a sample without orientations is refused as such samples always were."""
    from drs_smoother.inekf.inputs import joint_kinematics
    from drs_smoother.inekf.online import KinematicsSample
    cfg = FilterConfig()
    init = default_initial_state(log, cfg, False)
    robot = log.robot_model()
    a, b, c = (OnlineFilter(log.metadata, cfg, init, robot=robot) for _ in range(3))
    enc = a.noise["encoder"]
    steps_b = []
    for t, kind, r in _measurements(log):
        if kind == KINEMATICS:
            q = log.joints.q[r]
            a.add_joints(t, q)
            b.add_kinematics(t, KinematicsSample(*joint_kinematics(robot, q, enc)))
            c.add_joints(t, q)
            steps_b.append((b.last_step, b.last_p_contact.copy()))     # b asked at every sample
            np.testing.assert_array_equal(c.last_kinematics.p_base_sole, b.last_kinematics.p_base_sole)
        else:
            for f in (a, b, c):
                send(f, log, t, kind, r)
        if kind == IMU and r % 7 == 0:
            a.estimate()                                   # a asks rarely: batches of many events
    ea, eb = a.estimate(), b.estimate()
    np.testing.assert_array_equal(ea.p, eb.p)
    np.testing.assert_array_equal(ea.P, eb.P)
    assert a.last_step == steps_b[-1][0] and a.last_step is not None
    np.testing.assert_array_equal(a.last_p_contact, steps_b[-1][1])
    q = log.joints.q[-1]
    np.testing.assert_array_equal(a.last_kinematics.J_pos, joint_kinematics(robot, q, enc)[4])
    t_end = float(log.imu.t[-1]) + 1.0
    a.add_joints(t_end, q)
    from drs_smoother.errors import DrsError
    with pytest.raises(DrsError, match="kinematics: cov_rot given for some samples and not for others"):
        a.add_kinematics(t_end + 0.01, KinematicsSample(np.zeros((2, 3)), np.tile([0.0, 0.0, 1.0], (2, 1)),
                                                        np.broadcast_to(np.eye(3), (2, 3, 3)), None, None))
    # a reading of another joint count than a batch's J_pos, a robot of other feet than the setup's: refused
    g = OnlineFilter(log.metadata, FilterConfig(flat_feet=True), init, robot=robot)
    g.add_imu(0.0, log.imu.gyro_base[0], log.imu.accel_base[0])
    eye = np.broadcast_to(np.eye(3), (2, 3, 3))
    g.add_kinematics(0.001, KinematicsSample(np.tile([0.0, 0.1, -0.8], (2, 1)), np.tile([0.0, 0.0, 1.0], (2, 1)),
                                             1e-6 * eye, 1e-6 * eye, np.zeros((2, 3, robot.nq + 1)), eye.copy()))
    with pytest.raises(DrsError, match=f"J_pos of {robot.nq + 1} joints and a joints reading of {robot.nq} in one"):
        g.add_joints(0.002, log.joints.q[0])
    from dataclasses import replace
    setup = log.metadata.setup()
    with pytest.raises(DrsError, match="the robot model has 2 feet .*, the setup 3"):
        OnlineFilter(replace(setup, foot_names=tuple(setup.foot_names) + ("third",)), cfg, robot=robot)


def test_a_failed_batch_keeps_the_step_before_it_and_bad_values_are_one_line(log):
    """A batch the loop cannot apply (an indefinite kinematics covariance) is a DrsError naming its time span;
    last_step and last_p_contact stay those of the latest sample applied before it, whether or not they had been
    read. A kinematics sample whose J_pos has another joint count than its batch's, complex or text values: one
    line, before anything is appended."""
    from drs_smoother.errors import DrsError
    from drs_smoother.inekf.inputs import joint_kinematics
    from drs_smoother.inekf.online import KinematicsSample
    ms = _measurements(log)
    for read_before in (False, True):
        f = OnlineFilter(log.metadata, FilterConfig(), robot=log.robot_model())
        for t, kind, r in ms[:2600]:
            send(f, log, t, kind, r)
        t, q = ms[2600][0], log.joints.q[len(log.joints.q) // 2]
        f.add_joints(t, q)
        f.estimate()
        before = f.last_step if read_before else None
        p, n, _, cr, J, _ = joint_kinematics(f.robot, q, f.noise["encoder"])
        indefinite = np.array([[0.0, 1e3, 0.0], [1e3, 0.0, 0.0], [0.0, 0.0, 0.0]])[None].repeat(2, 0)
        f.add_kinematics(t + 1e-4, KinematicsSample(p, n, indefinite, cr, J))
        with pytest.raises(DrsError, match=rf"not positive definite between t = {t + 1e-4:.6f} s and {t + 1e-4:.6f} s"):
            f.estimate()
        assert f.last_step is not None and (before is None or f.last_step == before)
        assert f.last_step.foot >= 0
    cfg = FilterConfig(variant="position-only")
    g = OnlineFilter(log.metadata, cfg, default_initial_state(log, cfg, False), robot=log.robot_model())
    g.add_imu(0.0, log.imu.gyro_base[0], log.imu.accel_base[0])            # initialised: applied at once
    g.add_kinematics(0.0, KinematicsSample(p, None, 1e-6 * np.broadcast_to(np.eye(3), (2, 3, 3)), None, J))
    with pytest.raises(DrsError, match=r"J_pos of shape \(2, 3, 7\) in a batch of \(2, 3, %d\)" % J.shape[-1]):
        g.add_kinematics(0.001, KinematicsSample(p, None, 1e-6 * np.broadcast_to(np.eye(3), (2, 3, 3)), None,
                                                 np.zeros((2, 3, 7))))
    with pytest.raises(DrsError, match=r"add_imu: gyro: complex numbers \(complex128\)"):
        g.add_imu(0.0, np.array([1j, 0.0, 0.0]), np.zeros(3))
    with pytest.raises(DrsError, match=r"add_surface: p: not real numbers \(str: could not convert"):
        g.add_surface(0.0, "0 0 0", [1.0, 0.0, 0.0, 0.0], np.zeros(3), np.zeros(3))


def test_add_kinematics_takes_float_arrays_as_they_are_and_checks_them(log):
    """A sample of float64 arrays is checked in one compiled pass and appended as it is: the same estimates as the
    same values given as lists (converted and checked in NumPy); a bad variance where the foot has a position is one
    line naming it (none where it has not); last_kinematics is the filter's copy, not the caller's arrays."""
    from drs_smoother.errors import DrsError
    from drs_smoother.inekf.online import KinematicsSample
    cfg = FilterConfig(variant="position-only")
    init = default_initial_state(log, cfg, False)
    p = np.array([[0.0, 0.1, -0.8], [0.0, -0.1, -0.8]])
    cov = np.stack([np.eye(3) * 1e-4] * 2)
    ests = []
    for as_lists in (False, True):
        f = OnlineFilter(log.metadata, cfg, init)
        for i, t in enumerate(log.imu.t[:400]):
            f.add_contacts(t, [True, True])
            f.add_imu(t, log.imu.gyro_base[i], log.imu.accel_base[i])
            pi = p + 1e-4 * i
            f.add_kinematics(t, KinematicsSample(pi.tolist(), None, cov.tolist(), None, None) if as_lists
                             else KinematicsSample(pi, None, cov, None, None))
            if not as_lists and i > 0:                  # (applied once the IMU stream is newer than its start)
                pi[:] = 7.0                             # the caller reuses its array: nothing changes
                np.testing.assert_array_equal(f.last_kinematics.p_base_sole, p + 1e-4 * i)
        ests.append(f.estimate())
    np.testing.assert_array_equal(ests[0].p, ests[1].p)
    np.testing.assert_array_equal(ests[0].P, ests[1].P)
    bad = cov.copy()
    bad[1, 2, 2] = -1e-4
    foot = log.metadata.foot_names[1]
    off_nan = cov.copy()
    off_nan[1, 0, 1] = np.nan
    for c in (bad, off_nan):
        with pytest.raises(DrsError, match=rf"add_kinematics: cov_pos of foot {foot}: not a covariance"):
            f.add_kinematics(1.0, KinematicsSample(p, None, c, None, None))
    with pytest.raises(DrsError, match=rf"add_kinematics: cov_rot of foot {foot}: not a covariance"):
        f.add_kinematics(1.0, KinematicsSample(p, np.tile([0.0, 0.0, 1.0], (2, 1)), cov, bad, None))
    no_position = p.copy()
    no_position[1] = np.nan
    f.add_kinematics(1.0, KinematicsSample(no_position, None, bad, None, None))     # foot 1 without: not checked
    # what the NumPy checks refuse, the fast path refuses with the same line
    with pytest.raises(DrsError, match=r"add_kinematics: p_base_sole: missing \(None\)"):
        f.add_kinematics(1.0, KinematicsSample(None, None, cov, None, None))
    with pytest.raises(DrsError, match=r"add_kinematics: cov_pos: missing \(None\)"):
        f.add_kinematics(1.0, KinematicsSample(p, None, None, None, None))
    with pytest.raises(DrsError, match=r"add_kinematics: R_base_sole: expected shape \(2, 3, 3\)"):
        f.add_kinematics(1.0, KinematicsSample(p, None, cov, None, None, np.zeros((2, 3))))
    with pytest.raises(DrsError, match="add_surface: quaternion norm 2.000000 is not 1"):      # (q is checked first)
        f.add_surface(1.0, "0 0 0", np.array([2.0, 0.0, 0.0, 0.0]), np.zeros(3), np.zeros(3))


def test_a_streamed_surface_is_the_logs_to_the_last_bit(log):
    """The surface samples appended one at a time (compiled: histories.surface_append) hold the rotations and
    cumulative normals of a whole stream's extend, bit for bit (the streaming and log runs read the same numbers)."""
    from drs_smoother.inekf.histories import SurfaceHistory
    s = log.surface
    one, whole = SurfaceHistory(np.array([0.0, 0.0, -9.81])), SurfaceHistory(np.array([0.0, 0.0, -9.81]))
    q = s.quat_world_surface_wxyz * 1.0004                # not normalised (within the accepted 1e-3)
    whole.extend(s.t, s.p_world_surface, q, s.v_world_surface, s.w_world_surface)
    for i in range(len(s.t)):
        one.append(s.t[i], s.p_world_surface[i], q[i], s.v_world_surface[i], s.w_world_surface[i])
    assert len(one) == len(whole) == len(s.t)
    for name in ("t", "R", "p", "v", "w", "n_sum"):
        np.testing.assert_array_equal(getattr(one, name).a, getattr(whole, name).a)


def test_streaming_inputs_are_copied_checked_and_consistent(log):
    """Measurements applied later than they arrive (batched until the next state query) keep the values
    they had when added; a foot count that differs from the metadata and biases given without being
    estimated are one-line errors; v~d samples with one stamp do not divide by zero."""
    from drs_smoother.errors import DrsError
    from drs_smoother.inekf.online import KinematicsSample
    cfg = FilterConfig(variant="position-only")
    a, b = OnlineFilter(log.metadata, cfg), OnlineFilter(log.metadata, cfg)
    buf = np.zeros((2, 3))
    cov = np.broadcast_to(np.eye(3) * 1e-4, (2, 3, 3))
    kin_t = log.joints.t[:700]
    p = np.array([[0.0, 0.1, -0.8], [0.0, -0.1, -0.8]])
    for f in (a, b):
        f.add_foot_velocity(0.0, np.zeros((2, 3)))
        f.add_foot_velocity(0.0, np.zeros((2, 3)))          # the same stamp twice
    for i, t in enumerate(log.imu.t[:700]):
        for f in (a, b):
            f.add_imu(t, log.imu.gyro_base[i], log.imu.accel_base[i])
            f.add_contacts(t, [True, True])
        buf[:] = p + 1e-3 * i
        a.add_kinematics(kin_t[i], KinematicsSample(buf, None, cov, None, None))   # buffer reused
        b.add_kinematics(kin_t[i], KinematicsSample(buf.copy(), None, cov, None, None))
        b.estimate()                                           # b applies each sample at once
    ea, eb = a.estimate(), b.estimate()
    np.testing.assert_allclose(ea.p, eb.p, atol=1e-12)
    np.testing.assert_allclose(ea.P, eb.P, atol=1e-12)
    with pytest.raises(DrsError, match=r"add_kinematics: p_base_sole: expected shape \(2, 3\)"):
        a.add_kinematics(1.0, KinematicsSample(np.zeros((1, 3)), None, np.zeros((1, 3, 3)), None, None))
    from drs_smoother.inekf import InitialState
    init = InitialState(np.eye(3)[None], np.zeros((1, 3)), np.zeros((1, 3)), np.eye(9)[None] * 0.01, np.zeros((1, 6)))
    c = OnlineFilter(log.metadata, FilterConfig(estimate_bias=False), init)
    with pytest.raises(DrsError, match="biases given but not estimated"):
        c.add_imu(0.0, np.zeros(3), np.array([0, 0, 9.81]))


def test_streamed_camera_poses_give_the_log_path_estimates():
    """add_camera_pose in the streaming API: the same estimates as the log runner with a log's
    BasePoseStream (here the ground truth at 30 Hz with noise of its stated covariance), applied
    after the kinematics on equal time stamps; a bad rotation or covariance is one line."""
    from dataclasses import replace

    from drs_smoother.errors import DrsError
    from drs_smoother.evaluation import groundtruth_at
    from filter_helpers import truth_camera_poses
    full = simulate(SimConfig(scenario="deck", duration_s=3.0, seed=8))[0]
    cam = truth_camera_poses(full)
    t, cov = cam.t, cam.cov[0]
    log = replace(full.without_groundtruth(), camera_pose=cam)
    cfg = FilterConfig()
    init = default_initial_state(log, cfg, False)
    ref = run_filter(log, cfg, init)
    assert ref.stats.updates_camera == len(t)
    f = OnlineFilter(log.metadata, cfg, init, robot=log.robot_model())
    for tm, kind, r in _measurements(log):
        _send(f, log, tm, kind, r)
    f.flush()
    assert f.stats.updates_camera == len(t)
    np.testing.assert_allclose(f.estimate().p[0], ref.p[0, -1], atol=1e-9)
    np.testing.assert_allclose(f.estimate().R[0], ref.R[0, -1], atol=1e-9)
    # from the command line's start (p = 0, 30 m prior) the camera puts the robot where it is
    end = groundtruth_at(full.groundtruth, ref.t[-1:])
    assert np.linalg.norm(ref.p[0, -1] - end.p[0]) < 0.05 < np.linalg.norm(end.p[0])
    # streamed without an initial state: the camera poses pending at initialisation widen the position prior
    g = OnlineFilter(log.metadata, cfg, robot=log.robot_model())
    for tm, kind, r in _measurements(log):
        _send(g, log, tm, kind, r)
    g.flush()
    assert np.linalg.norm(g.estimate().p[0] - end.p[0]) < 0.05
    assert g.stats.nis_per_dof < 3.0
    with pytest.raises(DrsError, match="add_camera_pose: R_world_base is not a rotation"):
        f.add_camera_pose(3.1, 2 * np.eye(3), np.zeros(3), cov)
    with pytest.raises(DrsError, match="add_camera_pose: cov is not symmetric positive definite"):
        f.add_camera_pose(3.1, np.eye(3), np.zeros(3), -cov)


def test_the_streaming_filter_takes_a_setup_built_without_a_log():
    """SensorSetup is all the streaming filter needs of the robot and its sensors: one built by hand runs the same
    as the log's own (log.metadata.setup(); a Metadata passed as it is gives its setup)."""
    from drs_smoother.inekf.events import log_events
    from drs_smoother.inekf.filter import send
    from drs_smoother.inekf.setup import SensorSetup
    log = simulate(SimConfig(scenario="rocking-treadmill", duration_s=2.0, seed=3))[0]
    mine = SensorSetup(tuple(log.foot_names), np.array([0.0, 0.0, -9.81]), dict(log.metadata.noise),
                       np.array(log.metadata.extra["belt_velocity_surface"], float))
    runs = []
    for setup in (mine, log.metadata.setup(), log.metadata):
        f = OnlineFilter(setup, FilterConfig(), robot=log.robot_model())
        for t, kind, row in zip(*log_events(log, log.joints.t)):
            send(f, log, t, kind, row)
        runs.append(f.estimate())
    for est in runs[1:]:
        np.testing.assert_array_equal(est.v, runs[0].v)
        np.testing.assert_array_equal(est.R, runs[0].R)
    assert np.linalg.norm(mine.belt_velocity_surface) > 0.1             # the treadmill's belt is in it


def test_the_first_second_of_a_stream_is_checked_as_a_log_is(log):
    """A streaming filter with gravity pointing up, or fed an IMU mounted upside down, ran on silently; the
    first init_window_s is now checked against the setup and the kinematics (log_checks), one DrsError."""
    from dataclasses import replace
    from drs_smoother.errors import DrsError
    from drs_smoother.streams import ImuStream

    def stream(setup, log_):
        f = OnlineFilter(setup, FilterConfig(), robot=log_.robot_model())
        for t, kind, r in _measurements(log_):
            _send(f, log_, t, kind, r)
        f.flush()
        return f

    up = replace(log.metadata.setup(), gravity=np.array([0.0, 0.0, 9.81]))
    with pytest.raises(DrsError, match=r"SensorSetup: gravity \[0, 0, 9.81\] does not point down"):
        stream(up, log)
    flip = np.array([1.0, -1.0, -1.0])
    imu = log.imu
    upside_down = replace(log, imu=ImuStream(imu.t, imu.gyro_base * flip, imu.accel_base * flip))
    with pytest.raises(DrsError, match=r"add_imu against add_kinematics: the feet in contact .* above the IMU"):
        stream(log.metadata.setup(), upside_down)
    assert stream(log.metadata.setup(), log).state is not None          # the log as it is: no complaint


def _lists_of(log, kind, r):
    """Row r of a log's stream as the add call's arguments in plain lists (what the at-once path leaves to the
    general one), or None for a kind without an at-once path."""
    if kind == IMU:
        return log.imu.gyro_base[r].tolist(), log.imu.accel_base[r].tolist()
    if kind == KINEMATICS:
        return (log.joints.q[r].tolist(),)
    if kind == CONTACTS:
        return (log.contacts.in_contact[r].tolist(),)
    if kind == SURFACE:
        s = log.surface
        return tuple(x[r].tolist() for x in (s.p_world_surface, s.quat_world_surface_wxyz, s.v_world_surface,
                                              s.w_world_surface))
    return None


def test_the_at_once_path_gives_the_general_paths_estimates_counts_and_refusals(log):
    """Without tolerance a measurement of float (bool) arrays is appended and released in one compiled call
    (inekf/front.py); the same values as lists take the general path. Both give the same estimates to the last
    bit at every state query (at every IMU sample for a second, then every 40th: batches of over a hundred
    events, which grow the batch and the buffers), and count and report the same late measurements; strided
    joints readings take the general path. A bad value after the start is still one line naming it."""
    from drs_smoother.errors import DrsError
    cfg = FilterConfig()
    init = default_initial_state(log, cfg, False)
    robot = log.robot_model()
    fast, slow = OnlineFilter(log.metadata, cfg, init, robot=robot), OnlineFilter(log.metadata, cfg, init, robot=robot)
    adds = {IMU: "add_imu", KINEMATICS: "add_joints", CONTACTS: "add_contacts", SURFACE: "add_surface"}
    q_strided = np.repeat(log.joints.q, 2, axis=0)[::2]         # (the rows of a non-contiguous view)
    late = []
    n_imu = 0
    for t, kind, r in _measurements(log):
        lists = _lists_of(log, kind, r)
        if lists is None:
            for f in (fast, slow):
                send(f, log, t, kind, r)
        else:
            if kind == KINEMATICS and r % 3 == 0:
                fast.add_joints(t, q_strided[r])
            else:
                send(fast, log, t, kind, r)
            getattr(slow, adds[kind])(t, *lists)
        if kind in (IMU, SURFACE) and r % 97 == 5:              # a late one of each: refused by both
            late.append(kind)
            send(fast, log, t - 0.05, kind, r)
            getattr(slow, adds[kind])(t - 0.05, *_lists_of(log, kind, r))
        if kind == IMU:
            n_imu += 1
            if t < 1.0 or n_imu % 40 == 0:
                ea, eb = fast.estimate(), slow.estimate()
                if ea is not None:
                    for name in ("R", "v", "p", "d", "P"):
                        np.testing.assert_array_equal(getattr(ea, name), getattr(eb, name), err_msg=f"{name} {t}")
    assert late and fast.stats == slow.stats
    assert fast.stats.late_rejected == {"imu": late.count(IMU), "surface": late.count(SURFACE)}
    assert fast.warnings == slow.warnings and "imu: measurement at t = " in fast.warnings[0]
    np.testing.assert_array_equal(fast.last_kinematics.p_base_sole, slow.last_kinematics.p_base_sole)
    t = float(log.imu.t[-1]) + 0.01
    for call, msg in ((lambda: fast.add_imu(t, np.array([0.0, np.nan, 0.0]), np.zeros(3)), "add_imu: gyro: not finite"),
                      (lambda: fast.add_imu(float("inf"), np.zeros(3), np.zeros(3)), "imu: time stamp inf is not finite"),
                      (lambda: fast.add_surface(t, np.zeros(3), np.array([1.0, 0.1, 0.0, 0.0]), np.zeros(3),
                                                np.zeros(3)), "add_surface: quaternion norm 1.004988 is not 1"),
                      (lambda: fast.add_joints(t, np.full(robot.nq, np.inf)), "add_joints: q: not finite"),
                      (lambda: fast.add_contacts(t, np.ones(3, bool)), "add_contacts: expected 2 flags")):
        with pytest.raises(DrsError, match=msg.replace("(", r"\(").replace(")", r"\)")):
            call()
    assert fast.stats == slow.stats                            # (nothing of them applied)


def test_a_refused_at_once_measurement_leaves_the_batch_as_it_was(log):
    """A late joints reading after a sample without normals or J_pos is refused and counted, and the latest sample
    stays what it was (the batch's fields are begun by the measurement it takes, not by a refused one)."""
    from drs_smoother.inekf.online import KinematicsSample
    cfg = FilterConfig(variant="position-only")
    f = OnlineFilter(log.metadata, cfg, default_initial_state(log, cfg, False), robot=log.robot_model())
    p = np.array([[0.0, 0.1, -0.8], [0.0, -0.1, -0.8]])
    cov = np.stack([np.eye(3) * 1e-4] * 2)
    for i in range(3):
        t = float(log.imu.t[i])
        f.add_imu(t, log.imu.gyro_base[i], log.imu.accel_base[i])
        f.add_kinematics(t, KinematicsSample(p + 1e-3 * i, None, cov, None, None))
        f.estimate()
    f.add_joints(0.0, log.joints.q[0])                          # late: refused
    last = f.last_kinematics
    assert f.stats.late_rejected == {"kinematics": 1}
    assert last.n_base_sole is None and last.J_pos is None and last.cov_rot is None
    np.testing.assert_array_equal(last.p_base_sole, p + 2e-3)
