"""A log to a report: simulate (or read_log), filter and smooth, write the estimates, score them, one HTML page."""
import sys
import tempfile
from pathlib import Path

from drs_smoother import (FilterConfig, SimConfig, SmootherConfig, estimate_errors, read_log,
                          run_filter, simulate, smooth_batch, summarize, write_estimate_csv, write_log)
from drs_smoother.report import build_report, load_runs, write_report

out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(tempfile.mkdtemp())
folder = write_log(simulate(SimConfig(scenario="platform", duration_s=8.0, seed=2))[0], out / "log")
log = read_log(folder)
view = log.without_groundtruth()                        # what an estimator may see
config = FilterConfig(estimate_bias=False)
estimates = {"filter": run_filter(view, config).estimate(),
             "batch": smooth_batch(view, SmootherConfig(filter=config)).estimate()}
paths = [write_estimate_csv(est, out / f"{name}.csv") for name, est in estimates.items()]
for name, est in estimates.items():
    s = summarize(estimate_errors(est, log.groundtruth))
    print(f"{name}: velocity {s.rmse_v_m_s:.3f} m/s, tilt {s.rmse_tilt_deg:.3f} deg, heading {s.rmse_yaw_deg:.3f} deg")
page = build_report(log, load_runs(log, folder, paths), "filter and batch smoother")
print(f"report -> {write_report(out / 'report.html', page)}")
