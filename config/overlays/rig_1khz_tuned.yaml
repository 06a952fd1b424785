# The tuned setting for the 1 kHz, 2 N m rig files, on top of any of them
# (the fjr_controller section only):
#   ros2 run fjr_control fjr_controller --ros-args --params-file my_rig_1khz.yaml \
#       --params-file config/overlays/rig_1khz_tuned.yaml
# The state estimator is config/overlays/rig_1khz_kalman.yaml's (the same six values);
# the gains and the basis (31 functions) are trial 94 of
#   nice -n 10 .venv/bin/python bench/tuned_gains_search.py --budget 96 --batch 32 --seed 7
# a search on the full rig of bench/full_rig.py (a rig's clock, wire and motor
# Coulomb friction) with the four rig files' targets as constraints: 2.21-2.36e-3
# rad on the full rig (seeds 0-2), at most 2.80e-3 over the four files, no
# clipped step in the last 2 s of 8 s; figures in doc/tuning.md ("The full rig:
# what its error is made of"). It replaced fjr tune's trial 18 (15 functions,
# 2.98e-3 at worst over the files, 3.05-3.26e-3 on the full rig).
# config/rig_1khz*.yaml carry these same values in their controller sections,
# so on top of them this file changes nothing; it is kept for a rig file of
# your own.
fjr_controller:
  ros__parameters:
    state_estimator: kalman
    state_estimator_encoder_counts: 4096
    state_estimator_angle_noise: 1.0
    state_estimator_torque_noise: 0.02
    state_estimator_delay_periods: 1
    state_estimator_period: 1.0e-3
    lambda: 134.3023983589708
    eta: 57.0166686483604
    gamma_f: 2111.785290893228
    accel_bias_gain: 645.8363309570799
    accel_bias_observer_gain: 264.49198075773967
    adaptation_leakage: 0.28189272854732356
    basis_count: 31
    basis_period: 1.2566370614359172
