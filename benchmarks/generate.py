"""Time the full default dataset with 1 and all workers, against a bare JSBSim run() loop.

    python benchmarks/generate.py [overrides...]     e.g. episode_s=10

The bare loop is timed before and after every generator run; each run is compared with the
mean of its two neighbours (the machine may be shared).
"""

from __future__ import annotations

import os
import sys
import tempfile
import time

from ustar.data.generate import compose_dataset_config, generate_dataset
from ustar.data.generation import sim
from ustar.frames import FT


def bare_loop(spec: dict, episodes: int) -> float:
    """Seconds for `episodes` x (T-1) bare fdm.run() calls after one trim (no I/O, no reads)."""
    fdm = sim.new_fdm(spec)
    with sim.quiet():
        fdm["ic/vt-kts"] = 100.0
        fdm["ic/h-sl-ft"] = spec["trim"]["altitude_m"] / FT
        fdm.run_ic()
        fdm["propulsion/set-running"] = -1
        fdm["simulation/do_simple_trim"] = 1
    steps = sim.n_samples(spec) - 1
    t0 = time.perf_counter()
    for _ in range(episodes * steps):
        fdm.run()
    return time.perf_counter() - t0


def main(overrides: list[str]) -> None:
    spec = compose_dataset_config(overrides)
    n_eps = sum(s["count"] for s in spec["subsets"].values())
    steps = n_eps * (sim.n_samples(spec) - 1)
    cores = len(os.sched_getaffinity(0))
    # the machine is shared: time the bare loop right before and after every generator run
    # and compare each run with the mean of its two neighbours
    bare = [bare_loop(spec, n_eps)]
    print(f"{n_eps} episodes, {steps} steps; bare run() loop: {bare[0]:.2f} s "
          f"({steps / bare[0]:,.0f} steps/s)")
    for workers in (1, cores):
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            generate_dataset(spec, tmp, workers=workers, progress=False)
            wall = time.perf_counter() - t0
        bare.append(bare_loop(spec, n_eps))
        ref = 0.5 * (bare[-2] + bare[-1])
        print(f"generator, {workers} worker(s): {wall:.2f} s ({steps / wall:,.0f} steps/s), "
              f"{wall / ref:.2f}x the bare loop's time (bare loop before/after: "
              f"{bare[-2]:.2f} / {bare[-1]:.2f} s)")


if __name__ == "__main__":
    main(sys.argv[1:])
