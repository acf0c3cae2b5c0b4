"""Three-axis Ornstein-Uhlenbeck wind in NED (SPEC §1.3)."""

from __future__ import annotations

import numpy as np
from scipy.signal import lfilter


def ou_wind(mu: np.ndarray, sigma: np.ndarray, tau: float, dt: float, n: int,
            rng: np.random.Generator) -> np.ndarray:
    """Sample dw = -(w - mu)/tau dt + sigma sqrt(2/tau) dW, started at its mean.

    Uses the exact discretisation w[k+1] = mu + a (w[k] - mu) + sigma sqrt(1 - a^2) n[k],
    a = exp(-dt/tau), so the stationary sd is sigma and the autocorrelation exp(-lag/tau)
    for any dt.

    Args:
        mu: (3,) mean [m/s].
        sigma: (3,) stationary sd [m/s].
        tau: correlation time [s].
        dt: sample period [s].
        n: number of samples.
        rng: the source of the shocks n[k].

    Returns:
        (n, 3) wind [m/s], NED (the direction the air moves to).
    """
    a = np.exp(-dt / tau)
    shocks = rng.standard_normal((n, 3)) * (np.asarray(sigma) * np.sqrt(1.0 - a * a))
    dev = np.zeros((n, 3))
    # dev[k] = a dev[k-1] + shocks[k] for k >= 1, dev[0] = 0, as one linear filter per axis
    # (the same two IEEE operations per sample as the explicit recursion: same bits)
    dev[1:] = lfilter([1.0], [1.0, -a], shocks[1:], axis=0)
    return dev + np.asarray(mu)
