"""Generator API, determinism, manifest, resume, corruption and validation (issue #2)."""

from __future__ import annotations

import json
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from hydra import initialize_config_dir
from hydra.core.global_hydra import GlobalHydra

from ustar.data.episodes import COLUMNS, DatasetError, load_dataset, write_episode
from ustar.data.generate import (
    CONF_DIR,
    compose_dataset_config,
    ensure_dataset,
    generate_dataset,
    generate_episode,
    to_spec,
    validate_dataset_config,
)
from ustar.data.generation import sim
from ustar.data.generation.envelope import EnvelopeError
from ustar.data.verify import verify_dataset

pytestmark = pytest.mark.jsbsim

#: 12 one-second episodes: every subset present, two of train
SMALL = ["episode_s=1.5", "history=10", "subsets.train.count=2", "subsets.val.count=1",
         "subsets.test.count=2", "subsets.ood_wind.count=1", "subsets.ood_param.count=2",
         "subsets.ood_noise.count=2", "subsets.ood_delay.count=2"]


@pytest.fixture(scope="module")
def small():
    return compose_dataset_config(SMALL)


@pytest.fixture(scope="module")
def small_root(small, tmp_path_factory):
    return generate_dataset(small, tmp_path_factory.mktemp("ds") / "a", workers=1, progress=False)


def shas(root: Path) -> dict[int, str]:
    manifest = json.loads((root / "manifest.json").read_text())
    return {e["id"]: e["sha256"] for e in manifest["episodes"]}


def test_compose_applies_overrides_inside_and_outside_a_hydra_app():
    cfg = compose_dataset_config(["episode_s=4", "subsets.train.count=2"])
    assert type(cfg) is dict  # the library takes plain arguments
    assert cfg["episode_s"] == 4 and cfg["subsets"]["train"]["count"] == 2 and cfg["seed"] == 42
    assert "root" not in cfg and list(cfg["subsets"]) == ["train", "val", "test", "ood_wind",
                                                          "ood_param", "ood_noise", "ood_delay"]
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        outer = GlobalHydra.instance().hydra
        inner = compose_dataset_config(["seed=7"])
        assert inner["seed"] == 7 and GlobalHydra.instance().hydra is outer


def test_manifest_records_versions_config_params_and_every_column(small, small_root):
    manifest = json.loads((small_root / "manifest.json").read_text())
    assert manifest["jsbsim"] == "1.2.4" and manifest["generator"].startswith("ustar.data.generate")
    assert manifest["config"] == to_spec(small) and manifest["seed"] == 42
    assert manifest["input_timing"] == "row k flies k -> k+1"  # sim._fly's alignment
    ids = [e["id"] for e in manifest["episodes"]]
    assert ids == [0, 1, 40, 48, 49, 58, 68, 69, 78, 79, 88, 89]
    e = manifest["episodes"][-1]
    assert e["file"] == "ood_delay/episode_0089.parquet" and 3 <= e["params"]["delay_steps"] <= 12
    for key in ("airspeed_kt", "heading_deg", "wind_mean_mps", "wind_sd_mps", "wind_tau_s",
                "mass_inertia_scale", "aero_scale", "density_scale", "noise_multiplier"):
        assert key in e["params"]
    assert set(e["params"]["trim"]) >= {"throttle", "elevator", "aileron", "rudder"}
    ds = load_dataset(small_root)
    ep = ds.episodes("test")[0]
    assert ep.length == 76 and ep.t[-1] == pytest.approx(1.5)
    for c in COLUMNS:
        assert ep.column(c).shape == (76,)
    assert ep.params["airspeed_kt"] == manifest["episodes"][3]["params"]["airspeed_kt"]


def test_regenerate_command_reproduces_the_config(small, small_root):
    cmd = json.loads((small_root / "manifest.json").read_text())["regenerate"]
    args = shlex.split(cmd)
    assert args[:3] == ["python", "-m", "ustar.data.generate"]
    assert args[3] == f"root={small_root.resolve()}"
    assert to_spec(compose_dataset_config(args[4:])) == to_spec(small)


def test_same_seed_same_bytes_serial_equals_parallel_and_other_seed_differs(
        small, small_root, tmp_path):
    par = generate_dataset(small, tmp_path / "par", workers=2, progress=False)
    assert shas(par) == shas(small_root)
    other = compose_dataset_config([*SMALL, "seed=43", "subsets.ood_delay.count=0"])
    diff = generate_dataset(other, tmp_path / "seed43", workers=2, progress=False)
    assert all(shas(diff)[i] != shas(small_root)[i] for i in shas(diff))


def test_one_episode_alone_equals_the_same_episode_of_a_full_run(small, small_root, tmp_path):
    ep = generate_episode(small, 49)
    assert ep.subset == "test"
    assert write_episode(tmp_path / "e.parquet", ep) == shas(small_root)[49]


def test_resume_generates_only_what_is_missing(small, small_root, tmp_path):
    root = tmp_path / "resume"
    root.mkdir()
    import shutil
    shutil.copytree(small_root, root, dirs_exist_ok=True)
    manifest = json.loads((root / "manifest.json").read_text())
    # an interrupted run: one file never written, one written but not yet recorded
    (root / "train/episode_0001.parquet").unlink()
    manifest["episodes"][0].update(sha256=None, params=None)
    manifest["episodes"][1].update(sha256=None, params=None)
    (root / "manifest.json").write_text(json.dumps(manifest))
    kept = (root / "test/episode_0048.parquet").stat().st_mtime_ns
    with pytest.raises(DatasetError, match="not generated yet"):
        load_dataset(root)
    ds = ensure_dataset(small, root, workers=1, progress=False)
    assert shas(root) == shas(small_root) and len(ds.episodes("train")) == 2
    assert (root / "test/episode_0048.parquet").stat().st_mtime_ns == kept


def test_refuses_a_folder_made_with_a_different_config(small_root):
    other = compose_dataset_config([*SMALL, "subsets.ood_wind.wind_tau_s=[1.0,6.0]", "dt=0.01"])
    with pytest.raises(DatasetError, match=r"(?s)different dataset config.*dt.*wind_tau_s"):
        generate_dataset(other, small_root, progress=False)


@pytest.mark.parametrize("damage", ["modify", "truncate", "delete"])
def test_damaged_file_is_detected_with_file_and_repair_command(small, small_root, tmp_path, damage):
    import shutil
    root = tmp_path / damage
    shutil.copytree(small_root, root)
    path = root / "ood_param/episode_0069.parquet"
    data = path.read_bytes()
    if damage == "modify":
        path.write_bytes(data[:100] + bytes([data[100] ^ 1]) + data[101:])
    elif damage == "truncate":
        path.write_bytes(data[: len(data) // 2])
    else:
        path.unlink()
    with pytest.raises(DatasetError) as err:
        load_dataset(root)
    assert "ood_param/episode_0069.parquet" in str(err.value)
    # a copied folder's repair command names the copy, not the folder it was made in
    assert f"python -m ustar.data.generate root={root.resolve()} " in str(err.value)
    problems = verify_dataset(root)
    assert len(problems) == 1 and problems[0].startswith("ood_param/episode_0069.parquet")


def test_verify_cli_names_the_problem_and_fails(small_root, tmp_path):
    import shutil
    root = tmp_path / "cli"
    shutil.copytree(small_root, root)
    assert verify_dataset(root) == []
    (root / "val/episode_0040.parquet").write_bytes(b"junk")
    bad = subprocess.run([sys.executable, "-m", "ustar.data.verify", f"root={root}"],
                         capture_output=True, text=True)
    assert bad.returncode == 1
    assert "val/episode_0040.parquet" in bad.stdout and "To repair: python -m" in bad.stdout


@pytest.mark.parametrize(("override", "pattern"), [
    ("subsets.train.wind_sd_ne_mps=[0.8,0.1]", r"subsets\.train\.wind_sd_ne_mps=\[0\.8, 0\.1\]: inverted range.*allowed"),  # noqa: E501
    ("subsets.val.wind_tau_s=[-1.0,5.0]", r"subsets\.val\.wind_tau_s\[0\]=-1\.0: out of range; allowed: \(0\.0"),  # noqa: E501
    ("subsets.ood_param.mass_inertia_scale=[0.9,1.25]", r"mass_inertia_scale\[0\]=0\.9: out of range; allowed: \[0\.946"),  # noqa: E501
    ("subsets.test.profiles=[elevator_doublet,barrel_roll]", r"subsets\.test\.profiles='barrel_roll': unknown profile; allowed: \[.*elevator_doublet"),  # noqa: E501
    ("profiles.throttle_step.kind=ramp", r"profiles\.throttle_step\.kind='ramp': unknown profile kind; allowed"),  # noqa: E501
    ("subsets.ood_delay.delay_steps=[-1,12]", r"delay_steps\[0\]=-1: out of range; allowed: an integer >= 0"),  # noqa: E501
    ("subsets.ood_delay.delay_steps=[3,4.5]", r"delay_steps\[1\]=4\.5: not an integer; allowed"),
    ("episode_s=0.5", r"episode_s=0\.5: 26 samples are shorter than history=50 \+ 1 target; allowed: episode_s >= 1 s"),  # noqa: E501
    ("subsets.val.first_id=0", r"subsets\.val\.first_id=0: ids 0\.\.7 overlap subset 'train'"),
    ("perturbation.u_mps.sd=-0.5", r"perturbation\.u_mps\.sd=-0\.5: out of range"),
    ("subsets.ood_noise.count=11", r"subsets\.ood_noise\.count=11: more episodes than stream_from='test'"),  # noqa: E501
    ("actuators.elevator.lag_per_s=-60", r"actuators\.elevator\.lag_per_s=-60: out of range"),
    ("actuators.aileron.lag_per_s=60", r"actuators\.aileron\.rate_limit_radps=1\.57: a lag and a rate limit before one hysteresis are not supported"),  # noqa: E501
])
def test_every_bad_range_is_rejected_before_simulation(override, pattern, monkeypatch, tmp_path):
    cfg = compose_dataset_config([override])
    monkeypatch.setattr(sim, "simulate_episode", lambda *a, **k: pytest.fail("simulated"))
    with pytest.raises(ValueError, match=pattern):
        validate_dataset_config(cfg)
    with pytest.raises(ValueError, match=pattern):
        generate_dataset(cfg, tmp_path / "x", progress=False)
    assert not (tmp_path / "x").exists()


def test_trim_failure_names_episode_and_airspeed():
    cfg = compose_dataset_config(["episode_s=1", "history=5", "trim.airspeed_kt=[140.0,140.0]"])
    with pytest.raises(sim.GenerationError,
                       match=r"episode 3 \(train\): trim failed at airspeed 140\.000 kt"):
        generate_episode(cfg, 3)


def test_envelope_violation_is_an_error_and_writes_no_file(tmp_path):
    cfg = compose_dataset_config([*SMALL, "envelope.altitude_m=[999.0,1000.5]"])
    with pytest.raises(EnvelopeError, match=r"episode (\d+) \(train.*altitude_m=.*outside "
                       r"the envelope \[999\.0, 1000\.5\]") as err:
        generate_dataset(cfg, tmp_path / "env", workers=1, progress=False)
    bad = int(str(err.value).split()[1])
    assert not (tmp_path / f"env/train/episode_{bad:04d}.parquet").exists()
    entries = json.loads((tmp_path / "env/manifest.json").read_text())["episodes"]
    assert next(e for e in entries if e["id"] == bad)["sha256"] is None


@pytest.mark.slow
def test_full_default_dataset_generates_and_verifies(tmp_path):
    cfg = compose_dataset_config()
    ds = ensure_dataset(cfg, tmp_path / "full", workers=None, progress=False)
    assert [len(ds.episodes(s)) for s in ds.subsets] == [40, 8, 10, 10, 10, 10, 10]
    assert all(ep.length == 2001 for s in ds.subsets for ep in ds.episodes(s))
    assert verify_dataset(tmp_path / "full") == []


def test_a_folder_generated_with_inputs_one_step_late_is_refused(small, small_root, tmp_path):
    """Generated before 2026-12-22 (no input_timing): not trained on, not resumed."""
    from ustar.data.episodes import DatasetError, resolve_generator
    from ustar.data.generate import generate_dataset

    old = tmp_path / "old"
    shutil.copytree(small_root, old)
    manifest = json.loads((old / "manifest.json").read_text())
    del manifest["input_timing"]
    (old / "manifest.json").write_text(json.dumps(manifest))
    for call in (lambda: resolve_generator(old, to_spec(small)),
                 lambda: resolve_generator(old, "from_manifest"),
                 lambda: generate_dataset(to_spec(small), old, workers=1, progress=False)):
        with pytest.raises(DatasetError, match=r"generated before 2026-12-22.*regenerate"):
            call()
