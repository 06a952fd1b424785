# fjr tune's setting for the 1 kHz, 2 N m rig files, on top of any of them
# (the fjr_controller section only):
#   ros2 run fjr_control fjr_controller --ros-args --params-file my_rig_1khz.yaml \
#       --params-file config/overlays/rig_1khz_tuned.yaml
# The state estimator is config/overlays/rig_1khz_kalman.yaml's (the same six values);
# the gains and the basis are trial 18 of:
#   fjr tune config/rig_1khz.yaml config/rig_1khz_model_error.yaml config/rig_1khz_periodic_load.yaml config/rig_1khz_noisy.yaml --params-file config/overlays/rig_1khz_kalman.yaml --perturbations 0 --budget 256 --batch 64 --basis 15@2pi/5 --basis 61@2pi/5 --max-clipped 0 --report tune-report --output tuned.yaml
# (two processes of that command ran at once on one storage, 320 trials; trial
# 18 is of the seeded first round: one process with --budget 64 chooses the same
# values.) Worst RMS error 2.98e-3 rad over the four files, no clipped step in
# the last 2 s of 8 s; figures in doc/tuning.md ("Results at 1 kHz and 2 N m").
# config/rig_1khz*.yaml now carry these same values in their controller
# sections (that command ran on their hand-tuned versions, now
# test/fixtures/handtuned/), so on top of them this file changes nothing; it is
# kept for a rig file of your own, and as the file fjr tune --output wrote.
fjr_controller:
  ros__parameters:
    state_estimator: kalman
    state_estimator_encoder_counts: 4096
    state_estimator_angle_noise: 1.0
    state_estimator_torque_noise: 0.03
    state_estimator_delay_periods: 1
    state_estimator_period: 1.0e-3
    lambda: 138.48953028541507
    eta: 15.789451393378842
    gamma_f: 4966.111413793927
    accel_bias_gain: 411.754085914205
    accel_bias_observer_gain: 93.39946743209006
    adaptation_leakage: 0.06521786755285162
    basis_count: 15
    basis_period: 1.2566370614359172
