# The JSBSim c172x flight-data set: every constant of SPEC §1 (read by ustar.data.generate).
# This file is self-contained (no interpolations), so it can be included anywhere, e.g. at
# `data.generator` of the training config. Units are in the key names; docs/data.md explains
# every key and how to add a subset.
seed: 42                  # dataset seed: episode i draws from SeedSequence(seed, spawn_key=(i,))
dt: 0.02                  # s, integration step = sample period (set before the model is loaded)
episode_s: 40.0           # s: samples at 0, dt, ..., episode_s
history: 50               # samples; only checked: an episode must hold one window + target
aircraft: c172x           # the bundled JSBSim aircraft (never modified)

trim:                     # SPEC §1.2: level-flight trim
  altitude_m: 1000.0
  airspeed_kt: [90.0, 110.0]      # true airspeed, U[lo, hi]
  heading_deg: [0.0, 360.0]       # U[lo, hi)
  lat_deg: 47.0                   # start point of every episode (geodetic)
  lon_deg: 8.0

perturbation:             # Gaussian perturbation of the trimmed initial state (sd, optional clip)
  u_mps: {sd: 0.5, clip: 1.0}
  v_mps: {sd: 0.2, clip: null}
  w_mps: {sd: 0.2, clip: null}
  p_radps: {sd: 0.01, clip: null}
  q_radps: {sd: 0.01, clip: null}
  r_radps: {sd: 0.01, clip: null}
  phi_rad: {sd: 0.01, clip: 0.03}
  theta_rad: {sd: 0.01, clip: 0.03}
  psi_rad: {sd: 0.02, clip: null}
  pos_d_m: {sd: 1.0, clip: null}

excitation:               # small sinusoid on all four channels, random frequency and phase
  amplitude: {elevator: 0.01, aileron: 0.01, rudder: 0.01, throttle: 0.02}
  freq_hz: [0.1, 0.5]

profile_timing:           # doublets and throttle steps
  start_s: 3.0            # first event
  period_s: [6.0, 10.0]   # time to the next event, U[lo, hi]
  doublet_half_s: 1.0     # +A for 1 s, then -A for 1 s (random sign per event)

profiles:                 # one drawn uniformly per episode; kind: doublet | step | chirp
  elevator_doublet: {kind: doublet, amplitude: {elevator: 0.10}}
  aileron_doublet: {kind: doublet, amplitude: {aileron: 0.10}}
  rudder_doublet: {kind: doublet, amplitude: {rudder: 0.20}}
  throttle_step: {kind: step, amplitude: {throttle: 0.10}}
  multi_axis_chirp:
    kind: chirp
    amplitude: {elevator: 0.08, aileron: 0.05, rudder: 0.05}
    f0_hz: 0.1
    f1_hz: 1.5
    sweep_s: 20.0         # linear sweep f0 -> f1, repeated; starts at profile_timing.start_s

actuators:                # c172x.xml <flight_control> facts (tests compare them with the XML)
  compensate_backlash: true       # make each surface follow the ideal surface (docs/data.md)
  settle_tol_rad: 2.0e-4          # the lag's one-step resync is taken once |d ideal| <= this
  # per surface: aerosurface_scale range, then FGActuator: lag, rate limit, hysteresis,
  # bias, clip (0 / null = absent). The right aileron is the left one on the negated command.
  elevator: {range_deg: [-28.0, 23.0], lag_per_s: 60.0, rate_limit_radps: 0.0,
             hysteresis_width_rad: 0.05, bias_rad: 0.002, clip_rad: [-0.34, 0.34]}
  aileron: {range_deg: [-20.0, 15.0], lag_per_s: 0.0, rate_limit_radps: 1.57,
            hysteresis_width_rad: 0.005, bias_rad: 0.0, clip_rad: [-0.35, 0.26]}
  rudder: {range_deg: [-16.0, 16.0], lag_per_s: 0.0, rate_limit_radps: 0.0,
           hysteresis_width_rad: 0.0, bias_rad: 0.0, clip_rad: null}   # no actuator

noise:                    # SPEC §1.4: obs = state + N(0, (m * sd)^2)
  sd: {velocity_mps: 0.1, rates_radps: 0.005, attitude_rad: 0.005, position_m: 0.5}
  availability: 0.98      # P(obs_available = 1) per sample

envelope:                 # every episode is checked; a violation is an error, never a bad file
  alpha_deg: [-10.0, 14.0]        # air-relative angle of attack (c172x stalls at about 16 deg)
  airspeed_kt: [60.0, 140.0]
  altitude_m: [700.0, 1300.0]
  max_abs_phi_deg: 60.0

# SPEC §1.5 (our Table 3). Ranges are [lo, hi] for U[lo, hi]; delay_steps is an integer
# range U{lo..hi}. stream_from: take the random stream of the same-index episode of another
# subset, so the episode differs from it only where this subset's settings differ.
subsets:
  train:
    first_id: 0
    count: 40
    wind_mean_ne_mps: [-2.0, 2.0]
    wind_mean_d_mps: [-0.2, 0.2]
    wind_sd_ne_mps: [0.1, 0.8]
    wind_sd_d_mps: [0.05, 0.4]
    wind_tau_s: [1.0, 5.0]
    mass_inertia_scale: [0.98, 1.02]
    aero_scale: [0.98, 1.02]
    density_scale: [0.98, 1.02]
    delay_steps: [0, 0]
    noise_multiplier: 1.0
    profiles: null          # null: all profiles
    stream_from: null
  val:
    first_id: 40
    count: 8
    wind_mean_ne_mps: [-2.0, 2.0]
    wind_mean_d_mps: [-0.2, 0.2]
    wind_sd_ne_mps: [0.1, 0.8]
    wind_sd_d_mps: [0.05, 0.4]
    wind_tau_s: [1.0, 5.0]
    mass_inertia_scale: [0.98, 1.02]
    aero_scale: [0.98, 1.02]
    density_scale: [0.98, 1.02]
    delay_steps: [0, 0]
    noise_multiplier: 1.0
    profiles: null
    stream_from: null
  test:
    first_id: 48
    count: 10
    wind_mean_ne_mps: [-2.0, 2.0]
    wind_mean_d_mps: [-0.2, 0.2]
    wind_sd_ne_mps: [0.1, 0.8]
    wind_sd_d_mps: [0.05, 0.4]
    wind_tau_s: [1.0, 5.0]
    mass_inertia_scale: [0.98, 1.02]
    aero_scale: [0.98, 1.02]
    density_scale: [0.98, 1.02]
    delay_steps: [0, 0]
    noise_multiplier: 1.0
    profiles: null
    stream_from: null
  ood_wind:
    first_id: 58
    count: 10
    wind_mean_ne_mps: [-6.0, 6.0]
    wind_mean_d_mps: [-0.5, 0.5]
    wind_sd_ne_mps: [0.8, 2.5]
    wind_sd_d_mps: [0.4, 1.25]
    wind_tau_s: [1.0, 5.0]
    mass_inertia_scale: [0.98, 1.02]
    aero_scale: [0.98, 1.02]
    density_scale: [0.98, 1.02]
    delay_steps: [0, 0]
    noise_multiplier: 1.0
    profiles: null
    stream_from: null
  ood_param:
    first_id: 68
    count: 10
    wind_mean_ne_mps: [-2.0, 2.0]
    wind_mean_d_mps: [-0.2, 0.2]
    wind_sd_ne_mps: [0.1, 0.8]
    wind_sd_d_mps: [0.05, 0.4]
    wind_tau_s: [1.0, 5.0]
    mass_inertia_scale: [0.95, 1.25]
    aero_scale: [0.85, 1.15]
    density_scale: [0.88, 1.12]
    delay_steps: [0, 0]
    noise_multiplier: 1.0
    profiles: null
    stream_from: null
  ood_noise:                # the test episodes again, observed with 5x the noise
    first_id: 78
    count: 10
    wind_mean_ne_mps: [-2.0, 2.0]
    wind_mean_d_mps: [-0.2, 0.2]
    wind_sd_ne_mps: [0.1, 0.8]
    wind_sd_d_mps: [0.05, 0.4]
    wind_tau_s: [1.0, 5.0]
    mass_inertia_scale: [0.98, 1.02]
    aero_scale: [0.98, 1.02]
    density_scale: [0.98, 1.02]
    delay_steps: [0, 0]
    noise_multiplier: 5.0
    profiles: null
    stream_from: test
  ood_delay:
    first_id: 88
    count: 10
    wind_mean_ne_mps: [-2.0, 2.0]
    wind_mean_d_mps: [-0.2, 0.2]
    wind_sd_ne_mps: [0.1, 0.8]
    wind_sd_d_mps: [0.05, 0.4]
    wind_tau_s: [1.0, 5.0]
    mass_inertia_scale: [0.98, 1.02]
    aero_scale: [0.98, 1.02]
    density_scale: [0.98, 1.02]
    delay_steps: [3, 12]     # 0.06-0.24 s
    noise_multiplier: 1.0
    profiles: null
    stream_from: null
