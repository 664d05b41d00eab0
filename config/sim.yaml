# ROS parameters of the twowheel_ros graph in simulation (twowheel_bringup --sim,
# launch/sim.launch.py): `sim` stands in for md25_driver, sca3000_imu and
# linear_actuator on exactly their topics and services.
#
# One section per node, keys `/**/<node_name>` so that the file applies in any
# namespace. The sim owns time (publish_clock) and paces itself on a steady wall
# timer, so it runs with use_sim_time false; every other node of the sim graph runs
# with use_sim_time true (in a namespace /ns also remap /clock:=/ns/clock).
# Doubles keep their decimal point: rclpy refuses an integer for a double parameter.
#
# The payload the tilt filter (the sim's ImuIo, standing in for sca3000_imu's) and the
# controller's lqr gains are designed for: unset, payload.mass of the vehicle file,
# which is also the payload the simulated robot carries. Another value, in one `/**`
# section that reaches both nodes, designs them for a payload the simulated robot does
# not carry (a change at run time is designed off the loop and taken when ready):
# /**:
#   ros__parameters:
#     payload_mass_kg: 0.5

/**/sim:
  ros__parameters:
    use_sim_time: false
    vehicle_params_file: ''     # empty = the installed config/vehicle.yaml
    calibration_file: ''        # twowheel_commission's calibration.yaml (accelerometer part)
    control_period: 0.005       # s of simulated time per sample (200 Hz control)
    rate: 200.0                 # Hz (sim time), sim/state and sim/ground_truth
    actuator_rate: 50.0         # Hz (sim time), stepper status poll and payload_joint
    lockstep: false             # true: advance only on the wheel_cmd for the last sample
    lockstep_timeout: 0.5       # s (wall) before an unanswered sample is offered again
    real_time_factor: 1.0       # simulated s per wall s when not in lockstep
    publish_clock: true
    seed: 0
    # initial state
    initial_pitch: 0.0          # rad
    initial_payload: 0.0        # m of stroke
    # realism switches
    ideal_sensors: false        # true: no sensor or MD25 output-stage realism at all
    accel_noise: true
    encoder_quantise: true
    md25_ramp: true
    motor_coulomb: true
    roller_contact: true
    # disturbance and fault switches (the fault_* can be set at run time)
    disturbance_hold: 0.1       # s (sim) one sim/disturbance message acts
    fault_md25_stuck: false
    fault_imu_miso_stuck: false
    fault_stepper_stall: false
    # the device parts, as in md25_driver / sca3000_imu / linear_actuator
    error_limit: 5
    reconnect_period: 1.0       # s (sim)
    diagnostics_period: 0.5     # s (sim)
    command_timeout: 0.25       # s (sim) without a fresh wheel_cmd: 0 V and a WARN
    max_voltage: 12.0
    counts_per_rev: 0           # 0 = the vehicle file's wheel.encoder_counts_per_rev
    velocity_filter_tau: 0.01
    battery_warn_v: 10.5
    accel: 10
    bus_retries: 3
    stuck_encoder_volts: 2.0    # V, a wheel driven at least this whose count holds: safe stop
    stuck_encoder_time: 0.2     # s (sim), how long it must hold (the other wheel turning)
    lead_off_volts: 2.0         # V, a motor driven at least this that reads 0 A: safe stop
    lead_off_time: 0.1          # s (sim), how long it must read 0 A
    frame_id: imu_link
    burst_read: false           # one frame per axis (the 6-byte burst is unverified on the part)
    revision_check: true        # STATUS and REVID read after every transaction
    unlock_check: true          # STATUS read after the unlock sequence
    startup_delay: 0.02         # s before the first frame
    at_rest_tolerance: 0.15     # g, at start |f| must be 1 g within this (0 = off)
    imu_raw_rate: 200.0         # Hz (sim time): every sample, the report plots its naive tilt
    stuck_limit: 10             # identical samples in a row: stuck data registers (0 = off)
    quick_reconnect_time: 0.5   # s (sim) after an SCA3000 fault with a reconnect every sample
    outlier_magnitude: 1.0      # g, |f| farther than this from 1 g: counted outlier (0 = off)
    outlier_jump: 1.0           # g, a one-sample jump beyond this on an axis: outlier (0 = off)
    move_rate: 0.0              # steps/s, 0 = actuator.max_step_rate of the vehicle file
    move_accel: 2000.0
    homing_rate: 200.0
    actuator_home_on_start: false   # the simulated board starts homed
    watchdog_timeout: 0.5       # s (sim), the board brakes a move after this long without a frame

/**/balance_controller:
  ros__parameters:
    use_sim_time: true          # the sim owns time
    vehicle_params_file: ''
    rate: 200.0                 # Hz (sim time), timer mode
    lockstep: false             # twowheel_bringup --sim --lockstep sets it with the sim's
    compute_on_sample: true     # one step per sim sample (no timer phase between them)
    wait_for_trajectory: false  # lockstep: hold sim time at 0 until a wheel_trajectory arrives
    enable_on_start: true
    enable_stamped_cmd_vel: false
    tilt_source: auto           # imu, loop, or auto (imu/data; loop only when stepping per sample without lockstep)
    odom_rate: 50.0             # Hz (sim time)
    state_rate: 200.0           # Hz (sim time): every step, the report scores it
    diagnostics_period: 1.0     # s (wall)
    # BalanceLoop tunables: see config/robot.yaml; unlisted ones keep the loop defaults.
    # lqr (the default: the model-designed gains, which kept the six tracking scenarios in
    # the tilt bounds on the realistic rig) or paper_pd (the paper's strategy; doc/control.md).
    controller: lqr
    max_tilt_rad: 0.2617993877991494    # 15 deg
    sensor_timeout_s: 0.1
    reference_timeout_s: 0.5
    # payload_mass_kg: in the `/**` section at the top, with the sim's tilt filter.

/**/wheel_trajectory:
  ros__parameters:
    use_sim_time: true
    vehicle_params_file: ''
    # '' = none; twowheel_bringup --scenario NAME sets one of: step, staged, sine,
    # payload, push, drive, combined, sweep.
    scenario: ''
    reference_file: ''
    duration: 0.0               # s, 0 = the scenario's own
    start_time: -1.0            # s (sim) of t = 0; < 0 = start_delay after start
    start_delay: 1.0            # s (sim)
    rate: 50.0                  # Hz (sim time)
    sample_period: 0.02
    enable_stamped_cmd_vel: false
    cmd_vel_tail: 0.5
    publish_disturbances: true  # the push scenario pushes the simulated robot
