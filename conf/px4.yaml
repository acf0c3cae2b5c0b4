# PX4 ULog -> ustar dataset (SPEC §5).  python -m ustar.data.px4 input=DIR_OR_FILES root=OUT
# Every choice the converter makes is here; docs/real-flight.md explains each one.
input: ???            # a folder (searched for *.ulg, recursively) or a list of .ulg files
root: ???             # output dataset folder (manifest.json + <subset>/episode_NNNN.parquet)
subset: px4           # subset name of every episode
overwrite: false      # replace an earlier conversion in `root` (only once the new one succeeded)

rate_hz: 50           # common clock (SPEC §5), same as the simulated episodes

# Topic names as PX4 logs them; `required` must all be present or the log is excluded.
topics:
  local_position: vehicle_local_position
  attitude: vehicle_attitude
  rates: vehicle_angular_velocity
  servos: actuator_servos
  motors: actuator_motors
  wind: airspeed_wind
required: [local_position, attitude, rates, servos, motors, wind]

# Longest time between two consecutive samples of a topic that is still bridged
# (interpolated or held). Sources log at 10-50 Hz; a tolerance of about three nominal
# sample intervals passes ordinary logger jitter and splits at real dropouts.
gap_tolerance_s:
  local_position: 0.3   # 10 Hz
  attitude: 0.15        # 20 Hz
  rates: 0.06           # 50 Hz
  servos: 0.3           # 10 Hz
  motors: 0.3           # 10 Hz
  wind: 3.0             # 1 Hz

# Time base: PX4's `timestamp_sample` (when the sensor sample was taken) where logged and
# non-zero, else `timestamp` (publication time). Rows with both zero are dropped.
prefer_timestamp_sample: true

# Position: `logged` = vehicle_local_position x,y,z; `integrated` = trapezoid of the NED
# velocity as in the simulated episodes (SPEC §1.1). Both relative to the segment start.
position: logged

# Segments: runs of samples where every topic is fresh, estimator flags valid, no reset
# and the actuators are finite (NaN = disarmed); shorter runs are dropped.
min_segment_s: 20.0
# Flight selection, independent of any model: the horizontal ground speed must stay at or
# above this (removes taxi, hand-launch run-up and the time on the ground).
min_ground_speed_mps: 8.0
# Estimator validity flags of vehicle_local_position that must be true.
validity_flags: [xy_valid, z_valid, v_xy_valid, v_z_valid]
# Reset counters that split a segment when they change.
reset_counters:
  local_position: [xy_reset_counter, z_reset_counter, vxy_reset_counter, vz_reset_counter,
                   heading_reset_counter]
  attitude: [quat_reset_counter]

# How a log is treated when pyulog reports corruption (bytes skipped to a sync message),
# and when the last message is cut off (typical of a power loss at the end of a flight).
exclude_corrupt: true
exclude_truncated: false

wind:
  field_north: windspeed_north
  field_east: windspeed_east
  # airspeed_wind.source values that mean "fused a real airspeed sensor"
  # (SOURCE_AS_SENSOR_1..3); 0 = synthetic sideslip only.
  real_sources: [1, 2, 3]
  # Without an instance with a real source: false = exclude the log; true = use the
  # sideslip-only estimate and say so in the manifest.
  allow_beta_only: false

mapping:
  # Surfaces from the control-allocation parameters CA_SV_CS<i>_{TYPE,TRQ_R,TRQ_P,TRQ_Y,TRIM}:
  # axis command = sum_i TRQ_axis_i (servo_i - TRIM_i) / sum_i |TRQ_axis_i|, i.e. the
  # normalised torque command, +-1 at full deflection of every channel on that axis.
  # Override for logs without those parameters (or to force another mapping): a list,
  # one entry per servo channel, e.g. [{trq_r: -0.5}, {trq_r: 0.5}, {trq_p: 1.0}, {trq_y: 1.0}]
  # (missing keys are 0).
  surfaces: null
  use_override: when_missing   # when_missing | always
  # PX4 torque commands are in FRD (+ roll right, + pitch up, + yaw right); ustar's
  # controls follow the JSBSim c172x commands, measured there: +elevator pitches the nose
  # down, +aileron rolls right, +rudder yaws left. Hence:
  signs: {aileron: 1.0, elevator: -1.0, rudder: -1.0}
  # Throttle = mean of actuator_motors.control over these motor indices; null: the first
  # CA_ROTOR_COUNT motors (a log without that parameter then needs this override).
  motors: null
  # A log whose servo channels do not reach every one of these axes is excluded.
  required_axes: [aileron, elevator, rudder]
  # Parameter names (PX4 control allocator).
  param_count: CA_SV_CS_COUNT
  param_prefix: CA_SV_CS
  param_rotor_count: CA_ROTOR_COUNT
