"""drs-smoother: legged-robot state estimation on a dynamic rigid surface (InEKF and GTSAM smoothers)."""
from .numba_cache import invalidate_if_sources_changed

invalidate_if_sources_changed()
