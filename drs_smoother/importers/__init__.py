"""Converters from other recording formats into walking logs (`drs-smoother import FORMAT SRC OUT`)."""

FORMATS = ("gtsam-legged", "rosbag")
