"""The GTSAM factor-graph smoother of walking logs, initialised by the InEKF front end."""
