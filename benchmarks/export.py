"""One-step latency of an exported run: PyTorch eager against TorchScript against onnxruntime.

    python benchmarks/export.py                     # an E5 smoke run on the default dataset
    python benchmarks/export.py --run RUN_DIR       # an existing trained run
    python benchmarks/export.py --threads 2 --rounds 9

Exports the run in both formats (`ustar.export.export_run`, into a temporary folder), then
times the one-step map at batch 1 and 256 on the CPU, with one thread by default (torch and
onnxruntime alike). The three runtimes are timed in interleaved rounds and each keeps its
fastest round (other processes on a shared machine only ever add time), so the ratios are
measured under the same conditions. Target (issue #12): onnxruntime at batch 1 <= 1 ms for
E5 on one core. Latency depends on the architecture, not on the weights, so a smoke run
times like a fully trained one.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import onnxruntime as ort
import torch
from bench_timing import interleaved_s  # benchmarks/ is the script's folder: on the path
from hydra import compose, initialize_config_dir

from ustar.cli.train import run
from ustar.export import INPUT_NAMES, example_inputs, export_run
from ustar.runs import load_run

CONF = str(Path(__file__).resolve().parents[1] / "conf")


def interleaved_ms(fns: dict[str, Callable[[], object]], rounds: int,
                   budget_s: float = 0.2) -> dict[str, float]:
    """Fastest-round mean time per call [ms] of each function, rounds interleaved."""
    return {k: v * 1e3 for k, v in interleaved_s(fns, rounds, budget_s).items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--run", help="a trained run folder (default: make a smoke run)")
    parser.add_argument("--experiment", default="E5", help="the variant of the smoke run")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--rounds", type=int, default=7)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    with tempfile.TemporaryDirectory() as folder:  # the smoke run and both exports
        measure(args, Path(folder))


def measure(args: argparse.Namespace, tmp: Path) -> None:
    """Export the run (or a smoke run made in `tmp`) into `tmp` and print the table."""
    run_dir = args.run
    if run_dir is None:
        with initialize_config_dir(config_dir=CONF, version_base="1.3"):
            cfg = compose("train", overrides=[
                f"experiment={args.experiment}", "budget=smoke", "eval=false",
                f"paths.output_dir={tmp / 'run'}", "trainer.enable_progress_bar=false"])
        run(cfg)
        run_dir = str(tmp / "run")
    files = {}
    for fmt, name in (("onnx", "onestep.onnx"), ("torchscript", "onestep.pt")):
        t0 = time.process_time()
        files[fmt] = export_run(run_dir, fmt, tmp / name)
        print(f"export {fmt}: {time.process_time() - t0:.1f} s CPU")
    config, module, _ = load_run(run_dir)
    net = module.net.eval()
    scripted = torch.jit.load(str(files["torchscript"]))
    options = ort.SessionOptions()
    options.intra_op_num_threads = options.inter_op_num_threads = args.threads
    session = ort.InferenceSession(str(files["onnx"]), options,
                                   providers=["CPUExecutionProvider"])
    print(f"run {run_dir} ({config.name}); torch {torch.__version__}, onnxruntime "
          f"{ort.__version__}; {args.threads} thread(s), float32, best of {args.rounds} "
          "interleaved rounds")
    print("| batch | PyTorch eager [ms] | TorchScript [ms] | onnxruntime [ms] "
          "| TorchScript / eager | onnxruntime / eager |")
    print("|---|---|---|---|---|---|")
    for batch in (1, 256):
        inputs = example_inputs(net, int(config.data.history), batch)
        feed = {n: t.numpy() for n, t in zip(INPUT_NAMES, inputs)}
        with torch.no_grad():
            ms = interleaved_ms({"eager": lambda x=inputs: net(*x),
                                 "torchscript": lambda x=inputs: scripted(*x),
                                 "onnxruntime": lambda f=feed: session.run(None, f)},
                                args.rounds)
        print(f"| {batch} | {ms['eager']:.3f} | {ms['torchscript']:.3f} | "
              f"{ms['onnxruntime']:.3f} | {ms['torchscript'] / ms['eager']:.2f} | "
              f"{ms['onnxruntime'] / ms['eager']:.2f} |")


if __name__ == "__main__":
    main()
