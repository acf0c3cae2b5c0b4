"""The default test suite's wall time at two revisions, run side by side (issue 9).

    python benchmarks/suite.py cd9b161 10d268e       # before and after the issue-9 refactor
    python benchmarks/suite.py cd9b161 HEAD --json

Each revision is checked out into a temporary git worktree and its suite (the README's
``-m "not slow"``) runs there with ``--durations=0``, both at once, one torch thread each, so
the two share the machine's load alike. The revision's own ``ustar`` is imported (PYTHONPATH
points at its worktree); the installed dependencies are this environment's.

Prints, per revision, the test count, the wall time and the summed test time, and the summed
time of the tests both revisions have (same node id): the refactor's effect on the same
tests, apart from the tests it added. ``--json`` prints one machine-readable line.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DURATION = re.compile(r"\s*([\d.]+)s (setup|call|teardown)\s+(\S+)")


def durations(log: str) -> dict[str, float]:
    """Seconds per test node id (setup + call + teardown) from pytest's --durations=0 lines."""
    out: dict[str, float] = defaultdict(float)
    for line in log.splitlines():
        m = DURATION.match(line)
        if m:
            out[m.group(3)] += float(m.group(1))
    return dict(out)


def main() -> None:
    """Run both suites side by side and print the comparison."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("before", help="baseline revision (commit, tag, HEAD~3)")
    ap.add_argument("after", help="revision to compare")
    ap.add_argument("--json", action="store_true", help="print one JSON line")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="ustar-suite-") as tmp:
        procs, trees, started = {}, {}, {}
        for name in ("before", "after"):
            rev = getattr(args, name)
            tree = Path(tmp) / name
            subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", "-f",
                            str(tree), rev], check=True, capture_output=True)
            trees[name] = tree
            env = {**os.environ, "PYTHONPATH": str(tree), "OMP_NUM_THREADS": "1",
                   "MKL_NUM_THREADS": "1"}
            started[name] = time.perf_counter()
            procs[name] = subprocess.Popen(
                [sys.executable, "-m", "pytest", "-m", "not slow", "-q", "-p",
                 "no:cacheprovider", f"--basetemp={tmp}/pytest-{name}", "--durations=0",
                 "--durations-min=0"], cwd=tree, env=env, stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT, text=True)
        result: dict[str, dict[str, float | int | str]] = {}
        per_test: dict[str, dict[str, float]] = {}
        for name, proc in procs.items():
            log, _ = proc.communicate()
            wall = time.perf_counter() - started[name]
            summary = [line for line in log.splitlines() if " passed" in line or "failed" in line]
            per_test[name] = durations(log)
            result[name] = {"revision": getattr(args, name), "returncode": proc.returncode,
                            "tests": len(per_test[name]), "wall_s": round(wall, 1),
                            "test_s": round(sum(per_test[name].values()), 1),
                            "summary": summary[-1] if summary else ""}
        for tree in trees.values():
            subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(tree)],
                           check=False, capture_output=True)
    common = sorted(set(per_test["before"]) & set(per_test["after"]))
    same = {n: round(sum(per_test[n][k] for k in common), 1) for n in per_test}
    line = {"before": result["before"], "after": result["after"], "common_tests": len(common),
            "common_before_s": same["before"], "common_after_s": same["after"],
            "common_ratio": round(same["after"] / max(same["before"], 1e-9), 3),
            "wall_ratio": round(float(result["after"]["wall_s"])
                                / max(float(result["before"]["wall_s"]), 1e-9), 3)}
    if args.json:
        print(json.dumps(line))
        return
    for name in ("before", "after"):
        r = result[name]
        print(f"{name:6s} {r['revision']}: {r['tests']} tests, wall {r['wall_s']} s, "
              f"tests {r['test_s']} s ({r['summary']})")
    print(f"the {len(common)} tests both have: {same['before']} s -> {same['after']} s "
          f"(x{line['common_ratio']}); whole suite x{line['wall_ratio']}")
    if any(r["returncode"] for r in result.values()):
        sys.exit(1)


if __name__ == "__main__":
    main()
