# The estimated-wind model of data.inputs.wind=estimated (ustar/data/inputs.py estimated_wind,
# docs/data.md "Input modes"): estimate = lag(true wind, tau) + bias + white noise, seeded per
# (dataset seed, episode id). Sizes: PX4's airspeed_selector wind estimator publishes only the
# horizontal wind with an error variance (uORB AirspeedWind: windspeed_north/east,
# variance_north/east, docs.px4.io msg_docs/AirspeedWind) and fuses sideslip with
# ASPD_BETA_NOISE = 0.3 rad by default (PX4 v1.11 parameter reference); neither page states a
# typical error, so the three sizes below are our order-of-magnitude assumption, not quoted.
tau_s: 5.0          # first-order lag of the estimator [s]
bias_sd_mps: 0.5    # sd of a constant bias per episode and axis [m/s]
noise_sd_mps: 0.3   # sd of white noise per sample and axis [m/s]
vertical: false     # PX4 estimates no vertical wind: the estimate's wind_d is 0
