# The report's experiment (NSC 90-2212-E-011-056, section 4), for both nodes:
#   ros2 run fjr_control fjr_plant_sim --ros-args --params-file config/paper.yaml
#   ros2 run fjr_control fjr_controller --ros-args --params-file config/paper.yaml
# The report gives lambda, eta, 300 Fourier terms, yd = 2 pi + 2 pi sin(5 t)
# and x(0) = 0. It gives no adaptation gains, basis period, sample period or
# torque limit; ours are below, each with its reason.
fjr_controller:
  ros__parameters:
    control_mode: asmc
    lambda: 700.0
    eta: 2000.0
    basis_type: fourier
    basis_count: 300
    # Longer than the 4 s run (four periods of yd), so each instant of the run
    # is learnt once, as in the report; with T = 2 pi/5 the huge start-up
    # transient learnt at t ~ 0 comes back every period.
    basis_period: 5.026548245743669
    gamma_f: 1.0e+6
    gamma_m: 1.0e-9
    robust_gain: 0.0
    # The report's loop has no torque limit: t = 0 asks for ~1.7e+5 N m.
    effort_limit: 1.0e+6
    pi_kp: 2.0
    pi_ki: 0.001
    reference_offset: 6.283185307179586
    reference_amplitude: 6.283185307179586
    reference_frequency: 5.0
    reference_ramp_time: 0.0
    # Nominal parameters = the report's rig: the uncertainty is that f is
    # treated as an unknown function of time (no model feed-forward).
    model_feedforward: false
    mass: 0.2
    com_length: 0.02
    link_inertia: 1.35e-4
    stiffness: 7.47
    rotor_inertia: 2.16e-3
    gravity: 9.81

fjr_plant_sim:
  ros__parameters:
    mode: lockstep
    # 0.1 ms: the report's gains diverge at 1 ms (eta T = 2).
    period: 1.0e-4
    initial_state: [0.0, 0.0, 0.0, 0.0]
    duration: 4.0
    effort_limit: 1.0e+6
    command_timeout: 0.0
    mass: 0.2
    com_length: 0.02
    link_inertia: 1.35e-4
    stiffness: 7.47
    rotor_inertia: 2.16e-3
    gravity: 9.81
