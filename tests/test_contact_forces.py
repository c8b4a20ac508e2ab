"""Contact flags from the feet's normal forces (contact_forces.py): a log with foot_force.csv and no
contacts.csv runs; on the real iCub walk the flags are its contacts.csv's, and so are the estimates."""
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from drs_smoother.contact_forces import ForceTrigger, contacts_from_forces, force_trigger
from drs_smoother.errors import LogFormatError
from drs_smoother.logs import read_log, write_log
from drs_smoother.streams import FootForceStream

ICUB = Path(__file__).resolve().parents[1] / "data" / "icub-walk-1m"


def _transitions(c, k):
    return c.t[1:][np.diff(c.in_contact[:, k].astype(int)) != 0]


def test_the_icub_walks_flags_from_its_foot_forces(tmp_path):
    """Without contacts.csv the trigger's thresholds come from the standing weight (0.45 and 0.36 of 333 N:
    the 150 and 120 N of the log's own conversion): every transition within 20 ms of contacts.csv's (all
    at 0 ms), and the filter's estimate the same (final error within 5 %)."""
    from drs_smoother.evaluation import estimate_errors
    from drs_smoother.inekf import FilterConfig, run_filter
    forces = tmp_path / "icub"
    shutil.copytree(ICUB, forces)
    (forces / "contacts.csv").unlink()
    a, b = read_log(ICUB), read_log(forces)
    assert (b.contact_trigger.on_n, b.contact_trigger.off_n) == (150.0, 120.0)
    for k in range(2):
        ta, tb = _transitions(a.contacts, k), _transitions(b.contacts, k)
        assert len(ta) == len(tb) and np.max(np.abs(ta - tb)) <= 0.020
    cfg = FilterConfig(estimate_bias=False)
    final = [float(np.linalg.norm(estimate_errors(run_filter(log.without_groundtruth(), cfg).estimate(),
                                                  a.groundtruth).dp_drift[-1])) for log in (a, b)]
    assert abs(final[1] - final[0]) <= 0.05 * final[0], final


def test_the_trigger_has_hysteresis_and_a_dwell():
    t = np.arange(0.0, 1.0, 0.005)
    f = np.full((len(t), 1), 300.0)                 # standing: 300 N
    f[(t > 0.2) & (t < 0.5), 0] = 50.0              # lifted
    f[(t > 0.3) & (t < 0.306), 0] = 400.0           # a 5 ms spike in swing: shorter than the dwell
    f[(t > 0.6) & (t < 0.8), 0] = 130.0             # between the thresholds: the state holds
    trig = ForceTrigger(150.0, 120.0, 0.01, None)
    flags = contacts_from_forces(FootForceStream(t, f), trig).in_contact[:, 0]
    assert flags[0] and not flags[np.searchsorted(t, 0.25)] and not flags[np.searchsorted(t, 0.31)]
    assert flags[np.searchsorted(t, 0.55)] and flags[np.searchsorted(t, 0.7)]
    off = np.flatnonzero(~flags)
    assert t[off[0]] >= 0.2 + 0.01 - 1e-9            # broken only once below for the dwell
    assert force_trigger(FootForceStream(t, f)).weight_n == 300.0
    assert force_trigger(FootForceStream(t, f), {"on_n": 90, "off_n": 60}) == ForceTrigger(90.0, 60.0, 0.01, None)
    for bad in ({"on_n": 60, "off_n": 90}, {"on_n": 90}, "x"):
        with pytest.raises(LogFormatError, match="metadata.json: 'contact_force'"):
            force_trigger(FootForceStream(t, f), bad)
    with pytest.raises(LogFormatError, match="no standing weight"):
        force_trigger(FootForceStream(t, np.zeros_like(f)))


def test_foot_force_csv_round_trips_and_metadata_sets_the_thresholds(tmp_path):
    log = read_log(ICUB)
    out = write_log(log, tmp_path / "copy")
    assert np.array_equal(read_log(out).foot_force.force_n, log.foot_force.force_n)
    (out / "contacts.csv").unlink()
    meta = json.loads((out / "metadata.json").read_text())
    meta["contact_force"] = {"on_n": 200, "off_n": 100, "dwell_s": 0.0}
    (out / "metadata.json").write_text(json.dumps(meta))
    again = read_log(out)
    assert again.contact_trigger == ForceTrigger(200.0, 100.0, 0.0, None)
    assert "metadata.json's \"contact_force\"" in again.contact_trigger.describe()


def test_foot_wrench_csv_gives_the_normal_forces_and_the_flags(tmp_path):
    """foot_wrench.csv alone (force z = the normal force) gives the same flags as foot_force.csv; written
    back, the forces stay derived; beside foot_force.csv, foot_force.csv is the normal force; a foot
    column renamed is an error naming it."""
    from drs_smoother.streams import FootWrenchStream
    log = read_log(ICUB)
    F = log.foot_force.force_n
    wrench = np.zeros(F.shape + (6,))
    wrench[:, :, 2] = F
    wrench[:, :, 3] = 0.01 * F                 # a torque about the sole's x
    out = write_log(log, tmp_path / "w")
    (out / "contacts.csv").unlink()
    (out / "foot_force.csv").unlink()
    from drs_smoother.tables import write_table
    ctx = {"feet": list(log.metadata.foot_names)}
    write_table(out / FootWrenchStream.FILE, FootWrenchStream.columns(ctx), log.foot_force.t,
                FootWrenchStream(log.foot_force.t, wrench).to_array(ctx))
    got = read_log(out)
    np.testing.assert_array_equal(got.foot_force.force_n, F)
    np.testing.assert_array_equal(got.foot_wrench.wrench[:, :, 3], 0.01 * F)
    assert got.contact_trigger.describe().startswith("contacts from foot_wrench.csv")
    np.testing.assert_array_equal(got.contacts.in_contact, log.contacts.in_contact)
    again = write_log(got, tmp_path / "again")
    assert (again / "foot_wrench.csv").is_file() and not (again / "foot_force.csv").exists()
    assert not (again / "contacts.csv").exists()
    shutil.copy(ICUB / "foot_force.csv", out / "foot_force.csv")
    wrench_only = read_log(out)
    np.testing.assert_array_equal(wrench_only.foot_force.force_n, read_log(ICUB).foot_force.force_n)
    text = (out / "foot_wrench.csv").read_text().splitlines()
    text[0] = text[0].replace(f"{log.metadata.foot_names[0]}_fx", "hand_fx")
    (out / "foot_wrench.csv").write_text("\n".join(text) + "\n")
    with pytest.raises(LogFormatError, match=f"foot_wrench.csv: column '{log.metadata.foot_names[0]}_fx': missing column"):
        read_log(out)
