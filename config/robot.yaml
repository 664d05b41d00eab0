# ROS parameters of the twowheel_ros graph on the real robot (twowheel_bringup, launch/robot.launch.py).
#
# One section per node. Keys are `/**/<node_name>` so that the file applies in any
# namespace (a plain `<node_name>:` key only matches the node in the root namespace).
# Doubles keep their decimal point: rclpy refuses an integer for a double parameter.
# The physics (wheel radius, masses, motor constants) is not here: it is in the file
# named by `vehicle_params_file` (empty = the installed config/vehicle.yaml).
#
# The payload the tilt filter (sca3000_imu's imu/data, which the controller balances
# on) and the controller's lqr gains are designed for: unset, payload.mass of the
# vehicle file. A robot carrying another payload is told its mass (kg, weighed) in one
# `/**` section that reaches both nodes; a change at run time is designed off the loop
# and taken when ready. Uncomment and set:
# /**:
#   ros__parameters:
#     payload_mass_kg: 0.5

/**/md25_driver:
  ros__parameters:
    vehicle_params_file: ''
    rate: 200.0                 # Hz, encoder sample and command rate
    joint_states_rate: 200.0    # Hz, joint_states and md25/encoder_ticks (the controller takes every sample)
    transport: i2c              # i2c, serial or emulator
    i2c_bus: /dev/i2c-1         # a number or a /dev/i2c-N path
    i2c_address: 88             # 0x58, 7-bit
    serial_port: /dev/ttyUSB0   # serial transport only
    serial_baud: 38400
    emulator_revision: 4        # emulator transport only
    command_timeout: 0.25       # s without a fresh wheel_cmd: 0 V and a WARN
    max_voltage: 12.0           # V, a larger |wheel_cmd| is rejected
    counts_per_rev: 0           # 0 = wheel.encoder_counts_per_rev of the vehicle file
    velocity_filter_tau: 0.01   # s, low-pass on the wheel rate
    error_limit: 5              # failed bus operations in a row before the safe stop
    reconnect_period: 1.0       # s between reconnect attempts in the safe stop
    diagnostics_period: 0.5     # s (battery and currents are read at this period)
    battery_warn_v: 10.5
    accel: 10                   # MD25 acceleration register
    bus_retries: 3
    cycle_deadline: 0.0         # s, bus time of one MD25 cycle, retries included; 0 = 80 % of the period
    invert_left: false
    invert_right: false
    stuck_encoder_volts: 2.0    # V, a wheel driven at least this whose count holds: safe stop
    stuck_encoder_time: 0.2     # s, how long it must hold (the other wheel turning)
    lead_off_volts: 2.0         # V, a motor driven at least this that reads 0 A: safe stop
    lead_off_time: 0.1          # s, how long it must read 0 A
    calibration_file: ''        # twowheel_commission's calibration.yaml (wheel map, senses)

/**/sca3000_imu:
  ros__parameters:
    vehicle_params_file: ''
    rate: 200.0                 # Hz, sample and estimate rate
    imu_raw_rate: 50.0          # Hz, imu/data_raw (tools; the filter uses every sample)
    transport: spidev           # spidev or emulator
    spi_bus: 0
    spi_device: 0
    spi_mode: 0
    spi_speed_hz: 1000000
    variant: ''                 # empty = imu.variant of the vehicle file
    axis_map: ['x', 'y', 'z']   # quoted: YAML 1.1 reads a bare y as true
    burst_read: false           # one frame per axis (the 6-byte burst is unverified on the part)
    revision_check: true        # STATUS and REVID read after every transaction
    unlock_check: true          # STATUS read after the unlock sequence
    startup_delay: 0.02         # s before the first frame
    at_rest_tolerance: 0.15     # g, at start |f| must be 1 g within this (0 = off)
    stuck_limit: 10             # identical samples in a row: stuck data registers (0 = off)
    outlier_magnitude: 1.0      # g, |f| farther than this from 1 g: counted outlier (0 = off)
    outlier_jump: 1.0           # g, a one-sample jump beyond this on an axis: outlier (0 = off)
    calibration_file: ''        # twowheel_commission's calibration.yaml (replaces axis_map)
    frame_id: imu_link
    sensor_timeout: 0.05        # s, older wheel angles are dropped
    command_timeout: 0.25       # s, an older wheel_cmd counts as 0 V
    error_limit: 5
    reconnect_period: 1.0
    quick_reconnect_time: 0.5   # s after a fault with a reconnect every sample (no start-up delay)
    diagnostics_period: 0.5

/**/linear_actuator:
  ros__parameters:
    vehicle_params_file: ''
    rate: 50.0                  # Hz, status poll and payload_joint publish rate
    transport: serial           # serial or emulator
    serial_port: /dev/ttyACM0
    serial_baud: 38400
    link_timeout: 0.05          # s per reply before a retry
    link_retries: 3
    move_rate: 0.0              # steps/s, 0 = actuator.max_step_rate of the vehicle file
    move_accel: 2000.0          # steps/s^2
    homing_rate: 200.0          # steps/s
    home_on_start: true
    watchdog_timeout: 0.5       # s, the board brakes a move after this long without a frame
    error_limit: 5
    reconnect_period: 1.0
    diagnostics_period: 0.5

/**/balance_controller:
  ros__parameters:
    vehicle_params_file: ''
    rate: 200.0                 # Hz, control rate (timer on the node clock)
    lockstep: false             # true only against the sim in lockstep
    compute_on_sample: false    # the drivers sample on their own clocks: run on the timer
    enable_on_start: true       # balance as soon as joint_states and imu/data arrive
    enable_stamped_cmd_vel: false  # true: cmd_vel is geometry_msgs/TwistStamped
    tilt_source: auto           # imu, loop, or auto (imu/data; loop only when stepping per sample without lockstep)
    odom_rate: 50.0             # Hz, odom (navigation and robot_state_publisher)
    state_rate: 50.0            # Hz, balance_controller/state (plots, recorders)
    diagnostics_period: 1.0     # s
    # BalanceLoop tunables (all of them are parameters; `ros2 param list` shows the
    # rest: pd_* gains, lqr_* schedule, estimator_*, cmd_vel_*, payload_*). Unlisted
    # ones keep the loop's defaults, designed from the vehicle file.
    # lqr (the default: the model-designed gains, which kept the six tracking scenarios in
    # the tilt bounds on the realistic rig) or paper_pd (the paper's strategy; doc/control.md).
    controller: lqr
    max_tilt_rad: 0.2617993877991494    # 15 deg: beyond it the supervisor trips (0 V)
    sensor_timeout_s: 0.1       # s, older encoder or tilt data trips
    reference_timeout_s: 0.5    # s, a cmd_vel older than this brakes to zero
    # payload_mass_kg: in the `/**` section at the top, so that sca3000_imu's tilt
    # filter is built for the same payload (telling the controller alone does not
    # make a robot with another payload balance).

/**/wheel_trajectory:
  ros__parameters:
    vehicle_params_file: ''
    scenario: ''                # nothing by default on the robot; step, staged, sine, ...
    reference_file: ''          # CSV or YAML reference; overrides scenario
    duration: 0.0               # s, 0 = the scenario's own
    start_time: -1.0            # s (node clock) of t = 0; < 0 = start_delay after start
    start_delay: 2.0            # s
    rate: 50.0                  # Hz, payload setpoint and cmd_vel stream
    sample_period: 0.02         # s, sampling of smooth references
    enable_stamped_cmd_vel: false
    cmd_vel_tail: 0.5           # s of zero cmd_vel after a script
    publish_disturbances: false # sim/disturbance exists only in the sim
