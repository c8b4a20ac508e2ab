#!/usr/bin/env python3
"""Benchmark the camera path: frames per second of rendering, PNG decoding, marker detection,
PnP pose and the contact-point velocity, against the 30 Hz camera (x real time), with peak memory.

Usage: python scripts/bench_vision.py [--duration 10] [--exposure 0]
"""
from __future__ import annotations

import argparse
import resource
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import cv2

from drs_smoother.sim import SimConfig, simulate
from drs_smoother.sim.camera import CameraConfig
from drs_smoother.vision.contact_velocity import camera_foot_velocity
from drs_smoother.vision.detect import detect_frames, read_frame
from drs_smoother.vision.markers import camera_model, marker_map
from drs_smoother.vision.pose import estimate_camera_poses


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--exposure", type=float, default=0.0, help="motion-blur exposure in s")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    cam_cfg = CameraConfig(exposure_s=args.exposure)
    log, extra = simulate(SimConfig(duration_s=args.duration, seed=args.seed, camera=cam_cfg))
    frames = extra["frames"]
    n = len(frames)
    rate = cam_cfg.rate_hz
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        paths = []
        for i in range(n):
            paths.append(Path(tmp) / f"{i:06d}.png")
            cv2.imwrite(str(paths[-1]), frames[i])
        rows.append(("render + write PNG (simulator)", time.perf_counter() - t0))
        t0 = time.perf_counter()
        images = [read_frame(p) for p in paths]
        rows.append(("read PNG", time.perf_counter() - t0))
    markers, camera = marker_map(log.metadata.markers), camera_model(log.metadata.camera)
    t0 = time.perf_counter()
    aruco, report = detect_frames(frames.t, images, markers)
    rows.append(("detect (ArucoDetector, sub-pixel)", time.perf_counter() - t0))
    t0 = time.perf_counter()
    poses, preport = estimate_camera_poses(aruco, camera, markers)
    rows.append(("camera pose (PnP + covariance)", time.perf_counter() - t0))
    t0 = time.perf_counter()
    camera_foot_velocity(replace(log, aruco=aruco), poses, preport)
    rows.append(("contact-point velocity", time.perf_counter() - t0))
    per_frame = {name: s / n for name, s in rows}
    online = per_frame["read PNG"] + per_frame["detect (ArucoDetector, sub-pixel)"] + \
        per_frame["camera pose (PnP + covariance)"] + per_frame["contact-point velocity"]
    print(f"{n} frames of {cam_cfg.width}x{cam_cfg.height} at {rate:g} Hz, "
          f"{report.detections / max(n, 1):.1f} markers per frame, exposure {args.exposure:g} s")
    print(f"{'stage':>36} {'ms/frame':>9} {'frames/s':>9} {'x real time':>11}")
    for name, s in rows:
        print(f"{name:>36} {1e3 * s / n:9.2f} {n / s:9.0f} {n / s / rate:11.1f}")
    print(f"{'read + detect + pose + velocity':>36} {1e3 * online:9.2f} {1 / online:9.0f} {1 / online / rate:11.1f}")
    print(f"peak RSS {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB; {preport.summary()}")


if __name__ == "__main__":
    main()
