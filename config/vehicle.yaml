# Physical parameters of the twowheel_ros vehicle (the Sheffield rig), SI units.
#
# The one source of truth for the simulator, the tilt estimator and the gain design.
# The schema is in doc/model.md, and doc/hardware.md lists what to measure. Every key is
# required except imu.variant, imu.noise_counts, imu.mounting_pitch, imu.offset_*,
# imu.scale_* and chassis.com_forward_offset; an unknown key is an error.
#
# Values marked ASSUMED are plausible for the described rig but were not measured:
# replace them with measured ones before trusting the gains on a real robot.

wheel:
  radius: 0.05               # Rw, m. Paper: 100 mm wheels.
  track: 0.20                # H, m. ASSUMED: an EMG30/MD25 robot of this size has 0.204 m.
  mass: 0.14                 # Mw, kg. Goher 2016 (same author line, 100 mm wheels).
  spin_inertia: 1.75e-4      # Jw, kg m^2. Goher 2016.
  diametral_inertia: 8.75e-5  # Jwz, kg m^2. Mw Rw^2 / 4.
  encoder_counts_per_rev: 360  # EMG30 encoder counts per wheel revolution, as the MD25 counts.

motor:
  resistance: 7.1            # Ra, ohm. EMG30 identified at the output shaft (public MATLAB model).
  torque_constant: 0.486     # Kt, N m/A. Same source (output shaft).
  back_emf_constant: 0.486   # Ke, V s/rad. Same source, Ke = Kt.
  rotor_inertia: 3.65e-4     # Jm, kg m^2. Same source, referred to the output shaft.
  viscous_friction: 9.31e-4  # b, N m s/rad. Same source.
  coulomb_friction: 0.0746   # tc, N m. Same source (static friction).
  battery_voltage: 12.0      # V_batt, V. Paper (12 V supply).

chassis:
  mass: 1.2                  # Mc, kg. ASSUMED (base plate, motors, MD25, battery, electronics).
  com_height: 0.03           # Lc, m. ASSUMED.
  pitch_inertia: 2.0e-3      # Jc, kg m^2. ASSUMED.
  axial_inertia: 3.0e-3      # Jcz, kg m^2. ASSUMED.
  com_forward_offset: 0.0    # m, optional: COM ahead (+x) of the axis. ASSUMED (commission trim).

lower:
  mass: 0.4                  # Ml, kg. ASSUMED.
  half_length: 0.08          # Ll, m (the lower part is 2 Ll long). ASSUMED.
  pitch_inertia: 8.5e-4      # Jl, kg m^2. ASSUMED.
  axial_inertia: 5.0e-4      # Jlz, kg m^2. ASSUMED.

actuator:
  mass: 0.15                 # Ma, kg. ASSUMED.
  pitch_inertia: 2.0e-5      # Ja, kg m^2. ASSUMED.
  axial_inertia: 1.0e-5      # Jaz, kg m^2. ASSUMED.
  stroke: 0.048              # m. Paper (48 mm travel).
  thrust_limit: 13.3         # N. Paper (holding force).
  lead: 1.2192e-3            # m per revolution (0.0254 mm per step). ASSUMED: check the datasheet.
  steps_per_rev: 48          # Paper (7.5 deg step angle).
  max_step_rate: 500.0       # steps/s. ASSUMED.

upper:
  mass: 0.2                  # Mu, kg. ASSUMED.
  half_length: 0.05          # Lu, m (the upper part is 2 Lu long). ASSUMED.
  pitch_inertia: 1.7e-4      # Ju, kg m^2. ASSUMED.
  axial_inertia: 1.0e-5      # Juz, kg m^2. ASSUMED.

payload:
  mass: 0.5                  # M, kg. ASSUMED (the actuator holds "more than 1.3 kg").
  pitch_inertia: 2.0e-4      # JM, kg m^2. ASSUMED.
  axial_inertia: 2.0e-4      # JMz, kg m^2. ASSUMED.

ground:
  gravity: 9.81              # g, m/s^2.
  yaw_viscous: 0.01          # cv, N m s. ASSUMED (yaw scrub).
  yaw_coulomb: 0.02          # cc, N m. ASSUMED (yaw scrub).

aux_wheels:
  radius: 0.015              # Raw, m. ASSUMED.
  horizontal_offset: 0.10    # D, m. ASSUMED (roller centre ahead of / behind the axle).
  vertical_offset: 0.0       # B, m. ASSUMED.

imu:
  height: 0.10               # r_s, m above the axle. ASSUMED.
  variant: d01               # SCA3000 variant: d01, e02, e04 or e05.
  noise_counts: 3.0          # rms noise per axis, counts. ASSUMED (no datasheet figure found).
  mounting_pitch: 0.0        # rad, optional: sensor pitch on the body about +y (commission imu).
  offset_x: 0.0              # m/s^2, optional: sensor x-axis bias (commission imu).
  offset_y: 0.0              # m/s^2, optional: sensor y-axis bias.
  offset_z: 0.0              # m/s^2, optional: sensor z-axis bias.
  scale_x: 1.0               # optional: sensor x-axis reading per g (commission imu).
  scale_y: 1.0               # optional: sensor y-axis reading per g.
  scale_z: 1.0               # optional: sensor z-axis reading per g.
