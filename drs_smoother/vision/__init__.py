"""The camera: marker map and camera model (markers.py), marker detection (detect.py), the camera's pose by PnP
(pose.py) and the base's world pose from it with its covariance (base_pose.py), the estimators' camera
measurement (sources.resolve_camera). contact_velocity.py turns camera poses into the contact point's
velocity v~d (Gao & Gu's use of the camera), kept for scripts/bench_vision.py and its test."""
