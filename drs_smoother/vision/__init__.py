"""The camera path to v~d: marker map and camera model (markers.py), detection (detect.py),
camera pose by PnP (pose.py), contact-point velocity (contact_velocity.py)."""
