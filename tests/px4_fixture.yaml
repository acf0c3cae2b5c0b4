# PX4 fixture logs (ustar.data.px4.fixtures) for tests and benchmarks/px4.py, and the
# round-trip tolerances tests/test_px4.py checks. Not a converter setting: users never set
# these. The fixtures invert the converter's `mapping` (conf/px4.yaml), so signs and
# parameter names come from there. Logging rates as PX4 logs these topics.
rates_hz: {local_position: 10, attitude: 20, rates: 50, servos: 10, motors: 10, wind: 1}
start_us: 20000000          # boot-to-episode time of the fixture (a multiple of 1/rate_hz)
# The default standard-tail airframe: left/right aileron, elevator, rudder, one motor.
surfaces:
  - {type: 1, trq_r: -0.5}
  - {type: 2, trq_r: 0.5}
  - {type: 3, trq_p: 1.0}
  - {type: 4, trq_y: 1.0}
rotor_count: 1
# A second airspeed_wind instance (source 0, sideslip only) with this bias, which the
# converter must not pick.
beta_only_bias_mps: 3.0
# Synthetic episode (no JSBSim): coordinated turns and doublets around level flight.
synthetic:
  airspeed_mps: 22.0
  bank_rad: 0.35
  bank_period_s: 40.0
  pitch_rad: 0.04
  pitch_amp_rad: 0.03
  pitch_period_s: 9.0
  doublet_every_s: 8.0
  doublet_amp: 0.1
  throttle: 0.6
  throttle_amp: 0.1
  wind_n_mps: 3.0
  wind_e_mps: -2.0
  wind_amp_mps: 1.0
  wind_period_s: 60.0
# Round trip (episode -> ULog at the rates above -> converter), max abs error. Rates,
# held actuators and wind at its 1 Hz samples come back to float32 precision; the rest
# is linear interpolation of 10-20 Hz samples of smooth signals.
tolerance:
  velocity_mps: 0.05
  rates_radps: 1.0e-5
  attitude_rad: 2.0e-3
  position_m: 0.05
  controls: 1.0e-6
  wind_at_samples_mps: 1.0e-5
