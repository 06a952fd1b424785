# rig_1khz.yaml with a wrong model and a load step (the target case of doc/real-rig.md):
# the true link inertia is 25 % above the nominal, the spring 20 % below,
# the link mass 30 % above (so the true K/I is 36 % below the nominal and
# M g L/I 4 % above), and at t = 4 s the link mass steps up by a further 50 %.
#   fjr simulate config/rig_1khz_model_error.yaml --window 6 8
# The controller section is rig_1khz.yaml's (the searched gains and its Kalman
# estimator; the command is in that file's header): RMS error over the last
# 2 s of 8 s 0.58e-3 rad (the gains before: 1.24e-3; hand-tuned: 1.52e-3,
# doc/tuning.md). On a rig's clock, wire and friction as well (0.5 count of
# angle noise, 50 us of stamp jitter, 1 % of states lost, 0.03 N m of motor
# Coulomb friction: bench/full_rig.py, doc/tuning.md) 1.94-2.18e-3 rad over
# seeds 0-9 with no friction in the nominal model, no clipped step (the gains
# before: 3.05-3.26e-3 over seeds 0-2); with the model and frictions fjr
# identify finds as the nominal, 0.92-0.99e-3 (seeds 0-2).
fjr_controller:
  ros__parameters:
    control_mode: asmc
    # Integral surface (d/dt + lambda)^4 int(e): with a wrong model the
    # computed z3 is biased, and the integral surface turns what is left of
    # that bias into ~4 w delta3/lambda^3 instead of 3 delta3/lambda^2.
    surface: integral
    # lambda, eta, the basis, gamma_f, accel_bias_gain, accel_bias_observer_gain
    # and adaptation_leakage are the search's (above). The state estimator at
    # the end is what lets lambda be 134: on the rig's differenced velocities
    # (1.53 rad/s a count at 1 ms) a lambda of 150 clips 37 % of the steps.
    # Above ~140 the angle noise through the gains clips the command at the
    # reference's torque peaks (doc/tuning.md).
    lambda: 134.3023983589708
    # eta T = 0.057 at 1 ms, far from the eta T = 2 limit of the discretisation.
    # eta also damps the learning loop of f_hat (p^2 + eta p + gamma_f
    # basis_count/basis_period): on differenced velocities eta = 30 chattered
    # with a stiffer true spring than the nominal (doc/real-rig.md); on the
    # estimated state eta = 15.8 did not (K +30 %: 282 N m/s, doc/tuning.md),
    # and here it damps that loop 4x more (eta / (2 sqrt(gamma_f n / T)) 0.12, was 0.03).
    eta: 57.0166686483604
    basis_type: fourier
    # 31 functions = harmonics up to 75 rad/s of the reference period: a motor's
    # Coulomb friction switches with the motor velocity, twice a period, and
    # what it costs the tracking sits at 40-75 rad/s, out of reach of 15
    # functions (35 rad/s; doc/tuning.md, "The full rig").
    basis_count: 31
    basis_period: 1.2566370614359172
    gamma_f: 2111.785290893228
    gamma_m: 0.0
    robust_gain: 0.0
    boundary_layer: 1.0
    # FAT estimate of the nominal model's error in the link acceleration z3
    # (core/bias.py): without it, s -> 0 still leaves e biased by the wrong
    # z3. L >= sqrt(gamma_3 basis_count / basis_period) (126 here) keeps its
    # observer loop damped.
    accel_bias_gain: 645.8363309570799
    accel_bias_observer_gain: 264.49198075773967
    # Bounded adaptation (core/law.py): no update over a clipped step.
    adaptation_on_saturation: freeze
    adaptation_dead_zone: 0.0
    # sigma-modification: bounded estimates whatever the disturbance.
    adaptation_leakage: 0.28189272854732356
    adaptation_normalisation: 0.0
    effort_limit: 2.0
    m_hat_floor: 0.5
    m_hat_ceiling: 2.0
    # FAT learns the residual of the nominal model, not all of f (~1e7).
    model_feedforward: true
    pi_kp: 2.0
    pi_ki: 0.001
    reference_offset: 6.283185307179586
    reference_amplitude: 6.283185307179586
    reference_frequency: 5.0
    # From rest at y = 0 to yd = 2 pi + 2 pi sin(5 t) over 1 s. By inverse
    # dynamics of (5) this reference needs at most 0.51 N m (0.55 N m with the
    # heaviest load of the variants; 1.5 N m with a 0.5 s ramp, 0.41 N m for
    # the sine alone): the rest of the 2 N m is left to the feedback.
    reference_ramp_time: 1.0
    # Kalman filter on the nominal linear part of (5) (core/estimator.py,
    # doc/estimator.md) instead of the rig's differenced velocities: 4096
    # counts per turn, 1 count of angle noise (rig_1khz_noisy.yaml's; more
    # than a 0.5-count rig has), 1 period of delay. Its bandwidth is set by
    # torque_noise against that R: 0.02 N m, below the torque the nominal
    # model misses (the noisy file's gravity, 0.037 N m after the load step),
    # as what it misses is slow and the filter takes the accel-bias estimate
    # as an input. At 0.03 the angle noise came through to the link: 2.21-2.70e-3
    # rad on the full rig over seeds 0-9, 1.94-2.18e-3 at 0.02 (doc/tuning.md).
    state_estimator: kalman
    state_estimator_encoder_counts: 4096
    state_estimator_angle_noise: 1.0
    state_estimator_torque_noise: 0.02
    state_estimator_delay_periods: 1
    state_estimator_period: 1.0e-3
    mass: 0.2
    com_length: 0.02
    link_inertia: 1.35e-4
    stiffness: 7.47
    rotor_inertia: 2.16e-3
    gravity: 9.81

fjr_plant_sim:
  ros__parameters:
    mode: lockstep
    period: 1.0e-3
    initial_state: [0.0, 0.0, 0.0, 0.0]
    duration: 8.0
    effort_limit: 2.0
    command_timeout: 0.0
    encoder_counts: 4096
    velocity_source: difference
    velocity_filter_time: 0.0
    delay_periods: 1
    noise_std: 0.0
    seed: 0
    load_step_time: 4.0
    load_step_factor: 1.5
    load_periodic_amplitude: 0.0
    load_periodic_frequency: 0.0
    mass: 0.26
    com_length: 0.02
    link_inertia: 1.6875e-4
    stiffness: 5.976
    rotor_inertia: 2.16e-3
    gravity: 9.81
