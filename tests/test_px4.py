"""PX4 ULog conversion (SPEC §5): writer, round trip, mapping, bad input, segmentation."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir
from omegaconf import DictConfig, OmegaConf
from pyulog import ULog

from tests.px4_fixture import FIXTURE
from ustar.cli.px4 import arguments
from ustar.data.episodes import Episode, load_dataset
from ustar.data.px4.actuators import build_mapping
from ustar.data.px4.convert import ConversionError, convert_dataset, convert_log
from ustar.data.px4.fixtures import (
    FixtureLog,
    episode_topics,
    surface_params,
    synthetic_episode,
    write_fixture,
)
from ustar.data.px4.ulog_writer import ULogWriteError, ULogWriter

CONF = Path(__file__).resolve().parents[1] / "conf"
START = FIXTURE["start_us"]  # tests/px4_fixture.yaml


def px4_cfg(*overrides: str) -> DictConfig:
    with initialize_config_dir(version_base="1.3", config_dir=str(CONF)):
        return compose("px4", overrides=["input=unset", "root=unset", *overrides])


@pytest.fixture(scope="module")
def cfg() -> DictConfig:
    return px4_cfg()


@pytest.fixture(scope="module")
def episode(cfg: DictConfig) -> Episode:
    return synthetic_episode(FIXTURE["synthetic"], 60.0, cfg.rate_hz)


def convert(tmp_path: Path, files: list[Path] | Path, *overrides: str) -> dict:
    c = px4_cfg(*overrides)
    c.input = [str(f) for f in files] if isinstance(files, list) else str(files)
    c.root = str(tmp_path / "out")
    c.overwrite = True
    return convert_dataset(**arguments(c))


def one_log(tmp_path: Path, log: FixtureLog, *overrides: str, name: str = "a.ulg") -> dict:
    path = tmp_path / name
    write_fixture(path, log)
    manifest = convert(tmp_path, [path], *overrides)
    return manifest


def kept(manifest: dict) -> list[dict]:
    return [s for s in manifest["sources"][0]["segments"] if s["kept"]]


# -- writer -------------------------------------------------------------------------------
def test_writer_is_read_back_by_pyulog(tmp_path: Path) -> None:
    path = tmp_path / "w.ulg"
    fields = [("uint64_t", "timestamp"), ("float[4]", "q"), ("int16_t", "n"),
              ("uint8_t[5]", "_padding0")]
    with ULogWriter(path, start_timestamp_us=5) as w:
        w.add_format("vehicle_attitude", fields)
        w.add_info("sys_name", "PX4")
        w.add_parameter("CA_SV_CS0_TRQ_P", 0.75)
        w.add_parameter("CA_SV_CS_COUNT", 4)
        w.subscribe("vehicle_attitude", 0)
        w.subscribe("vehicle_attitude", 2)
        rows = np.zeros(3, w.dtype("vehicle_attitude"))
        rows["timestamp"] = [10, 20, 30]
        rows["q"] = [[1, 0, 0, 0], [0.5, 0.5, 0.5, 0.5], [0, 0, 0, 1]]
        rows["n"] = [-3, 0, 32000]
        w.write_data("vehicle_attitude", rows, 0)
        w.write_data("vehicle_attitude", rows[1:], 2)
        w.write_logging(6, 25, "takeoff")
        w.write_dropout(35)
        w.write_sync()
        w.write_parameter_change("CA_SV_CS0_TRQ_P", 0.5)
        with pytest.raises(ULogWriteError, match="before the first subscription"):
            w.add_parameter("LATE", 1)
    log = ULog(str(path))
    assert not log.file_corruption
    assert log.start_timestamp == 5
    assert log.msg_info_dict["sys_name"] == "PX4"
    assert log.initial_parameters == {"CA_SV_CS0_TRQ_P": 0.75, "CA_SV_CS_COUNT": 4}
    assert isinstance(log.initial_parameters["CA_SV_CS_COUNT"], int)
    assert log.changed_parameters == [(30, "CA_SV_CS0_TRQ_P", 0.5)]
    by_id = {d.multi_id: d for d in log.data_list}
    assert sorted(by_id) == [0, 2]
    np.testing.assert_array_equal(by_id[0].data["timestamp"], [10, 20, 30])
    np.testing.assert_array_equal(by_id[0].data["n"], [-3, 0, 32000])
    np.testing.assert_allclose(by_id[2].data["q[1]"], [0.5, 0.0])
    assert log.logged_messages[0].message == "takeoff"
    assert log.dropouts[0].duration == 35


def test_writer_rejects_bad_formats(tmp_path: Path) -> None:
    with ULogWriter(tmp_path / "x.ulg") as w:
        with pytest.raises(ULogWriteError, match="first field"):
            w.add_format("t", [("float", "x")])
        with pytest.raises(ULogWriteError, match="unknown ULog type 'float16'"):
            w.add_format("t", [("uint64_t", "timestamp"), ("float16", "x")])
        with pytest.raises(ULogWriteError, match="no format"):
            w.subscribe("nope")


def assert_round_trip(manifest: dict, root: Path, ep: Episode, cfg: DictConfig) -> None:
    tol = FIXTURE["tolerance"]
    ds = load_dataset(root)
    got = ds.episodes("px4")[0]
    assert got.length == ep.length
    np.testing.assert_allclose(got.t, ep.t - ep.t[0], atol=1e-9)
    s, ref = got.states, ep.states.copy()
    ref[:, 9:12] -= ref[0, 9:12]
    for idx, key in (((0, 1, 2), "velocity_mps"), ((3, 4, 5), "rates_radps"),
                     ((6, 7, 8), "attitude_rad"), ((9, 10, 11), "position_m")):
        err = np.abs(s[:, idx] - ref[:, idx]).max()
        assert err < tol[key], (key, err)
    # Actuators are held: each sample equals the episode at the latest 10 Hz log sample.
    step = round(cfg.rate_hz / FIXTURE["rates_hz"]["servos"])
    held = ep.controls[(np.arange(ep.length) // step) * step]
    np.testing.assert_allclose(got.controls, held, atol=tol["controls"])
    # Wind: exact at the 1 Hz samples, and in between within the bracketing samples.
    wstep = round(cfg.rate_hz / FIXTURE["rates_hz"]["wind"])
    np.testing.assert_allclose(got.wind[::wstep, :2], ep.wind[::wstep, :2],
                               atol=tol["wind_at_samples_mps"])
    assert np.all(got.wind[:, 2] == 0.0)
    for c in range(2):
        lo = np.minimum(ep.wind[::wstep, c][:-1], ep.wind[::wstep, c][1:])
        hi = np.maximum(ep.wind[::wstep, c][:-1], ep.wind[::wstep, c][1:])
        k = np.arange(got.length - 1) // wstep
        assert np.all(got.wind[:-1, c] >= lo[k] - 1e-5)
        assert np.all(got.wind[:-1, c] <= hi[k] + 1e-5)
    src = manifest["sources"][0]
    assert src["instances"]["wind"]["used"] == 1  # the airspeed-fused one, not the biased 0
    assert src["mapping"]["source"] == "log"
    assert got.params["segment_start_us"] == START
    assert got.params["source_sha256"] == src["sha256"]
    np.testing.assert_array_equal(got.extra["obs_available"], 1.0)


def test_round_trip_synthetic(tmp_path: Path, cfg: DictConfig, episode: Episode) -> None:
    manifest = one_log(tmp_path, episode_topics(episode, FIXTURE, cfg.mapping))
    assert manifest["sources"][0]["status"] == "used"
    assert manifest["sources"][0]["issues"] == []
    assert_round_trip(manifest, tmp_path / "out", episode, cfg)


@pytest.mark.jsbsim
@pytest.mark.parametrize("episode_id", [0, 7])
def test_round_trip_jsbsim(tmp_path: Path, cfg: DictConfig, episode_id: int) -> None:
    from ustar.data.generate import compose_dataset_config, generate_episode

    ep = generate_episode(compose_dataset_config(["episode_s=20"]), episode_id)
    manifest = one_log(tmp_path, episode_topics(ep, FIXTURE, cfg.mapping), "min_segment_s=10")
    assert_round_trip(manifest, tmp_path / "out", ep, cfg)
    assert 0.0 <= load_dataset(tmp_path / "out").episodes("px4")[0].states[0, 8] < 2 * np.pi


# -- mapping --------------------------------------------------------------------------------
def test_mapping_from_vtail_params_with_trim(tmp_path: Path, cfg: DictConfig,
                                             episode: Episode) -> None:
    surfaces = [{"type": 1, "trq_r": -0.5, "trim": 0.02}, {"type": 2, "trq_r": 0.5},
                {"type": 7, "trq_p": 0.5, "trq_y": 0.5, "trim": -0.05},
                {"type": 8, "trq_p": 0.5, "trq_y": -0.5}]
    log = episode_topics(episode, FIXTURE, cfg.mapping, surfaces=surfaces)
    assert log.params["CA_SV_CS2_TRQ_Y"] == 0.5 and log.params["CA_SV_CS_COUNT"] == 4
    manifest = one_log(tmp_path, log)
    got = load_dataset(tmp_path / "out").episodes("px4")[0]
    held = episode.controls[(np.arange(episode.length) // 5) * 5]
    np.testing.assert_allclose(got.controls, held, atol=1e-6)
    assert manifest["sources"][0]["mapping"]["surfaces"][2]["trim"] == pytest.approx(-0.05)


def test_mapping_unit(cfg: DictConfig) -> None:
    params = surface_params([{"trq_r": -0.5}, {"trq_r": 0.5}, {"trq_p": 1.0},
                             {"trq_y": 1.0, "trim": 0.1}]) | {"CA_ROTOR_COUNT": 1}
    m = build_mapping(params, cfg, n_servo=8, n_motor=12)
    servo = np.array([[-0.2, 0.2, 0.3, 0.1 + 0.4]])
    # roll +0.2, pitch +0.3 (nose up), yaw +0.4 -> aileron +0.2, elevator -0.3, rudder -0.4
    np.testing.assert_allclose(m.surfaces_to_controls(servo), [[0.2, -0.3, -0.4]])
    assert m.servo_channels() == [0, 1, 2, 3] and m.motors == [0]
    no_rudder = surface_params([{"trq_r": -0.5}, {"trq_r": 0.5}, {"trq_p": 1.0}])
    with pytest.raises(ConversionError, match=r"no servo channel acts on \['rudder'\]"):
        build_mapping(no_rudder | {"CA_ROTOR_COUNT": 1}, cfg, 8, 12)
    with pytest.raises(ConversionError, match="no CA_SV_CS_COUNT parameter"):
        build_mapping({"CA_ROTOR_COUNT": 1}, cfg, 8, 12)
    with pytest.raises(ConversionError, match="no CA_ROTOR_COUNT parameter"):
        build_mapping({k: v for k, v in params.items() if k != "CA_ROTOR_COUNT"}, cfg, 8, 12)
    with pytest.raises(ConversionError, match="only 3 channels"):
        build_mapping(params, cfg, 3, 12)


def test_override_for_log_without_params(tmp_path: Path, cfg: DictConfig,
                                         episode: Episode) -> None:
    log = episode_topics(episode, FIXTURE, cfg.mapping)
    log.params = {}
    manifest = one_log(tmp_path, log)
    assert manifest["sources"][0]["status"] == "excluded"
    assert "CA_SV_CS_COUNT" in manifest["sources"][0]["reason"]
    override = ("mapping.surfaces=[{trq_r:-0.5},{trq_r:0.5},{trq_p:1.0},{trq_y:1.0}]",
                "mapping.motors=[0]")
    manifest = one_log(tmp_path, log, *override)
    assert manifest["sources"][0]["mapping"]["source"] == "override"
    got = load_dataset(tmp_path / "out").episodes("px4")[0]
    np.testing.assert_allclose(got.controls, episode.controls[(np.arange(3001) // 5) * 5],
                               atol=1e-6)


def test_airframe_that_does_not_fit_is_excluded(tmp_path: Path, cfg: DictConfig,
                                                episode: Episode) -> None:
    log = episode_topics(episode, FIXTURE, cfg.mapping)
    log.params["CA_SV_CS3_TRQ_Y"] = 0.0  # the rudder no longer yaws
    manifest = one_log(tmp_path, log)
    src = manifest["sources"][0]
    assert src["status"] == "excluded" and "['rudder']" in src["reason"]
    assert manifest["episodes"] == []


# -- bad input ------------------------------------------------------------------------------
def test_missing_topics_are_named(tmp_path: Path, cfg: DictConfig, episode: Episode) -> None:
    log = episode_topics(episode, FIXTURE, cfg.mapping)
    del log.topics["airspeed_wind"], log.topics["actuator_motors"]
    reason = one_log(tmp_path, log)["sources"][0]["reason"]
    assert "actuator_motors (motors)" in reason and "airspeed_wind (wind)" in reason


def test_no_real_airspeed_wind(tmp_path: Path, cfg: DictConfig, episode: Episode) -> None:
    log = episode_topics(episode, FIXTURE, cfg.mapping)
    del log.topics["airspeed_wind"][1]
    src = one_log(tmp_path, log)["sources"][0]
    assert src["status"] == "excluded" and "no instance with a real airspeed" in src["reason"]
    src = one_log(tmp_path, log, "wind.allow_beta_only=true")["sources"][0]
    assert src["status"] == "used" and src["instances"]["wind"]["used"] == 0
    assert any("sideslip-only" in i for i in src["issues"])


def test_truncated_and_corrupt_files_are_named(tmp_path: Path, cfg: DictConfig,
                                               episode: Episode) -> None:
    good = tmp_path / "good.ulg"
    write_fixture(good, episode_topics(episode, FIXTURE, cfg.mapping))
    data = good.read_bytes()
    cut = tmp_path / "cut.ulg"
    cut.write_bytes(data[: len(data) - 7])
    bad = tmp_path / "bad.ulg"
    raw = bytearray(data)
    raw[len(raw) // 2 : len(raw) // 2 + 64] = b"\xff" * 64
    bad.write_bytes(bytes(raw))
    junk = tmp_path / "junk.ulg"
    junk.write_bytes(b"not a log at all, just text")
    empty = tmp_path / "empty.ulg"
    empty.write_bytes(b"")
    manifest = convert(tmp_path, tmp_path)
    by = {s["file"]: s for s in manifest["sources"]}
    assert [s["file"] for s in manifest["sources"]] == sorted(by)
    assert by["good.ulg"]["status"] == "used"
    assert by["cut.ulg"]["status"] == "used"  # data before the cut is usable
    assert any("truncated" in i and "cut.ulg" in i for i in by["cut.ulg"]["issues"])
    assert by["bad.ulg"]["status"] == "excluded" and "bad.ulg" in by["bad.ulg"]["reason"]
    assert "corrupt" in by["bad.ulg"]["reason"]
    assert "junk.ulg" in by["junk.ulg"]["reason"] and "magic" in by["junk.ulg"]["reason"]
    assert "empty.ulg" in by["empty.ulg"]["reason"]
    manifest = convert(tmp_path, [cut], "exclude_truncated=true")
    assert manifest["sources"][0]["status"] == "excluded"
    assert "cut.ulg: truncated" in manifest["sources"][0]["reason"]


def test_nan_actuators_split_and_are_reported(tmp_path: Path, cfg: DictConfig,
                                              episode: Episode) -> None:
    log = episode_topics(episode, FIXTURE, cfg.mapping)
    sv = log.topics["actuator_servos"][0]
    t = (sv["timestamp"].astype(np.int64) - START) / 1e6
    sv["control"][(t >= 25.0) & (t < 30.0), :4] = np.nan  # disarmed for 5 s
    manifest = one_log(tmp_path, log, "min_segment_s=10")
    segs = kept(manifest)
    assert [s["start_us"] for s in segs] == [START, START + 30_000_000]
    assert segs[0]["stop_us"] == START + 24_980_000
    assert manifest["sources"][0]["invalid_samples"]["actuator_nan"] == 250
    for e in load_dataset(tmp_path / "out").episodes("px4"):
        assert np.isfinite(e.controls).all()


def test_bad_timestamps_are_handled(tmp_path: Path, cfg: DictConfig, episode: Episode) -> None:
    log = episode_topics(episode, FIXTURE, cfg.mapping)
    rates = log.topics["vehicle_angular_velocity"][0]
    rates = np.insert(rates, 100, rates[100])  # a duplicate row
    rates[[200, 201]] = rates[[201, 200]]  # two rows out of order
    log.topics["vehicle_angular_velocity"][0] = rates
    log.topics["vehicle_attitude"][0]["timestamp_sample"][50:60] = 0  # falls back
    manifest = one_log(tmp_path, log)
    src = manifest["sources"][0]
    counts = src["counts"]
    assert counts["vehicle_angular_velocity"]["duplicates"] == 1
    assert counts["vehicle_angular_velocity"]["out_of_order"] == 1
    assert counts["vehicle_attitude"]["zero_timestamp_sample"] == 10
    assert len(src["issues"]) == 3
    assert_round_trip(manifest, tmp_path / "out", episode, cfg)


def test_several_instances_are_reported(tmp_path: Path, cfg: DictConfig,
                                        episode: Episode) -> None:
    log = episode_topics(episode, FIXTURE, cfg.mapping)
    other = log.topics["vehicle_attitude"][0].copy()
    other["q"] = [1.0, 0.0, 0.0, 0.0]
    log.topics["vehicle_attitude"][1] = other
    manifest = one_log(tmp_path, log)
    src = manifest["sources"][0]
    assert src["instances"]["attitude"] == {"available": [0, 1], "used": 0,
                                            "why": "lowest instance"}
    assert any("vehicle_attitude: 2 instances" in i for i in src["issues"])
    assert_round_trip(manifest, tmp_path / "out", episode, cfg)


# -- segmentation and selection -------------------------------------------------------------
def test_gap_and_reset_split_segments(tmp_path: Path, cfg: DictConfig, episode: Episode) -> None:
    log = episode_topics(episode, FIXTURE, cfg.mapping)
    lp = log.topics["vehicle_local_position"][0]
    t = (lp["timestamp"].astype(np.int64) - START) / 1e6
    log.topics["vehicle_local_position"][0] = lp[(t < 15.0) | (t > 16.0)]  # 1.2 s gap
    lp = log.topics["vehicle_local_position"][0]
    t = (lp["timestamp"].astype(np.int64) - START) / 1e6
    lp["xy_reset_counter"][t >= 40.0] = 1  # a position reset at 40 s
    lp["x"][t >= 40.0] += 500.0  # the estimate jumps
    manifest = one_log(tmp_path, log, "min_segment_s=5")
    segs = kept(manifest)
    starts = [(s["start_us"] - START) / 1e6 for s in segs]
    stops = [(s["stop_us"] - START) / 1e6 for s in segs]
    assert starts == pytest.approx([0.0, 16.1, 40.0])
    assert stops == pytest.approx([14.9, 39.9, 60.0])
    inv = manifest["sources"][0]["invalid_samples"]
    assert inv["stale_local_position"] == 59 and inv["reset"] == 4
    for e in load_dataset(tmp_path / "out").episodes("px4"):
        assert np.abs(np.diff(e.states[:, 9])).max() < 1.0  # no jump inside a segment


def test_short_and_slow_segments_are_dropped(tmp_path: Path, cfg: DictConfig,
                                             episode: Episode) -> None:
    log = episode_topics(episode, FIXTURE, cfg.mapping)
    lp = log.topics["vehicle_local_position"][0]
    t = (lp["timestamp"].astype(np.int64) - START) / 1e6
    lp["vx"][t < 5.0], lp["vy"][t < 5.0] = 1.0, 0.0  # on the ground
    lp["xy_valid"][(t > 15.0) & (t < 16.0)] = 0  # estimator not valid
    manifest = one_log(tmp_path, log, "min_segment_s=20")
    segs = manifest["sources"][0]["segments"]
    assert [s["kept"] for s in segs] == [False, True]
    assert "< minimum 1001" in segs[0]["reason"]
    assert manifest["sources"][0]["invalid_samples"]["low_ground_speed"] > 0
    assert manifest["sources"][0]["invalid_samples"]["estimate_invalid"] > 0
    assert len(manifest["episodes"]) == 1


def test_selection_is_deterministic(tmp_path: Path, cfg: DictConfig, episode: Episode) -> None:
    files = []
    for name, cut in (("b.ulg", 40.0), ("a.ulg", 60.0)):
        log = episode_topics(episode, FIXTURE, cfg.mapping)
        lp = log.topics["vehicle_local_position"][0]
        t = (lp["timestamp"].astype(np.int64) - START) / 1e6
        log.topics["vehicle_local_position"][0] = lp[t <= cut]
        files.append(tmp_path / name)
        write_fixture(files[-1], log)
    m1 = convert(tmp_path / "r1", files)
    m2 = convert(tmp_path / "r2", files[::-1])
    assert [e["params"]["source_file"] for e in m1["episodes"]] == ["a.ulg", "b.ulg"]
    assert [e["id"] for e in m1["episodes"]] == [0, 1]
    strip = ("config", "regenerate")
    assert json.dumps({k: v for k, v in m1.items() if k not in strip}).replace(
        "r1", "") == json.dumps({k: v for k, v in m2.items() if k not in strip}).replace("r2", "")
    b1 = sorted((tmp_path / "r1" / "out" / "px4").iterdir())
    b2 = sorted((tmp_path / "r2" / "out" / "px4").iterdir())
    assert [p.read_bytes() for p in b1] == [p.read_bytes() for p in b2]


def test_existing_dataset_needs_overwrite(tmp_path: Path, cfg: DictConfig,
                                          episode: Episode) -> None:
    one_log(tmp_path, episode_topics(episode, FIXTURE, cfg.mapping))
    c = px4_cfg(f"input={tmp_path / 'a.ulg'}", f"root={tmp_path / 'out'}")
    with pytest.raises(ConversionError, match="overwrite=true"):
        convert_dataset(**arguments(c))
    with pytest.raises(ConversionError, match="no such file"):
        convert_dataset(**arguments(px4_cfg(f"input={tmp_path / 'nope'}",
                                            f"root={tmp_path / 'o2'}")))


def test_command_line(tmp_path: Path, cfg: DictConfig, episode: Episode) -> None:
    (tmp_path / "in").mkdir()
    write_fixture(tmp_path / "in" / "f.ulg", episode_topics(episode, FIXTURE, cfg.mapping))
    out = tmp_path / "ds"
    proc = subprocess.run([sys.executable, "-m", "ustar.data.px4", f"input={tmp_path / 'in'}",
                           f"root={out}", f"hydra.run.dir={tmp_path / 'hydra'}"],
                          capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stderr
    assert "f.ulg: used, 1 segment(s)" in proc.stdout
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["regenerate"].endswith("overwrite=true")
    assert OmegaConf.create(manifest["config"]).rate_hz == cfg.rate_hz
    res = convert_log(tmp_path / "in" / "f.ulg", cfg, "f.ulg")
    assert res.record["sha256"] == manifest["sources"][0]["sha256"]


def test_topic_without_expected_field_is_excluded(tmp_path: Path, cfg: DictConfig,
                                                  episode: Episode) -> None:
    log = episode_topics(episode, FIXTURE, cfg.mapping)
    wind = log.topics["airspeed_wind"]
    fields = [f for f in log.formats["airspeed_wind"] if f[1] != "windspeed_east"]
    log.formats["airspeed_wind"] = fields
    names = [n for _, n in fields if not n.startswith("_padding")]
    log.topics["airspeed_wind"] = {m: np.ascontiguousarray(r[names]) for m, r in wind.items()}
    src = one_log(tmp_path, log)["sources"][0]
    assert src["status"] == "excluded"
    assert "a.ulg: unexpected log content" in src["reason"] and "windspeed_east" in src["reason"]
