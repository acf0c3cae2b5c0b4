"""Check a dataset folder against its manifest: ``python -m ustar.data.verify root=DIR``.

Names every problem (missing, truncated or modified file, missing column, wrong length,
a non-finite value where none may be, episodes missing from the manifest) and prints the
command that repairs the folder.
"""

from __future__ import annotations

from pathlib import Path

import pyarrow.parquet as pq

from ustar.data.episodes import (
    COLUMNS,
    REQUIRED_COLUMNS,
    Episode,
    check_dataset,
    nonfinite_problem,
    read_manifest,
)
from ustar.data.generation.sampling import subset_ids


def verify_dataset(root: str | Path, checksums: bool = True) -> list[str]:
    """Every problem of a dataset folder (empty list: the folder matches its manifest)."""
    root = Path(root)
    manifest = read_manifest(root)
    problems = check_dataset(root, checksums=checksums)
    bad = {p.split(":")[0] for p in problems}
    config = manifest.get("config") or {}
    expected_rows = None
    if "episode_s" in config and "dt" in config:
        expected_rows = round(config["episode_s"] / config["dt"]) + 1
    ids = {e["id"] for e in manifest["episodes"]}
    subsets = manifest.get("subsets")  # a PX4 conversion lists names only
    for name, sub in (subsets if isinstance(subsets, dict) else {}).items():
        wanted = subset_ids(config, name) if name in config.get("subsets", {}) \
            else range(sub["first_id"], sub["first_id"] + sub["count"])
        missing = [i for i in wanted if i not in ids]
        if missing:
            problems.append(f"manifest: subset {name} lacks episode ids {missing}")
    for entry in manifest["episodes"]:
        if entry["file"] in bad or not entry.get("sha256"):
            continue
        path = root / entry["file"]
        try:
            table = pq.read_table(path)
        except Exception as err:
            problems.append(f"{entry['file']}: unreadable Parquet ({err})")
            continue
        absent = [c for c in COLUMNS if c not in table.column_names]
        if absent:
            problems.append(f"{entry['file']}: missing columns {absent}")
        if not set(REQUIRED_COLUMNS) - set(table.column_names):
            nonfinite = nonfinite_problem(Episode.from_table(table, entry["id"], entry["subset"]))
            if nonfinite is not None:
                problems.append(f"{entry['file']}: {nonfinite}")
        if expected_rows is not None and table.num_rows != expected_rows:
            problems.append(f"{entry['file']}: {table.num_rows} rows, expected {expected_rows}")
        if entry.get("params") is None:
            problems.append(f"{entry['file']}: manifest has no sampled parameters")
    return problems


if __name__ == "__main__":  # python -m ustar.data.verify: the app is ustar.cli.verify
    from ustar.cli.verify import main

    main()
