# @package model.net.uncertainty
# Gaussian head: log-variance per state, floored at log(min_std^2) (units of one-step increments)
hidden: 128
min_std: 1.0e-3
init_std: 0.5
