"""Issue targets for slips and false contact flags, from the command line's start (scripts/contact_faults.py runs
three seeds): on a 30 s walk with 8 slips of 3-10 cm, and on one with 5 % false flags, with the contact gate
(--contact-gate 11.3) and touchdowns confirmed by the sole's speed (--touchdown-speed 0.3) the filter, the batch
and the fixed-lag smoother keep their velocity RMSE after 10 s within 1.2x of the same walk without faults and
their final position error within +2 cm of it; the unprotected filter loses far more on slips (the smoothers
too: docs/model.md), and its notes say so."""
import contextlib
import io
import json

import pytest

from drs_smoother.cli import main


def _run(argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        assert main(argv) == 0, err.getvalue()
    return out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def walks(tmp_path_factory):
    root = tmp_path_factory.mktemp("slips")
    for name, flags in (("plain", []), ("slips", ["--slip", "8"]), ("false", ["--false-contacts", "0.05"])):
        _run(["simulate", str(root / name), "--duration", "30", "--seed", "1", *flags])
    return root


def _scores(root, log, command, flags):
    est = root / f"{log}_{'_'.join(command + flags).replace('-', '')}.csv"
    _, err = _run([command[0], str(root / log), "-o", str(est), *command[1:], *flags])
    s = json.loads(_run(["evaluate", str(root / log), str(est), "--settle", "10", "--json"])[0])
    return s["rmse_v_m_s"], s["final_position_drift_m"], err


@pytest.mark.parametrize("command", [["filter"], ["smooth", "--mode", "batch", "--no-cov"],
                                     ["smooth", "--mode", "fixed-lag", "--no-cov"]], ids=["filter", "batch", "fixed-lag"])
def test_the_contact_gate_meets_the_slip_and_false_flag_targets(walks, command):
    gate = ["--contact-gate", "11.3", "--touchdown-speed", "0.3"]
    plain = _scores(walks, "plain", command, gate)
    got = {fault: _scores(walks, fault, command, gate) for fault in ("slips", "false")}
    for fault, (v, final, _) in got.items():
        assert v <= 1.2 * plain[0], (fault, plain, got[fault])
        assert final <= plain[1] + 0.02, (fault, plain, got[fault])
    slips = got["slips"]
    if command == ["filter"]:           # unprotected it loses far more (the smoothers' figures: contact_faults.py)
        unprotected = _scores(walks, "slips", command, [])
        assert unprotected[0] > 2.0 * plain[0] and unprotected[1] > plain[1] + 0.1, (plain, unprotected)
        assert "rejected by the contact gate" in slips[2]
        assert "far outside their covariance" in unprotected[2]        # never silently accepted
        assert "far outside" not in _scores(walks, "plain", command, [])[2]


def test_the_contact_probability_meets_the_targets_on_seed_1(walks):
    """--contact-probability (the soft protection: a doubted contact's point given a slip's process noise) meets
    both targets on this seed (5 of 6 runs over seeds 1-3: contact_faults.py, docs/model.md); the notes count the
    doubted contacts. It stays off: on the plain walk it loses velocity accuracy (as on every family, docs/model.md)."""
    flags = ["--contact-probability"]
    plain = _scores(walks, "plain", ["filter"], flags)
    assert plain[0] > 1.05 * _scores(walks, "plain", ["filter"], [])[0]
    for fault in ("slips", "false"):
        v, final, err = _scores(walks, fault, ["filter"], flags)
        assert v <= 1.2 * plain[0] and final <= plain[1] + 0.02, (fault, plain, v, final)
        if fault == "slips":
            assert "of a contact doubted" in err
