"""What bounds the full protocol on this machine: the time left if one part cost nothing.

Two what-ifs behind docs/training.md's "What bounds the full protocol on a CPU" (issue 11's
2-core targets):

1. ``--experiment E`` (default E5sr): `benchmarks/train.py`'s full-protocol estimate of E
   (every stage's measured step time times the full dataset's batches per epoch, plus the
   validation pass of every epoch), as it is, with the physics prior's RK4 step replaced by
   a stand-in that costs one multiply and keeps the graph connected, with the encoder's GRU
   replaced by one input product (no recurrence), and with both. Each ratio to the first is
   the share of the protocol that no faster prior (or GRU) can remove; applied to a
   measured run (``benchmarks/full_protocol.py``) it bounds what a perfect one would give.
2. The GRU pass of the window encoder (batch 256, 50 samples, hidden 128, the model's input
   width), forward and backward as ``nn.GRU`` runs it, against the matrix products it cannot
   avoid (per sample: the hidden product forward and backward; the weight gradients as one
   product over all samples): the floor a perfectly fused GRU kernel would reach. With the
   GRU-free estimate it gives the share left if every GRU pass ran at that floor.

Neither changes a model: both only time stand-ins. One thread by default (``--threads``),
so that it can run beside a training job; its ratios, not its absolute times, carry over.

    python benchmarks/floors.py                         # E5sr, about 2 minutes
    python benchmarks/floors.py --experiment E5 --json  # about 3 minutes
"""

from __future__ import annotations

import argparse
import contextlib
import json
import time
from unittest import mock

import torch
from torch import Tensor, nn

# benchmarks/ is the script's folder, so on the path: the estimate of benchmarks/train.py
from train import compose_experiment, full_estimate, tiny_dataset, training_batches
from ustar.callbacks.stage_schedule import StageSchedule
from ustar.data.datamodule import FlightDataModule
from ustar.data.generate import compose_dataset_config
from ustar.types import INPUT_DIM


def free_prior(f: nn.Module, state: Tensor, control: Tensor, wind: Tensor, dt: float
               ) -> Tensor:
    """The stand-in for the prior's RK4 step: one multiply, the graph kept connected."""
    return state * 1.0


class FreeGRU(nn.Module):
    """The stand-in for an encoder's ``nn.GRU``: one input product for all samples, no recurrence.

    Same constructor and outputs as ``nn.GRU`` (batch first), so every encoder path (window,
    begin, advance, sequence) runs through it.
    """

    def __init__(self, input_size: int, hidden_size: int, num_layers: int = 1,
                 batch_first: bool = True, dropout: float = 0.0) -> None:
        super().__init__()
        self.num_layers = num_layers
        self.weight = nn.Parameter(torch.randn(hidden_size, input_size) / input_size ** 0.5)

    def forward(self, x: Tensor, h: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """(outputs (B, T, hidden), last hidden state (layers, B, hidden)), as ``nn.GRU``."""
        out = x @ self.weight.t()
        if h is not None:
            out = out + h[-1][:, None]
        return out, out[:, -1][None].expand(self.num_layers, -1, -1)


def gru_floor(batch: int, samples: int, features: int, hidden: int, repeats: int
              ) -> tuple[float, float]:
    """(ms of one nn.GRU pass forward and backward, ms of its unavoidable matrix products)."""
    gru = torch.nn.GRU(features, hidden, batch_first=True)
    x = torch.randn(batch, samples, features)
    grad = torch.randn(batch, samples, hidden)
    h = torch.randn(batch, hidden)
    w = torch.randn(hidden, 3 * hidden)
    w_in = torch.randn(features, 3 * hidden)
    gates = torch.randn(batch, 3 * hidden)
    stacked_x = torch.randn(batch * samples, features)
    stacked_gates = torch.randn(batch * samples, 3 * hidden)
    stacked_h = torch.randn(batch * samples, hidden)

    def gru_pass() -> None:
        (gru(x)[0] * grad).sum().backward()

    def products() -> None:
        stacked_x @ w_in  # the input side of every sample, one product
        for _ in range(samples):
            h @ w  # forward: hidden state times the hidden weights
            gates @ w.t()  # backward: the gate gradients back to the hidden state
        stacked_gates.t() @ stacked_h  # the hidden weights' gradient, one product
        stacked_gates.t() @ stacked_x  # the input weights' gradient
        stacked_gates @ w_in.t()  # the gradient of the inputs

    out = []
    for fn in (gru_pass, products):
        fn()
        start = time.perf_counter()
        for _ in range(repeats):
            fn()
        out.append(1e3 * (time.perf_counter() - start) / repeats)
    return out[0], out[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--experiment", default="E5sr")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--steps", type=int, default=5, help="timed steps per stage")
    parser.add_argument("--root", help="dataset folder (default: generate a tiny one)")
    parser.add_argument("--json", action="store_true", help="also print one JSON line")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    cfg = compose_experiment(args.experiment)
    schedule = StageSchedule([dict(x) for x in cfg.schedule.stages],
                             sequence=int(cfg.schedule.sequence),
                             rollout_starts=int(cfg.schedule.rollout_starts))
    batch = int(cfg.data.batch_size)
    dm = FlightDataModule(args.root or tiny_dataset("floors"), horizon=schedule.max_targets,
                          batch_size=batch)
    dm.setup()
    batches = training_batches(dm, args.steps + 1)
    full = compose_dataset_config()  # the default dataset: what one full-protocol epoch sees
    options = {"sequence": schedule.sequence, "rollout_starts": schedule.rollout_starts}
    gru_free = mock.patch.object(nn, "GRU", FreeGRU)
    prior_free = mock.patch("ustar.models.predictor.rk4_step", free_prior)
    estimates = {}
    for what, patches in (("as it is", ()),
                          ("with the prior's RK4 step replaced by a one-multiply stand-in",
                           (prior_free,)),
                          ("with the encoder's GRU replaced by one input product", (gru_free,)),
                          ("with both stand-ins", (gru_free, prior_free))):
        print(f"{args.experiment} {what}, full protocol estimated from measured steps, "
              f"{torch.get_num_threads()} thread(s):")
        with contextlib.ExitStack() as stack:
            for patch in patches:
                stack.enter_context(patch)
            estimates[what] = full_estimate(args.experiment, dm, batches, args.steps, batch,
                                            full, **options)
    as_is, without, no_gru, neither = estimates.values()
    gru_ms, floor_ms = gru_floor(batch, int(dm.history), INPUT_DIM,
                                 int(cfg.model.net.encoder.hidden), 10)
    # a GRU at its floor: the GRU-free time plus the floor's share of what the GRU costs
    at_floor = no_gru + (as_is - no_gru) * floor_ms / gru_ms
    result = {"experiment": args.experiment, "threads": torch.get_num_threads(),
              "estimate_s": round(as_is, 1), "free_prior_share": round(without / as_is, 4),
              "free_gru_share": round(no_gru / as_is, 4),
              "free_prior_and_gru_share": round(neither / as_is, 4),
              "gru_pass_ms": round(gru_ms, 2), "gru_products_ms": round(floor_ms, 2),
              "gru_at_floor_share": round(at_floor / as_is, 4)}
    print(f"share of the protocol left with a free prior: {result['free_prior_share']:.3f}; "
          f"with a free GRU: {result['free_gru_share']:.3f}; with both: "
          f"{result['free_prior_and_gru_share']:.3f}")
    print(f"window GRU pass (batch {batch}, {dm.history} samples, hidden "
          f"{cfg.model.net.encoder.hidden}) forward + backward: "
          f"{gru_ms:.1f} ms; its matrix products alone: {floor_ms:.1f} ms "
          f"({floor_ms / gru_ms:.2f} of it); share left with every GRU at that floor: "
          f"{result['gru_at_floor_share']:.3f}")
    if args.json:
        print(json.dumps(result))


if __name__ == "__main__":
    main()
