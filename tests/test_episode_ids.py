"""Episode ids and random streams when a subset's count is raised.

Issue 15 §2, a larger evaluation set: the other episodes keep their ids, streams and bytes.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from ustar.data.generate import compose_dataset_config, generate_dataset
from ustar.data.generation.sampling import OVERFLOW_STRIDE, stream_id, subset_ids
from ustar.data.generation.validate import validate_spec
from ustar.data.verify import verify_dataset


def ids_and_streams(spec: dict) -> dict[str, list[tuple[int, int]]]:
    return {n: [(i, stream_id(spec, i)) for i in subset_ids(spec, n)] for n in spec["subsets"]}


def test_default_ids_are_the_contiguous_blocks() -> None:
    spec = compose_dataset_config([])
    for name, sub in spec["subsets"].items():
        first = sub["first_id"]
        assert subset_ids(spec, name) == list(range(first, first + sub["count"]))
    assert sorted(i for n in spec["subsets"] for i in subset_ids(spec, n)) == list(range(98))


def test_a_raised_test_count_adds_episodes_and_moves_none() -> None:
    base = compose_dataset_config([])
    big = compose_dataset_config(["subsets.test.count=50", "subsets.ood_wind.count=30"])
    validate_spec(big)  # no overlap: the extra episodes overflow their block
    before, after = ids_and_streams(base), ids_and_streams(big)
    for name in base["subsets"]:
        assert after[name][: len(before[name])] == before[name]  # same ids, same streams
    extra = [i for i, _ in after["test"][10:]]
    assert extra == [49 * OVERFLOW_STRIDE + k for k in range(10, 50)]
    # every episode its own stream, except the stored-noise twins of test
    streams = [s for n, rows in after.items() if n != "ood_noise" for _, s in rows]
    assert len(streams) == len(set(streams))
    assert [s for _, s in after["ood_noise"]] == [i for i, _ in after["test"][:10]]


def shas(root: Path) -> dict[int, str]:
    manifest = json.loads((root / "manifest.json").read_text())
    return {e["id"]: e["sha256"] for e in manifest["episodes"]}


@pytest.mark.jsbsim
def test_a_raised_test_count_leaves_the_other_episodes_bytes_unchanged(tmp_path: Path) -> None:
    small = ["episode_s=1.5", "history=10", "subsets.train.count=1", "subsets.val.count=1",
             "subsets.ood_wind.count=1", "subsets.ood_param.count=0",
             "subsets.ood_noise.count=1", "subsets.ood_delay.count=1"]
    a = generate_dataset(compose_dataset_config([*small, "subsets.test.count=10"]),
                         tmp_path / "a", workers=2, progress=False)
    b = generate_dataset(compose_dataset_config([*small, "subsets.test.count=12"]),
                         tmp_path / "b", workers=2, progress=False)
    sa, sb = shas(a), shas(b)
    assert set(sb) - set(sa) == {49 * OVERFLOW_STRIDE + 10, 49 * OVERFLOW_STRIDE + 11}
    assert {i: sb[i] for i in sa} == sa  # every earlier episode byte-identical
    assert len(set(sb.values())) == len(sb)  # the new episodes are new flights
    assert verify_dataset(b) == []  # the verifier knows the overflow ids
