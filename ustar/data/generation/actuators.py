"""Command path between the controls the model sees and what JSBSim gets (SPEC §1.2, §1.5).

Two stages, both computed on the whole precomputed command sequence (commands do not
depend on the state, so nothing here needs the simulator):

1. `delay_line`: a d-sample FIFO, filled with the trim command, shifts every channel by
   exactly d steps (no JSBSim property delays controls).
2. `BacklashInverse`: the c172x elevator and aileron actuators have hysteresis (backlash).
   Left alone, a doublet leaves the elevator stuck up to 0.05 rad off trim and a 0.01
   sinusoid never moves it. The inverse keeps a model of each actuator's hysteresis state
   and pushes the input to the edge of the band in the direction the surface must move, so
   the surface follows the command from the trimmed surface position (up to the actuator
   lag, which the inverse leaves alone).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence

import numpy as np

DEG_GAIN = 0.01745  # the c172x aerosurface_scale gain (deg -> rad), as written in c172x.xml


def delay_line(commands: np.ndarray, delay: int, fill: np.ndarray) -> np.ndarray:
    """Pass a (T, C) command sequence through a FIFO of `delay` samples.

    Args:
        commands: (T, C) commands in sample order.
        delay: number of samples d >= 0; output[k] = commands[k - d].
        fill: (C,) value the FIFO holds at the start (the trim command).

    Returns:
        (T, C) delayed commands.
    """
    fifo: deque[np.ndarray] = deque([np.asarray(fill, dtype=float)] * delay)
    out = np.empty_like(commands, dtype=float)
    for k, c in enumerate(commands):
        fifo.append(c)
        out[k] = fifo.popleft()
    return out


def surface_rad(n: float, range_deg: Sequence[float]) -> float:
    """JSBSim aerosurface_scale (zero-centred): normalised [-1, 1] -> surface input [rad]."""
    n = min(max(n, -1.0), 1.0)
    return (n * range_deg[1] if n >= 0.0 else -n * range_deg[0]) * DEG_GAIN


def surface_norm(x: float, range_deg: Sequence[float]) -> float:
    """Inverse of `surface_rad`."""
    x = x / DEG_GAIN
    return x / range_deg[1] if x >= 0.0 else -x / range_deg[0]


class BacklashInverse:
    """Inverse-hysteresis compensation for actuators driven by one normalised command.

    Args:
        width_rad: hysteresis width of each actuator [rad].
        range_deg: the aerosurface_scale range [min, max] in deg.
        signs: +1 or -1 per actuator (the right aileron sees the negated command).
        y0: each actuator's hysteresis output after trim [rad].
        x0: each actuator's input after trim [rad].
    """

    def __init__(self, width_rad: float, range_deg: Sequence[float], signs: Sequence[float],
                 y0: Sequence[float], x0: Sequence[float]) -> None:
        self.half = 0.5 * float(width_rad)
        self.range = (float(range_deg[0]), float(range_deg[1]))
        self.signs = [float(s) for s in signs]
        self.y = [float(v) for v in y0]
        self.x = [float(v) for v in x0]
        self.y_trim = list(self.y)

    def run(self, commands: np.ndarray, trim_command: float) -> np.ndarray:
        """Compensated (T,) command sequence for a (T,) normalised command sequence.

        The wanted surface is the trimmed surface plus the command's offset from trim; each
        step the needed input is the band edge in the direction of motion (or the present
        input if the surface must stay), the actuators' needs are averaged into one command,
        and the hysteresis model advances with what that command really gives.
        """
        rng, half, signs = self.range, self.half, self.signs
        base = [surface_rad(s * trim_command, rng) for s in signs]
        out = np.empty(len(commands))
        for k, n in enumerate(commands.tolist()):
            total = 0.0
            for i, s in enumerate(signs):
                want = self.y_trim[i] + surface_rad(s * n, rng) - base[i]
                if want > self.y[i]:
                    need = want + half
                elif want < self.y[i]:
                    need = want - half
                else:
                    need = self.x[i]
                total += s * surface_norm(need, rng)
            n_out = min(max(total / len(signs), -1.0), 1.0)
            out[k] = n_out
            for i, s in enumerate(signs):
                x = surface_rad(s * n_out, rng)
                self.x[i] = x
                # JSBSim's hysteresis: the output moves only when the input leaves the band
                self.y[i] = min(max(self.y[i], x - half), x + half)
        return out
