"""PX4 conversion throughput and peak memory (SPEC §5, issue #5).

Writes a fixture log of a synthetic flight (default 35 min) at PX4's logging rates, padded
with a high-rate filler topic that the converter does not read, to the size of an IDF-DS
session (120-170 MB), then converts it in a fresh process and reports seconds of flight
converted per second and that process's peak resident memory.

    python benchmarks/px4.py [--minutes 35] [--filler-mb 150] [--work DIR]
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from hydra import compose, initialize_config_dir

from ustar.cli.px4 import arguments
from ustar.data.px4.convert import convert_dataset
from ustar.data.px4.fixtures import episode_topics, synthetic_episode, write_fixture

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.px4_fixture import FIXTURE  # noqa: E402  (the fixture logs' settings, as the tests')

CONF = str(ROOT / "conf")
FILLER = "sensor_combined_filler"
FILLER_FIELDS = [("uint64_t", "timestamp"), ("float[16]", "data")]


def make_log(path: Path, minutes: float, filler_mb: float) -> float:
    """Write the benchmark log; returns its flight duration in seconds."""
    with initialize_config_dir(version_base="1.3", config_dir=CONF):
        cfg = compose("px4", overrides=["input=unset", "root=unset"])
    fixture = FIXTURE
    ep = synthetic_episode(fixture["synthetic"], minutes * 60.0, float(cfg.rate_hz))
    log = episode_topics(ep, fixture, cfg.mapping)
    if filler_mb > 0:
        row = 3 + 2 + 8 + 16 * 4  # message header + msg_id + body
        n = int(filler_mb * 1e6 / row)
        filler = np.zeros(n, [("timestamp", "<u8"), ("data", "<f4", (16,))])
        filler["timestamp"] = int(fixture["start_us"]) + np.linspace(
            0, minutes * 60e6, n).astype(np.uint64)
        filler["data"] = np.random.default_rng(0).standard_normal((n, 16))
        log.topics[FILLER] = {0: filler}
        log.formats[FILLER] = FILLER_FIELDS
    write_fixture(path, log)
    return float(ep.t[-1])


def convert_only(log: Path, root: Path) -> None:
    """Child process: convert and print timing and peak memory as JSON."""
    with initialize_config_dir(version_base="1.3", config_dir=CONF):
        cfg = compose("px4", overrides=[f"input={log}", f"root={root}", "overwrite=true"])
    t0 = time.perf_counter()
    manifest = convert_dataset(**arguments(cfg))
    wall = time.perf_counter() - t0
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: KiB
    print(json.dumps({"wall_s": wall, "peak_rss_mb": peak_mb,
                      "episodes": len(manifest["episodes"]),
                      "samples": sum(s["samples"] for s in manifest["sources"][0]["segments"]
                                     if s["kept"]),
                      "status": manifest["sources"][0]["status"]}))


def main() -> None:
    """Parse arguments, write the log, convert it in a child process and report."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=35.0)
    ap.add_argument("--filler-mb", type=float, default=150.0)
    ap.add_argument("--work", type=Path, default=None)
    ap.add_argument("--convert-only", nargs=2, type=Path, metavar=("LOG", "ROOT"))
    ap.add_argument("--make-only", type=Path, metavar="LOG")
    args = ap.parse_args()
    if args.convert_only:
        convert_only(*args.convert_only)
        return
    if args.make_only:
        t0 = time.perf_counter()
        flight_s = make_log(args.make_only, args.minutes, args.filler_mb)
        print(json.dumps({"flight_s": flight_s, "write_s": time.perf_counter() - t0}))
        return
    work = args.work or Path(tempfile.mkdtemp(prefix="px4bench_"))
    work.mkdir(parents=True, exist_ok=True)
    log = work / "bench.ulg"
    # Both steps in fresh processes: Linux keeps a process's peak RSS across fork + exec,
    # so a parent that had held the fixture arrays would inflate the converter's number.
    made = subprocess.run([sys.executable, __file__, "--make-only", str(log), "--minutes",
                           str(args.minutes), "--filler-mb", str(args.filler_mb)],
                          capture_output=True, text=True, check=True)
    info = json.loads(made.stdout.strip().splitlines()[-1])
    flight_s, write_s = info["flight_s"], info["write_s"]
    out = subprocess.run([sys.executable, __file__, "--convert-only", str(log),
                          str(work / "out")], capture_output=True, text=True, check=True)
    res = json.loads(out.stdout.strip().splitlines()[-1])
    print(f"log: {log} ({log.stat().st_size / 1e6:.1f} MB, {flight_s / 60:.1f} min of flight, "
          f"written in {write_s:.1f} s)")
    print(f"converted: {res['episodes']} episode(s), {res['samples']} samples, "
          f"status {res['status']}")
    print(f"conversion wall time {res['wall_s']:.2f} s -> "
          f"{flight_s / res['wall_s']:.0f} s of flight per second")
    print(f"peak RSS of the converting process: {res['peak_rss_mb']:.0f} MB")


if __name__ == "__main__":
    main()
