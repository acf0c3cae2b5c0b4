"""Raw one-step PICP95 and rms(error / std) of a run's model on its train, val and test windows.

Whether the Gaussian head is calibrated where it was fitted (train) and what happens on
episodes it never saw (val, test); one thread, float64 one-step predictions as the evaluation
makes them. Prints JSON.

    python docs/results_data/head_calibration.py RUN_DIR [last|best]
"""

from __future__ import annotations

import json
import sys

import numpy as np
import torch

from ustar.channels import UNCERTAINTY_GROUPS
from ustar.data.episodes import load_dataset
from ustar.eval.evaluate import one_step_predictions
from ustar.metrics.functional import gaussian_z
from ustar.runs import load_run


def main() -> None:
    """Print the JSON object: per subset, windows, PICP95 and rms z, pooled and per group."""
    torch.set_num_threads(1)
    cfg, module, ckpt = load_run(sys.argv[1], sys.argv[2] if len(sys.argv) > 2 else "last")
    data = load_dataset(str(cfg.data.root), verify=False)
    z95 = gaussian_z(0.95)
    out: dict = {"checkpoint": str(ckpt)}
    for subset in ("train", "val", "test"):
        with torch.no_grad():
            pred = one_step_predictions(module.net, data.episodes(subset),
                                        int(cfg.data.history), 4096)
        z = (pred["mean"] - pred["target"]) / pred["std"]
        row = {"windows": len(z), "picp95": float((np.abs(z) < z95).mean()),
               "rms_z": float(np.sqrt((z**2).mean()))}
        for name, cols in UNCERTAINTY_GROUPS.items():
            row[f"picp95/{name}"] = float((np.abs(z[:, cols]) < z95).mean())
            row[f"rms_z/{name}"] = float(np.sqrt((z[:, cols] ** 2).mean()))
        out[subset] = row
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
