# The evaluation protocol of SPEC §4: every choice the paper leaves open (docs/evaluation.md).
defaults:
  - /data/inputs/wind_estimate@inputs.wind_estimate
  - _self_

subsets: [test, ood_wind, ood_param, ood_delay, ood_noise]
diagnostic_subsets: [ood_noise]     # the stored-noise diagnostic control under clean inputs; a robustness result under observed ones
inputs:                             # what the model reads (ustar/data/inputs.py, docs/data.md "Input modes"); another mode than the run's writes to eval/inputs=<modes>/
  states: null                      # clean | observed; null: the run's training mode
  wind: null                        # true | estimated | withheld; null: the run's training mode
                                    # wind_estimate (defaults above): used when the run records none
reencode_every: null                # stateful runs (E5s): rollout steps between re-encodings of the trailing window, or never; null: the run's own (model.net.encoder.reencode_every); another value writes to eval/reencode=<R>/
batch_size: 4096                    # one-step windows per forward pass (no effect on results)
horizons_s: [0.5, 1, 2, 5, 10, 20]  # standard 0.5 1 2 5 s, extended 10 20 s
divergence:                         # a rollout state beyond any bound is "diverged" from then on
  max_abs_velocity_mps: 150.0       # |u|, |v|, |w|
  max_abs_rate_radps: 10.0          # |p|, |q|, |r|
  max_abs_phi_theta_rad: 3.1416     # |phi|, |theta|
  max_position_error_m: 5000.0      # distance from the recorded position
maneuver:                           # score = tanh(w |omega|/omega_ref + (1-w) |a|/a_ref)
  rate_scale_radps: 0.1
  accel_scale_mps2: 1.0
  rate_weight: 0.5
  quantile: 0.75                    # samples at or above the episode's 75th percentile
  merge_gap_s: 0.10
  min_duration_s: 0.20
  fast_states: [v, w, p, q, r]
uncertainty:
  picp_coverages: [0.90, 0.95]
  mpiw_coverage: 0.95
  calibration_levels: {start: 0.05, stop: 0.95, step: 0.05}
calibration:                        # post-hoc one-step calibration, fitted on val only (docs/uncertainty.md)
  method: scale                     # scale: per-state sigma scale | conformal: per-state quantiles of |e|/sigma | none
  refit: false                      # true: refit and overwrite RUN_DIR/calibration.json
  min_factor: 1.0e-6                # floor of a fitted scale/quantile [sigma]: exact val predictions keep a positive interval
multi_start:                        # rollouts from several starts per episode (docs/evaluation.md "Multi-start rollouts")
  enabled: true                     # deterministic <subset>/ms_... metrics of every run (the grid also serves rollout_uncertainty)
  start_every_s: 5.0                # a start every 5 s from the first warm start, each with its own H-sample history (in the evaluation's input modes)
  horizon_s: 20.0                   # each start rolled 20 s (an episode shorter than that: one start, to its end)
  batch_starts: 64                  # starts per forward pass of the deterministic rollouts: speed only, same results
rollout_uncertainty:                # rollout intervals per horizon and group (docs/uncertainty.md "Rollout uncertainty")
  sampling: auto                    # trajectory sampling in eval.py run=: auto = models with a Gaussian head | true (required) | false
  particles: 32                     # N sampled trajectories per start, advanced as one batch (PETS-style)
  seed: 0                           # seed of the draws (one generator per subset, from seed and name): same seed, same metrics
  coverage: 0.95                    # level of rollout PICP/MPIW/interval score and of the val calibration
  batch_starts: 8                   # starts per forward pass (x particles rows): speed only; it changes which draw goes where
                                    # its starts: the grid of multi_start above
  ensemble_particles: 8             # eval.py ensemble=: sampled trajectories per member that has a Gaussian head
  fan_levels: [0.5, 0.9]            # central bands of the fan chart (fig15)
gate:
  wind_split: median                # high- vs low-wind samples split at the median |wind|
figures:
  enabled: true
  id_episode: null                  # null: the first test episode
  ood_wind_episode: 58              # the paper's representative wind-OOD episode
  states_shown: [u, w, q, theta, pos_d]
  dpi: 120
report:
  digits: 4                         # report.md: significant digits of every real-valued column
cost:
  repeats: 20
  warmup: 3
  batch_sizes: [1, 256]
  rollout_steps: 50                 # steps timed for cost/rollout_ms_per_step
aggregate:                          # python eval.py aggregate=DIR (SPEC §4 "Seeds")
  metrics: [test/one_step_rmse, test/rollout_pos_rmse_m, test/rollout_rmse@20s, test/picp95,
            cost/one_step_ms_b256]
  reference: E5                     # paired differences against this variant
  confidence: 0.95                  # two-sided Student t intervals
  representative_seed: 42           # Table 9 and Figure 12
  hatched: [E6, E7, E8]             # Figure 12: operator variants hatched
  star_margin: 0.03                 # Figure 12: star a minimum >= 3 % below the runner-up
  outlier_ratio: 3.0                # Figures 12 and 14: cut a panel's scale at 3x its median (value printed)
  dpi: 120
