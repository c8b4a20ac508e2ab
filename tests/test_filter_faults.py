"""Faults in the data are handled and reported: missing foot velocity, flicker, sensor gaps; and the CLI."""
import os
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from drs_smoother.cli import main
from drs_smoother.estimates import read_estimate_csv
from drs_smoother.inekf import FilterConfig, run_filter
from drs_smoother.streams import ContactStream, FootVelocityStream, ImuStream
from drs_smoother.sim import SimConfig, simulate, write_simulation
from filter_helpers import errors, rms, seed_initial_state


@pytest.fixture(scope="module")
def log15():
    return simulate(SimConfig(duration_s=15.0, seed=7))[0]


def _run(log, variant="proposed"):
    cfg = FilterConfig(variant=variant)
    return run_filter(log, cfg, seed_initial_state(log, cfg))


def _converged(log, res):
    t, dv, rpy = errors(log, res)
    return rms(dv[t >= 5]) < 0.05 and rms(rpy[t >= 5, :2]) < 0.5 and rms(rpy[t >= 10, 2]) < 2.0


def test_without_foot_velocity_the_surface_twist_is_used(log15):
    log = replace(log15, foot_velocity=None)
    res = _run(log)
    assert res.stats.fallback_steps > 0.9 * len(log.imu.t)
    assert _converged(log, res)


def test_foot_velocity_gap_falls_back_and_is_counted(log15):
    fv = log15.foot_velocity
    keep = (fv.t < 6.0) | (fv.t > 7.0)
    log = replace(log15, foot_velocity=FootVelocityStream(fv.t[keep], fv.v_world[keep]))
    res = _run(log)
    n_before = _run(log15).stats.fallback_steps
    # the last sample before the gap is held for max_gap_s (0.2 s), then the surface twist takes
    # over: about 0.8 s of IMU and kinematics steps at 500 Hz each
    steps = np.sum((log.imu.t > 6.2) & (log.imu.t < 7.0)) + np.sum((log.joints.t > 6.2) & (log.joints.t < 7.0))
    assert n_before + 0.9 * steps < res.stats.fallback_steps < n_before + 1.1 * steps
    assert _converged(log, res)


def test_contact_flicker_is_ignored_and_counted(log15):
    c = log15.contacts
    rng = np.random.default_rng(3)
    flags = c.in_contact.copy()
    flip = rng.choice(len(c.t), 40, replace=False)
    flags[flip, 0] = ~flags[flip, 0]
    res = _run(replace(log15, contacts=ContactStream(c.t, flags)))
    clean = _run(log15)
    assert res.stats.contact_flickers_ignored >= 35
    assert res.stats.contacts.switches == clean.stats.contacts.switches
    # a flicker only skips that sample's measurement (the raw flag says no contact)
    assert _converged(replace(log15, contacts=ContactStream(c.t, flags)), res)
    assert np.abs(res.R - clean.R).max() < 0.01


def test_imu_gap_is_propagated_through_and_reported(log15):
    imu = log15.imu
    keep = (imu.t < 8.0) | (imu.t > 8.2)
    log = replace(log15, imu=ImuStream(imu.t[keep], imu.gyro_base[keep], imu.accel_base[keep]))
    res = _run(log)
    assert res.stats.imu_gaps == 1 and 0.19 < res.stats.max_imu_gap_s < 0.21
    k = np.searchsorted(res.t_std, 8.2)
    assert res.std_world[0, k, 3] > res.std_world[0, k - 1, 3]   # velocity std grew across the gap
    assert _converged(log, res)


def test_cli_filter_and_evaluate(tmp_path, capsys):
    log, extra = simulate(SimConfig(duration_s=6.0, seed=2))
    d = write_simulation(log, extra, tmp_path / "log")
    est = tmp_path / "est.csv"
    assert main(["filter", str(d), "-o", str(est), "--tum"]) == 0
    e = read_estimate_csv(est)
    assert len(e.t) == len(log.imu.t) and e.std is not None and "rz" in e.std
    tum = np.loadtxt(tmp_path / "est.tum")
    assert tum.shape == (len(e.t), 8)
    np.testing.assert_allclose(tum[:, 7], e.quat_world_base_wxyz[:, 0], atol=1e-9)
    capsys.readouterr()
    assert main(["evaluate", str(d), str(est), "--json"]) == 0
    import json
    summary = json.loads(capsys.readouterr().out)
    assert summary["rmse_v_m_s"] < 0.1 and summary["mean_nees_6dof"] is not None


def test_cli_errors_are_one_line(tmp_path):
    def run(*args):
        return subprocess.run([sys.executable, "-m", "drs_smoother.cli", *args], capture_output=True, text=True)

    r = run("filter", str(tmp_path / "missing"), "-o", str(tmp_path / "e.csv"))
    assert r.returncode == 1 and r.stderr.count("\n") == 1 and "log folder not found" in r.stderr
    # with the core not compiled yet: the log's fault first, without the compile notice before it
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "empty-cache"), "DRS_SMOOTHER_INTERPRET": "never"}
    r = subprocess.run([sys.executable, "-m", "drs_smoother.cli", "smooth", str(tmp_path / "missing"), "-o",
                        str(tmp_path / "e.csv")], capture_output=True, text=True, env=env)
    assert r.returncode == 1 and r.stderr.count("\n") == 1 and "log folder not found" in r.stderr, r.stderr
    r = run("filter", str(tmp_path), "-o", "e.csv", "--variant", "fancy")
    assert r.returncode == 2 and "--variant" in r.stderr and r.stderr.count("\n") == 1
    log, extra = simulate(SimConfig(duration_s=1.0, seed=2))
    d = write_simulation(replace(log, groundtruth=None, groundtruth_feet=None), extra, tmp_path / "nogt")
    (tmp_path / "e.csv").write_text("t,px\n0,0\n")
    r = run("evaluate", str(d), str(tmp_path / "e.csv"))
    assert r.returncode == 1 and "groundtruth.csv missing" in r.stderr
    full = write_simulation(log, extra, tmp_path / "gt")
    r = run("evaluate", str(full), str(tmp_path / "e.csv"))
    assert r.returncode == 1 and "e.csv: column 'py': missing column" in r.stderr
    r = run("smooth", str(full), "-o", str(tmp_path / "s.csv"), "--flat-feet", "--contacts", "all")
    assert r.returncode == 1 and r.stderr.count("\n") == 1 and "--flat-feet: with --contacts support" in r.stderr
    assert not (tmp_path / "s.csv").exists()
    r = run("smooth", str(full), "-o", str(tmp_path / "s.csv"), "--lag", "0.2")
    assert r.returncode == 1 and r.stderr.count("\n") == 1 and "--lag: only with --mode fixed-lag" in r.stderr
    # position-only feet.csv: the flat feet refused before the bias choice runs its two filters
    from drs_smoother.logs import write_log
    from drs_smoother.streams import FeetStream
    p_sole = log.robot_model().sole_poses_batch(log.joints.q)[0]
    feet_log = replace(log, joints=None, feet=FeetStream(log.joints.t, p_sole, None),
                       metadata=replace(log.metadata, robot=None), _robot=None, groundtruth=None, groundtruth_feet=None)
    folder = write_log(feet_log, tmp_path / "feet")
    r = run("smooth", str(folder), "-o", str(tmp_path / "s.csv"), "--flat-feet")
    assert r.returncode == 1 and "--flat-feet: needs the soles' orientations" in r.stderr, r.stderr
    assert "bias" not in r.stderr and "Traceback" not in r.stderr
    # a start at the log's end: the bias choice's still-start search sees no joints (it raised IndexError)
    r = run("smooth", str(full), "-o", str(tmp_path / "s.csv"), "--init", "groundtruth@0.997")
    assert r.returncode == 1 and r.stderr.strip().endswith("at least two kinematics samples are needed to smooth")
    assert "Traceback" not in r.stderr and not (tmp_path / "s.csv").exists()


def _attitude_nees(log, hole_s, config):
    """(mean NEES of the world attitude error over the 0.7 s after a hole of hole_s at 4 s, the yaw std (rad)
    just before and just after it)."""
    from drs_smoother.evaluation import estimate_errors
    imu = log.imu
    keep = ~((imu.t > 4.0) & (imu.t < 4.0 + hole_s))
    holed = replace(log, imu=ImuStream(imu.t[keep], imu.gyro_base[keep], imu.accel_base[keep]))
    est = run_filter(holed.without_groundtruth(), config).estimate()
    dr = estimate_errors(est, log.groundtruth).rotvec_world
    s = np.stack([est.std["rx"], est.std["ry"], est.std["rz"]], 1)
    after = (est.t > 4.0 + hole_s) & (est.t < 4.7 + hole_s)
    i0, i1 = np.searchsorted(est.t, [3.99, 4.0 + hole_s + 1e-3])
    return float(np.mean(np.sum((dr[after] / s[after]) ** 2, 1))), s[i0, 2], s[i1, 2]


def test_the_covariance_grows_through_an_imu_hole():
    """A 0.8 s hole in imu.csv (under the 1 s limit): the held sample's 26 deg of yaw error came with an
    unchanged std (attitude NEES 8063 after it); the covariance now grows by the motion the held sample
    did not measure (kernel.inflate_for_hole). Measured: NEES 26.9, the yaw std 0.6 -> 22.6 deg."""
    log = simulate(SimConfig(duration_s=6.0, seed=2))[0]
    cfg = FilterConfig(estimate_bias=False, cov_every=10 ** 9, std_every=1)
    nees, before, after = _attitude_nees(log, 0.8, cfg)
    assert nees < 60 and after > 10 * before, (nees, before, after)
    frozen, _, _ = _attitude_nees(log, 0.8, replace(cfg, imu_hole_gyro_std_rad_s=0.0, imu_hole_accel_std_m_s2=0.0))
    assert frozen > 1000, frozen                      # what the old filter said: the check can fail


def test_the_contact_gate_rejects_slips_and_nothing_on_a_clean_walk():
    """8 s, 3 slips of 4-8 cm with the flags up: the gate (FilterConfig.contact_gate_nis = 40; off by default) rejects
    updates and re-anchors the contact point, the velocity error after 3 s falls below the ungated filter's;
    on the same walk without slips it rejects nothing (the estimate is the ungated one)."""
    from drs_smoother.evaluation import estimate_errors, summarize
    from drs_smoother.sim import SlipConfig
    plain = simulate(SimConfig(duration_s=8.0, seed=3))[0]
    slipped = simulate(SimConfig(duration_s=8.0, seed=3, slips=SlipConfig(count=3, distance_m=(0.04, 0.08))))[0]
    out = {}
    for name, log in (("plain", plain), ("slips", slipped)):
        for gate in (None, 40.0):
            res = run_filter(log.without_groundtruth(), FilterConfig(estimate_bias=False, contact_gate_nis=gate,
                                                                     cov_every=10 ** 9, std_every=10 ** 9))
            s = summarize(estimate_errors(res.estimate(), log.groundtruth), settle_s=3.0)
            out[name, gate] = (s.rmse_v_m_s, res.stats.contacts_rejected, res.stats.notes())
    assert out["plain", 40.0][:2] == (out["plain", None][0], 0)
    assert out["slips", 40.0][1] > 0 and out["slips", None][1] == 0
    assert out["slips", 40.0][0] < 0.85 * out["slips", None][0], out
    assert any("rejected by the contact gate" in n for n in out["slips", 40.0][2])


def _flags_dropped(log, spans):
    """The log with each (foot, t0, t1) span's contact flag set to 0 (a flag dropped in stance)."""
    flags = log.contacts.in_contact.copy()
    for foot, t0, t1 in spans:
        flags[(log.contacts.t >= t0) & (log.contacts.t <= t1), int(foot)] = False
    return replace(log, contacts=replace(log.contacts, in_contact=flags))


def test_a_support_flag_dropped_in_stance_is_held_and_checked_when_it_returns():
    """The support foot's flag dropped for 60 ms in single support (no other foot down): the foot is held (its
    point moves with the surface, unmeasured) and its point is kept when the flag returns; the same dropouts over
    slips (the foot slides 4-8 cm unflagged) fail the check when the flag returns: the point is re-initialised,
    counted and noted (FilterStats.contacts_held, contacts_landed_elsewhere). Dropped flags cost the estimate little (velocity RMSE within 1.1x of the walk's)."""
    from drs_smoother.evaluation import estimate_errors, summarize
    from drs_smoother.sim import SlipConfig
    cfg = FilterConfig(estimate_bias=False, cov_every=10 ** 9, std_every=10 ** 9)
    sim = SimConfig(duration_s=8.0, seed=3, slips=SlipConfig(count=3, distance_m=(0.04, 0.08)))
    slipped, extra = simulate(sim)
    header, t_start, rows = extra["groundtruth_slips.csv"]
    spans = [(row[0], t0 - 0.01, row[1] + 0.01) for t0, row in zip(t_start, rows)]
    plain = simulate(replace(sim, slips=None))[0]
    out = {}
    for name, log in (("plain", plain), ("dropped", _flags_dropped(plain, spans)),
                      ("slid unflagged", _flags_dropped(slipped, spans))):
        res = run_filter(log.without_groundtruth(), cfg)
        out[name] = (summarize(estimate_errors(res.estimate(), log.groundtruth), settle_s=3.0).rmse_v_m_s, res.stats)
    dropped, slid = out["dropped"][1], out["slid unflagged"][1]
    assert out["plain"][1].contacts_held == 0                              # a clean walk holds nothing
    assert dropped.contacts_held == len(spans) and dropped.contacts_landed_elsewhere == 0
    assert dropped.contacts.reinit == out["plain"][1].contacts.reinit          # no support point lost
    assert out["dropped"][0] < 1.1 * out["plain"][0], out
    # measured: 2 of the 3 (the third slide is within the held point's 3-sigma: absorbed by the update)
    assert slid.contacts_held == len(spans) and slid.contacts_landed_elsewhere >= len(spans) - 1
    assert any("landed elsewhere" in n for n in slid.notes())


def test_the_gate_re_anchors_after_rejections_in_a_row():
    """contact_gate_reanchor N: an update over the gate is not applied; the contact point is re-anchored after N
    rejections of the foot in a row (1: at each; N = 3 on a clean walk: chance excursions are skipped, not
    re-anchored), counted in FilterStats.contacts_reanchored."""
    log = simulate(SimConfig(duration_s=8.0, seed=3))[0].without_groundtruth()
    stats = {n: run_filter(log, FilterConfig(estimate_bias=False, contact_gate_nis=7.8, contact_gate_reanchor=n,
                                             cov_every=10 ** 9, std_every=10 ** 9)).stats for n in (1, 3)}
    assert stats[1].contacts_rejected > 0 and stats[1].contacts_reanchored == stats[1].contacts_rejected
    assert stats[3].contacts_reanchored < stats[3].contacts_rejected / 2, stats[3]
    with pytest.raises(Exception, match="contact_gate_reanchor"):
        FilterConfig(contact_gate_reanchor=0)


def test_the_support_policy_holds_a_dropped_support_foot_and_waits_for_a_still_touchdown():
    """support_step: the support foot's flag dropped with no other foot down keeps it (held, not down) and its
    return continues it (no action); a foot whose flag rises while it is not still stays a pending touchdown
    and takes support (the jump) at the first sample where it is still."""
    from drs_smoother.inekf.contact_models.support_foot import NONE, SWITCH, support_step
    was_down = np.array([True, False])
    both = np.array([True, True])

    def step(cur, down, still=both):
        return support_step(cur, False, -1, np.array(down), True, np.array(down) | np.array([cur == 0, cur == 1]),
                            was_down, np.array(still))

    assert step(0, [False, False])[:2] == (0, NONE)                  # held
    assert step(0, [True, False])[:2] == (0, NONE)                   # back: the same point
    assert step(0, [True, True], [True, False])[:2] == (0, NONE)     # a moving foot's flag: waits
    assert not was_down[1]
    assert step(0, [True, True], both)[:2] == (1, SWITCH)            # still: the jump
    assert was_down[1]


def test_touchdowns_wait_for_a_still_sole_on_false_flags():
    """FilterConfig.touchdown_speed_m_s 0.3 on a walk with 5 % false flags (bursts raised in swings): flags raised
    on a moving foot are counted and noted, and the support point is lost fewer than half as often."""
    from drs_smoother.sim.false_contacts import FalseContactConfig
    log = simulate(SimConfig(duration_s=10.0, seed=1, false_contacts=FalseContactConfig(0.05)))[0].without_groundtruth()
    cfg = FilterConfig(estimate_bias=False, contact_gate_nis=11.3, cov_every=10 ** 9, std_every=10 ** 9)
    off, on = (run_filter(log, replace(cfg, touchdown_speed_m_s=v)).stats for v in (None, 0.3))
    assert off.touchdowns_deferred == 0 and on.touchdowns_deferred > 0
    assert on.contacts.reinit - 1 < (off.contacts.reinit - 1) / 2, (on.contacts, off.contacts)
    assert any("touchdown speed" in n for n in on.notes())
    with pytest.raises(Exception, match="touchdown_speed_m_s"):
        FilterConfig(touchdown_speed_m_s=0.0)
