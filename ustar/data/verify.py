"""Check a dataset folder against its manifest: ``python -m ustar.data.verify root=DIR``.

Names every problem (missing, truncated or modified file, missing column, wrong length,
episodes missing from the manifest) and prints the command that repairs the folder.
"""

from __future__ import annotations

import sys
from pathlib import Path

import hydra
import pyarrow.parquet as pq
from omegaconf import DictConfig

from ustar.data.episodes import COLUMNS, DatasetError, check_dataset, read_manifest, regenerate_hint

CONF_DIR = Path(__file__).resolve().parents[2] / "conf"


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
    for name, sub in (manifest.get("subsets") or {}).items():
        wanted = range(sub["first_id"], sub["first_id"] + sub["count"])
        missing = [i for i in wanted if i not in ids]
        if missing:
            problems.append(f"manifest: subset {name} lacks episode ids {missing}")
    for entry in manifest["episodes"]:
        if entry["file"] in bad or not entry.get("sha256"):
            continue
        path = root / entry["file"]
        try:
            meta = pq.read_metadata(path)
        except Exception as err:
            problems.append(f"{entry['file']}: unreadable Parquet ({err})")
            continue
        absent = [c for c in COLUMNS if c not in meta.schema.names]
        if absent:
            problems.append(f"{entry['file']}: missing columns {absent}")
        if expected_rows is not None and meta.num_rows != expected_rows:
            problems.append(f"{entry['file']}: {meta.num_rows} rows, expected {expected_rows}")
        if entry.get("params") is None:
            problems.append(f"{entry['file']}: manifest has no sampled parameters")
    return problems


@hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="verify")
def main(cfg: DictConfig) -> None:
    """Print every problem and exit 1, or print OK and exit 0."""
    try:
        problems = verify_dataset(cfg.root, checksums=cfg.checksums)
        manifest = read_manifest(cfg.root)
    except DatasetError as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(1)
    if problems:
        print(f"dataset {cfg.root}: {len(problems)} problem(s)")
        for p in problems:
            print(f"  {p}")
        print(f"To repair: {regenerate_hint(cfg.root, manifest)}")
        sys.exit(1)
    print(f"dataset {cfg.root}: OK, {len(manifest['episodes'])} episodes match the manifest")


if __name__ == "__main__":
    main()
