# A 1 kHz realtime run (the realtime benchmark's scenario): the report's
# gains diverge at 1 ms (eta T = 2), so lambda, eta and gamma_f are lower and
# the reference starts smoothly from the measured angle. Offline:
#   .venv/bin/fjr simulate config/realtime_1khz.yaml  (RMS error ~0.05 rad)
#   ros2 run fjr_control fjr_plant_sim --ros-args --params-file config/realtime_1khz.yaml
#   ros2 run fjr_control fjr_controller --ros-args --params-file config/realtime_1khz.yaml
fjr_controller:
  ros__parameters:
    control_mode: asmc
    lambda: 60.0
    eta: 200.0
    basis_type: fourier
    basis_count: 300
    basis_period: 5.026548245743669
    gamma_f: 1.0e+3
    gamma_m: 1.0e-9
    robust_gain: 0.0
    effort_limit: 10.0
    pi_kp: 2.0
    pi_ki: 0.001
    reference_offset: 6.283185307179586
    reference_amplitude: 6.283185307179586
    reference_frequency: 5.0
    reference_ramp_time: 0.5
    model_feedforward: false
    mass: 0.2
    com_length: 0.02
    link_inertia: 1.35e-4
    stiffness: 7.47
    rotor_inertia: 2.16e-3
    gravity: 9.81
    # Answer only the newest state if the controller falls behind (stale states are useless in realtime).
    state_queue_depth: 1

fjr_plant_sim:
  ros__parameters:
    mode: realtime
    period: 1.0e-3
    initial_state: [0.0, 0.0, 0.0, 0.0]
    duration: 10.0
    effort_limit: 10.0
    command_timeout: 0.005
    # 4 RK4 sub-steps per 1 ms period (the default 2.5e-5 s would spend most of the period integrating).
    max_step: 2.5e-4
    mass: 0.2
    com_length: 0.02
    link_inertia: 1.35e-4
    stiffness: 7.47
    rotor_inertia: 2.16e-3
    gravity: 9.81
