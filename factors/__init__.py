"""GTSAM factors of the DRS smoother (docs/model.md, the factor table). Imports GTSAM, NumPy and drs_smoother.lie.

| factor | variables | module | GTSAM class |
|---|---|---|---|
| preintegrated IMU | X_k, X_k+1, B | imu.py | ImuFactor2 (built in) |
| contact-velocity foot motion | D_k, D_k+1 | foot_motion.py | BetweenFactorPoint3 (built in) |
| surface-carried foot motion | D_k, D_k+1 | foot_motion.py | CustomFactor |
| support-foot switching | X_k, D_old, D_new | support_switch.py | CustomFactor |
| leg kinematics | X_k, D_k | leg_kinematics.py | CustomFactor |
| foot/surface normal alignment | X_k | normal_alignment.py | AttitudeFactorNavState (built in) |
| the InEKF's estimate as a prior (fixed-lag window) | X_k, D_c.., B | invariant_prior.py | CustomFactor |

X_k are gtsam.NavState (tangent [dR, dp, dv], retract (R Exp(dR), p + R dp, v + R dv)),
D_k world points (numpy (3,)), B a gtsam.imuBias.ConstantBias.
"""
