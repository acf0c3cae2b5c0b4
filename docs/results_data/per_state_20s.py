"""Per-state error 20 s after each multi-start of the test episodes, in physical units.

Starts at rows 49, 299, 549 and 799 of every test episode (the first warm start, then every
5 s), each rolled out 1000 steps (20 s) with the Python API (`ustar.Model.simulate`), the
error taken against the recorded state at the end. Prints one line per run and writes the
RMS per state as JSON.

    python docs/results_data/per_state_20s.py OUT.json RUN_DIR [RUN_DIR ...]
"""

from __future__ import annotations

import json
import sys

import numpy as np
import torch

import ustar
from ustar.channels import STATE_NAMES

STARTS = (49, 299, 549, 799)
STEPS = 1000


def main() -> None:
    """Roll out every start of every test episode for each run; print and save the RMS."""
    torch.set_num_threads(1)
    out, runs = sys.argv[1], sys.argv[2:]
    result = {}
    for run in runs:
        model = ustar.load_run(run)
        errors = []
        for frame in ustar.load_dataset(model.config.data.root, ["test"])["test"]:
            for start in STARTS:
                sim = model.simulate(frame, start=start, steps=STEPS)
                truth = frame.loc[start + STEPS, list(STATE_NAMES)].to_numpy(float)
                pred = sim.iloc[-1][[f"{s}_mean" for s in STATE_NAMES]].to_numpy(float)
                errors.append(pred - truth)
        rms = np.sqrt((np.array(errors) ** 2).mean(0))
        result[run] = {"rms": dict(zip(STATE_NAMES, rms.tolist())), "starts": len(errors)}
        print(model.config.name, {k: round(v, 3) for k, v in result[run]["rms"].items()},
              flush=True)
    with open(out, "w") as fh:
        json.dump(result, fh, indent=1)


if __name__ == "__main__":
    main()
