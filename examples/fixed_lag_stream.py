"""The fixed-lag smoother streaming: each keyframe's online estimate and, lag_s later, its smoothed one."""
from drs_smoother import OnlineFixedLag, SimConfig, SmootherConfig, log_events, send, simulate

log = simulate(SimConfig(scenario="deck", duration_s=4.0, seed=1))[0]
fl = OnlineFixedLag(log.metadata.setup(), SmootherConfig(), lag_s=1.0, robot=log.robot_model())
for t, kind, row in zip(*log_events(log, log.joints.t)):
    send(fl, log, t, kind, row)
online, lagged = fl.estimate(), fl.lagged_estimate()
print(f"online at t = {online.t:.3f} s, lagged at t = {lagged.t:.3f} s, v = {lagged.v.round(3)} m/s")
