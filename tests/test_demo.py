"""The demo end to end on a short log: every estimator, the table, the figures."""
import io

from drs_smoother.demo import run_demo


def test_demo_runs_every_estimator(tmp_path):
    out = io.StringIO()
    summaries = run_demo(tmp_path, duration_s=6.0, stream=out)
    text = out.getvalue()
    for name in ("proposed", "position-only", "static-contact", "fixed-lag", "batch-smoother"):
        assert name in summaries and (tmp_path / f"est_{name}.csv").is_file()
    # GTSAM's peers ran or their failure is printed
    for peer in ("gtsam-legged-iekf", "gtsam-legged-fls"):
        assert peer in summaries or f"note: {peer}: failed" in text
    assert (tmp_path / "errors.png").stat().st_size > 20000 and (tmp_path / "errors_drs.png").is_file()
    assert "yaw RMSE after 5 s [deg]" in text and str(tmp_path / "errors.png") in text
    assert summaries["proposed"].rmse_yaw_deg < 5.0 < summaries["static-contact"].rmse_yaw_deg
