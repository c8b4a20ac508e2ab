"""The filter's typed statistics: what the command line prints from them."""
import math

from drs_smoother.inekf.stats import ColumnCounts, FilterStats, SupportCounts


def test_notes_name_every_fault_and_nothing_else():
    assert FilterStats(updates_position=5, contacts=SupportCounts(3, 1)).notes() == []
    assert FilterStats(contacts=SupportCounts(0, 0)).notes()[0].startswith("no leg-kinematics update at all")
    s = FilterStats(updates_position=5, imu_gaps=2, max_imu_gap_s=0.2, kinematics_before_imu=4, kinematics_missing=7, fallback_steps=9,
                    orientation_before_surface=5, late_rejected={"imu": 1, "kinematics": 2}, contact_flickers_ignored=6,
                    contacts=ColumnCounts(11, 10, 2))
    assert s.notes() == ["2 IMU gaps (longest 0.200 s: propagated through with the held sample, the covariance grown by "
                         "the motion it did not measure)",
                         "6 contact flickers shorter than the debounce ignored",
                         "9 steps without a foot-velocity sample used the surface twist",
                         "4 kinematics samples before the first IMU sample skipped",
                         "7 foot samples without kinematics (feet out of contact)",
                         "5 orientation measurements before the first surface sample skipped",
                         "3 measurements arrived too late and were rejected",
                         "11 touchdowns, 10 lift-offs, up to 2 contact columns"]
    assert FilterStats(updates_position=5, contacts=SupportCounts(3, 4)).notes() == [
        "support point re-initialised 3 times after losing contact"]


def test_nis_per_dof():
    assert math.isnan(FilterStats().nis_per_dof)
    assert FilterStats(nis_sum=12.0, nis_dof=8).nis_per_dof == 1.5
