# The controller's Kalman estimator for the 1 kHz rig files, on top of any of
# them (the fjr_controller section only): the estimator of
# rig_1khz_noisy.yaml (core/estimator.py, doc/estimator.md), set for 4096
# counts, one count of angle noise, one period of delay. It estimates the
# state from the angles instead of the rig's differenced velocities, whose
# 1.53 rad/s quantum drives a lambda of 150 into the 2 N m limit on 37 % of
# the steps (doc/tuning.md, "Why the periodic-load case missed 3e-3 rad").
# config/rig_1khz*.yaml now carry this estimator (with fjr tune's gains); on
# top of them it changes nothing. It is the file the tune ran with, on the
# hand-tuned versions of those files (test/fixtures/handtuned/):
#   fjr tune test/fixtures/handtuned/rig_1khz*.yaml --params-file config/overlays/rig_1khz_kalman.yaml ...
#   ros2 run fjr_control fjr_controller --ros-args --params-file my_rig_1khz.yaml \
#       --params-file config/overlays/rig_1khz_kalman.yaml
fjr_controller:
  ros__parameters:
    state_estimator: kalman
    state_estimator_encoder_counts: 4096
    state_estimator_angle_noise: 1.0
    state_estimator_torque_noise: 0.02
    state_estimator_delay_periods: 1
    state_estimator_period: 1.0e-3
