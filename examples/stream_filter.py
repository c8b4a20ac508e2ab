"""The filter as a streaming estimator (the README's example): measurements in arrival order, the newest estimate."""
from drs_smoother import FilterConfig, OnlineFilter, SimConfig, log_events, send, simulate

log = simulate(SimConfig(scenario="ship", duration_s=3.0))[0]   # or drs_smoother.read_log("log/")
f = OnlineFilter(log.metadata.setup(), FilterConfig(), robot=log.robot_model())
for t, kind, row in zip(*log_events(log, log.joints.t)):        # the measurements in arrival order
    send(f, log, t, kind, row)          # f.add_imu / add_joints / add_contacts / add_surface / ...
est = f.estimate()                      # R, v, p, d, covariance P and est.std_world, newest time
print(f"t = {est.t:.3f} s, v = {est.v[0].round(3)} m/s, std(v) = {est.std_world[0, 3:6].round(4)}")
