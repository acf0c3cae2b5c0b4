"""Physics of the generator: positions, surfaces, delay, mass, density, wind, noise (SPEC §1)."""

from __future__ import annotations

import numpy as np
import pytest

from ustar.data.generate import compose_dataset_config, to_spec
from ustar.data.generation import actuators, massprops, sim
from ustar.data.generation.wind import ou_wind

# every test that flies JSBSim carries the jsbsim marker; the rest need no simulator


def spec_with(*overrides: str) -> dict:
    return to_spec(compose_dataset_config(list(overrides)))


@pytest.fixture(scope="module")
def spec10() -> dict:
    return spec_with("episode_s=10")


def only_profile(spec: dict, name: str, episode_id: int = 0, **extra: object) -> tuple:
    """Episode `episode_id` flown with profile `name` (events at 3 s, +sign) and no sinusoid."""
    for c in spec["excitation"]["amplitude"]:
        spec["excitation"]["amplitude"][c] = 0.0
    prof = {"name": name, "kind": spec["profiles"][name]["kind"],
            "event_times_s": [3.0], "event_signs": [1.0]}
    return sim.simulate_episode(spec, episode_id, {"profile": prof, **extra},
                                extra_reads=("fcs/elevator-pos-rad", "fcs/left-aileron-pos-rad",
                                             "fcs/right-aileron-pos-rad", "fcs/rudder-pos-rad"))


@pytest.mark.jsbsim
def test_kinematic_position_matches_jsbsim_local_position(spec10):
    cols, _ = sim.simulate_episode(spec10, 3)
    for axis in "ned":
        err = np.abs(cols[f"pos_{axis}"] - cols[f"jsb_pos_{axis}"]).max()
        assert err < 2e-3, (axis, err)
    assert np.abs(cols["pos_n"]).max() + np.abs(cols["pos_e"]).max() > 400.0  # it did fly


@pytest.mark.jsbsim
@pytest.mark.jsbsim
def test_row_k_inputs_fly_the_step_from_sample_k(spec10):
    """JSBSim's airflow at sample k, which the step k -> k+1 integrates, uses row k's wind.

    (Before 2026-12-22 it used row k-1's: the inputs flew one step late; docs/data.md.)
    """
    from ustar.frames import dcm_ned_to_body

    reads = ("velocities/u-aero-fps", "velocities/v-aero-fps", "velocities/w-aero-fps")
    ood_wind = spec10["subsets"]["ood_wind"]["first_id"]
    cols, _ = sim.simulate_episode(spec10, ood_wind, extra_reads=reads)
    uvw = np.stack([cols[c] for c in "uvw"], 1)
    air = np.stack([cols[f"jsbsim:{r}"] for r in reads], 1) * 0.3048
    wind = np.stack([cols[f"wind_{a}"] for a in "ned"], 1)
    R = np.stack([dcm_ned_to_body(*(cols[a][k] for a in ("phi", "theta", "psi")))
                  for k in range(len(uvw))])
    assert np.abs(wind[1:] - wind[:-1]).max() > 0.01  # the wind does change per step
    np.testing.assert_allclose(air, uvw - np.einsum("kij,kj->ki", R, wind), atol=1e-9)


def test_initial_state_is_trim_plus_perturbation(spec10):
    """Sample 0 is one (unrecorded) warm-up step after it (`sim._fly`): within one step."""
    cols, params = sim.simulate_episode(spec10, 5)
    trim, d = params["trim"], params["perturbation"]
    for name, initial in (("phi", trim["phi_rad"] + d["phi_rad"]),
                          ("theta", trim["theta_rad"] + d["theta_rad"]), ("q", d["q_radps"])):
        step = abs(cols[name][1] - cols[name][0])  # the next step's change
        assert abs(cols[name][0] - initial) <= 2 * step + 1e-9, name
    assert cols["wind_n"][0] == params["wind_mean_mps"][0]  # OU starts at its mean
    assert 0.7 < trim["throttle"] < 0.82  # SPEC §1.2: trim throttle about 0.72-0.80
    assert abs(d["u_mps"]) <= 1.0 and abs(d["phi_rad"]) <= 0.03


@pytest.mark.jsbsim
@pytest.mark.parametrize(("profile", "channel", "axis", "surface"), [
    ("elevator_doublet", "elevator", "q", "fcs/elevator-pos-rad"),
    ("aileron_doublet", "aileron", "p", "fcs/left-aileron-pos-rad"),
    ("rudder_doublet", "rudder", "r", "fcs/rudder-pos-rad"),
])
def test_doublet_moves_its_surface_and_the_aircraft_answers_on_its_axis(
        spec10, profile, channel, axis, surface):
    base, _ = only_profile(to_spec(spec10), profile, 2, **{"profile": {
        "name": profile, "kind": "doublet", "event_times_s": [], "event_signs": []}})
    cols, _ = only_profile(to_spec(spec10), profile, 2)
    amp = spec10["profiles"][profile]["amplitude"][channel]
    t = cols["t"]
    during = (t >= 3.0) & (t < 5.0)
    assert np.abs(cols[channel] - base[channel]).max() == pytest.approx(amp)
    for other in {"elevator", "aileron", "rudder", "throttle"} - {channel}:
        assert np.array_equal(cols[other], base[other])
    moved = np.abs(cols[f"jsbsim:{surface}"] - base[f"jsbsim:{surface}"])[during].max()
    assert moved > 0.5 * amp * 15 * actuators.DEG_GAIN  # at least half the commanded deflection
    resp = {a: np.abs(cols[a] - base[a])[during].max() for a in "pqr"}
    assert resp[axis] == max(resp.values()) and resp[axis] > 1.2 * sorted(resp.values())[1]


@pytest.mark.jsbsim
def test_backlash_inverse_returns_the_elevator_to_trim(spec10):
    on, _ = only_profile(to_spec(spec10), "elevator_doublet", 1)
    spec_off = to_spec(spec10)
    spec_off["actuators"]["compensate_backlash"] = False
    off, _ = only_profile(spec_off, "elevator_doublet", 1)
    pos_on, pos_off = on["jsbsim:fcs/elevator-pos-rad"], off["jsbsim:fcs/elevator-pos-rad"]
    after = on["t"] > 5.5
    assert np.abs(pos_on[after] - pos_on[0]).max() < 1e-4       # back at trim
    assert np.abs(pos_off[after] - pos_off[0]).max() > 0.01     # stuck without the inverse
    # during the doublet the surface follows the command's offset (after the 60/s lag settles)
    scale = [actuators.surface_rad(n, (-28.0, 23.0)) for n in on["elevator"]]
    want = pos_on[0] + np.asarray(scale) - scale[0]
    settled = ((on["t"] > 3.2) & (on["t"] < 4.0)) | ((on["t"] > 4.2) & (on["t"] < 5.0))
    assert np.abs(pos_on[settled] - want[settled]).max() < 1e-3


@pytest.mark.jsbsim
def test_delay_shifts_applied_controls_by_d_steps(spec10):
    d = 7
    a, _ = sim.simulate_episode(spec10, 4, {"delay_steps": 0})
    b, pb = sim.simulate_episode(spec10, 4, {"delay_steps": d})
    for c in ("elevator", "aileron", "rudder", "throttle"):
        assert np.array_equal(a[c], b[c])                          # commands are the same
        assert np.array_equal(b[f"{c}_applied"][d:], a[f"{c}_applied"][:-d])
    # the FIFO starts full of the trim command (throttle and rudder have no backlash inverse)
    assert np.all(b["throttle_applied"][:d] == pb["trim"]["throttle"])
    assert np.all(b["rudder_applied"][:d] == pb["trim"]["rudder"])
    assert not np.allclose(a["q"], b["q"])                         # and the aircraft feels it


@pytest.mark.jsbsim
def test_mass_and_inertia_scale_take_effect_in_jsbsim():
    spec = spec_with()
    ref = sim.mass_reference(spec)
    assert 0.93 < massprops.inertia_floor(ref) < 0.95  # SPEC: about 0.95 is reachable
    for scale in (0.95, 1.0, 1.25):
        fdm = sim.new_fdm(spec)
        massprops.apply_scale(fdm, ref, scale)
        with sim.quiet():
            fdm.run_ic()
        assert fdm["inertia/mass-slugs"] == pytest.approx(scale * ref.mass0, rel=1e-12)
        np.testing.assert_allclose(massprops.cg_in(fdm), ref.cg0_in, atol=1e-9)
        np.testing.assert_allclose(massprops.inertia_tensor(fdm), scale * ref.J0, atol=1e-8)
    with pytest.raises(ValueError, match="below the inertia floor"):
        massprops.placement(ref, 0.9)


@pytest.mark.jsbsim
def test_density_override_is_scale_times_standard_every_step(spec10):
    reads = ("atmosphere/rho-slugs_ft3", "atmosphere/P-psf", "atmosphere/T-R")
    scale = 1.07 * 0.9
    cols, params = sim.simulate_episode(spec10, 6, {"aero_scale": 1.07, "density_scale": 0.9},
                                        extra_reads=reads)
    rho, p, temp = (cols[f"jsbsim:{r}"] for r in reads)
    r_gas = 1716.49  # ft lbf / (slug R), JSBSim's Reng for air
    np.testing.assert_allclose(rho[1:], scale * p[:-1] / (r_gas * temp[:-1]), rtol=1e-4)
    _, p0 = sim.simulate_episode(spec10, 6, {"aero_scale": 1.0, "density_scale": 1.0})
    # thinner effective air needs more power at the same airspeed (propeller too: a known limit)
    assert params["trim"]["throttle"] != p0["trim"]["throttle"]
    assert params["trim"]["alpha_rad"] > p0["trim"]["alpha_rad"]


def test_ou_wind_statistics_match_mean_sd_and_correlation_time():
    rng = np.random.default_rng(0)
    mu, sigma, tau, dt = np.array([1.5, -2.0, 0.2]), np.array([0.8, 0.4, 0.2]), 2.0, 0.02
    w = ou_wind(mu, sigma, tau, dt, 300_000, rng)   # 6000 s = 3000 correlation times
    np.testing.assert_allclose(w.mean(0), mu, atol=0.1 * sigma.max())
    np.testing.assert_allclose(w.std(0), sigma, rtol=0.05)
    lag = int(tau / dt)
    dev = w - w.mean(0)
    rho = (dev[lag:] * dev[:-lag]).mean(0) / dev.var(0)
    np.testing.assert_allclose(rho, np.exp(-1.0), atol=0.04)
    assert np.array_equal(w[0], mu)


def test_ou_wind_filter_equals_the_explicit_recursion_bit_for_bit():
    """The generator's bytes rely on lfilter doing the recursion's two IEEE operations."""
    for seed, tau in ((0, 1.0), (1, 2.7), (2, 5.0)):
        mu, sigma = np.array([1.0, -2.0, 0.1]), np.array([0.5, 0.8, 0.2])
        got = ou_wind(mu, sigma, tau, 0.02, 2001, np.random.default_rng(seed))
        rng = np.random.default_rng(seed)
        a = np.exp(-0.02 / tau)
        shocks = rng.standard_normal((2001, 3)) * (sigma * np.sqrt(1.0 - a * a))
        dev = np.zeros((2001, 3))
        for k in range(1, 2001):
            dev[k] = a * dev[k - 1] + shocks[k]
        assert np.array_equal(got, dev + mu)


@pytest.mark.jsbsim
def test_ood_noise_differs_from_test_only_in_observation_noise():
    spec = spec_with("episode_s=4")
    a, pa = sim.simulate_episode(spec, spec["subsets"]["test"]["first_id"] + 1)
    b, pb = sim.simulate_episode(spec, spec["subsets"]["ood_noise"]["first_id"] + 1)
    subsets = spec["subsets"]
    m = subsets["ood_noise"]["noise_multiplier"] / subsets["test"]["noise_multiplier"]
    for key in a:
        if key.startswith("obs_") and key != "obs_available":
            state = key[4:]
            np.testing.assert_allclose(b[key] - b[state], m * (a[key] - a[state]), atol=1e-9)
            assert not np.allclose(b[key], a[key])
        else:
            assert np.array_equal(a[key], b[key]), key
    diff = {k for k in pa if pa[k] != pb[k]}
    assert diff == {"episode_id", "subset", "noise_multiplier"}


# ------------------------------------------------------------------ backlash compensation
#: (channel, sign of the scale's input, recorded JSBSim surface)
SURFACES = (("elevator", 1.0, "fcs/elevator-pos-rad"),
            ("aileron", 1.0, "fcs/left-aileron-pos-rad"),
            ("aileron", -1.0, "fcs/right-aileron-pos-rad"),
            ("rudder", 1.0, "fcs/rudder-pos-rad"))
#: Steps after each reversal of an ideal surface that are not checked. 3 steps (60 ms): the
#: elevator's lag resync holds the surface for one step where that costs least, and an
#: aileron doublet reversal (0.06 rad plus the 0.005 rad band at 1.57 rad/s) takes 2-3
#: rate-limited steps in which the surface cannot physically keep up.
SETTLE_STEPS = 3
TOL_DEG = 0.05          # each surface vs its ideal, outside the settling steps
MEAN_TOL_DEG = 0.02     # mean error over the last 10 s: nothing stuck off the command
#: One command drives two mirrored ailerons with 15/20 deg scales, so their band edges sit
#: at different commands: the compensation makes the effective aileron (all the c172x
#: aerodynamics read) exact and leaves each aileron half a band x 5/35 = 0.0205 deg off
#: while it moves. Their mean |error| is bounded by that, not by MEAN_TOL_DEG.
SPLIT_DEG = np.degrees(0.5 * 0.005 * 5.0 / 35.0)


def chain_of(spec: dict, channel: str, sign: float) -> actuators.SurfaceChain:
    return actuators.SurfaceChain.from_spec(spec["actuators"][channel], spec["dt"], sign)


def surface_errors(spec: dict, episode_id: int, overrides: dict | None = None) -> dict:
    """Per surface (and the effective aileron): errors and masks of the actuator chain.

    The error vs the ideal surface [deg], the settled mask, the last-10-s mask, and the chain
    model's error vs JSBSim [rad].
    """
    cols, params = sim.simulate_episode(spec, episode_id, overrides,
                                        extra_reads=tuple(s for _, _, s in SURFACES))
    trim, d, t = params["trim"], params["delay_steps"], cols["t"]
    out, masks = {}, []
    for channel, sign, surface in SURFACES:
        chain = chain_of(spec, channel, sign)
        x0 = float(chain.control(np.array([trim[channel]]))[0])
        delayed = np.concatenate([np.full(d, trim[channel]), cols[channel][:len(t) - d]])
        pos = cols[f"jsbsim:{surface}"]     # row k is the surface after command k (sim._fly)
        ideal = chain.simulate(delayed, x0, hysteresis=False)
        model = chain.simulate(cols[f"{channel}_applied"], x0)
        settled = settled_mask(chain, delayed, x0)
        masks.append(settled)
        out[surface] = {"err": np.degrees(pos - ideal), "settled": settled,
                        "model": np.abs(model - pos).max()}
    left, right = out["fcs/left-aileron-pos-rad"], out["fcs/right-aileron-pos-rad"]
    out["effective-aileron"] = {"err": 0.5 * (left["err"] - right["err"]),
                                "settled": masks[1] & masks[2], "model": 0.0}
    for v in out.values():
        v["last"] = t > t[-1] - 10.0
    return out


def settled_mask(chain: actuators.SurfaceChain, cmd: np.ndarray, x0: float) -> np.ndarray:
    """False for SETTLE_STEPS after each reversal or rate-limited move of the ideal surface.

    That is, after each reversal of the ideal surface and after each step where the ideal
    itself moves at the rate limit (the surface cannot add the band).
    """
    ideal = chain.ideal(chain.control(cmd), x0)
    s = actuators.motion_direction(ideal, x0)
    events = np.diff(s, prepend=0.0) != 0.0
    if chain.rate_limit_radps:
        events |= np.abs(np.diff(ideal, prepend=x0)) >= chain.rate_limit_radps * chain.dt * 0.999
    settled = np.ones(len(cmd), bool)
    for r in np.flatnonzero(events):
        settled[r:r + SETTLE_STEPS] = False
    return settled


def first_episode_with(spec: dict, profile: str) -> int:
    """The first default episode that flies `profile` (parameters only, no simulation)."""
    from ustar.data.generation import sampling
    for i in range(100):
        if sampling.sample_params(spec, i, sampling.streams(spec, i))["profile"]["name"] == profile:
            return i
    raise AssertionError(profile)


@pytest.fixture(scope="module")
def spec40() -> dict:
    return spec_with()


@pytest.mark.jsbsim
def test_chain_model_reproduces_jsbsim_surfaces_with_and_without_compensation(spec10):
    """The reference for 'ideal' is the chain model: it must be JSBSim's FCS exactly."""
    spec_off = to_spec(spec10)
    spec_off["actuators"]["compensate_backlash"] = False
    for spec, episode in ((spec_off, 1), (spec_off, 3), (to_spec(spec10), 1)):
        errs = surface_errors(spec, episode)
        for surface, e in errs.items():
            assert e["model"] < 1e-12, (episode, surface, e["model"])
    off = surface_errors(spec_off, 3)  # and without compensation the surfaces hang in the band
    assert np.abs(off["fcs/elevator-pos-rad"]["err"]).max() > 1.0
    assert np.abs(off["fcs/left-aileron-pos-rad"]["err"]).max() > 0.1


@pytest.mark.jsbsim
@pytest.mark.parametrize("profile", ["elevator_doublet", "aileron_doublet", "rudder_doublet",
                                     "throttle_step", "multi_axis_chirp", "delayed_chirp"])
def test_every_surface_follows_its_ideal_surface(spec40, profile):
    overrides = None
    if profile == "delayed_chirp":
        profile, overrides = "multi_axis_chirp", {"delay_steps": 9}
    episode = first_episode_with(spec40, profile)
    for surface, e in surface_errors(to_spec(spec40), episode, overrides).items():
        err, last = e["err"], e["last"]
        assert np.abs(err[e["settled"]]).max() < TOL_DEG, (surface, np.abs(err).argmax())
        assert abs(err[last].mean()) < MEAN_TOL_DEG, surface        # never stuck off-trim
        bound = SPLIT_DEG + 2e-3 if "left" in surface or "right" in surface else MEAN_TOL_DEG
        assert np.abs(err[last]).mean() < bound, surface


def test_surfaces_follow_synthetic_commands_without_jsbsim():
    """`compensate` + the chain model as plant: steps, reversals, chirp, rate-limit swings."""
    spec = spec_with()
    t = np.arange(2001) * spec["dt"]
    rng = np.random.default_rng(3)
    base = -0.09
    cmd = base + 0.01 * np.sin(2 * np.pi * 0.3 * t) + 0.3 * np.sign(np.sin(2 * np.pi * 0.2 * t)) \
        * (t > 2) + 0.05 * np.sin(2 * np.pi * (0.1 + 0.04 * t) * t) * (t > 20) \
        + 0.001 * rng.standard_normal(len(t)).cumsum() * 0.1
    for channel, signs in (("elevator", (1.0,)), ("aileron", (1.0, -1.0))):
        chains = [chain_of(spec, channel, s) for s in signs]
        written = actuators.compensate(cmd, chains, base, spec["actuators"]["settle_tol_rad"])
        assert np.all(np.abs(written) <= 1.0) and np.abs(written - cmd).max() < 0.6
        for ch in chains:
            x0 = float(ch.control(np.array([base]))[0])
            err = np.degrees(ch.simulate(written, x0) - ch.simulate(cmd, x0, hysteresis=False))
            settled = settled_mask(ch, cmd, x0)
            bound = TOL_DEG if channel == "elevator" else 2 * SPLIT_DEG + 1e-3
            assert np.abs(err[settled]).max() < bound, (channel, ch.sign)
            raw = np.degrees(ch.simulate(cmd, x0) - ch.simulate(cmd, x0, hysteresis=False))
            assert np.abs(raw).max() > 3 * bound   # uncompensated it would fail


@pytest.mark.jsbsim
def test_actuator_config_matches_c172x_xml(spec10):
    import xml.etree.ElementTree as ET
    from pathlib import Path

    import jsbsim
    root = ET.parse(Path(jsbsim.get_default_root_dir()) / "aircraft/c172x/c172x.xml").getroot()
    fcs = root.find("flight_control")

    def named(tag: str, name: str) -> ET.Element:
        return next(e for e in fcs.iter(tag) if e.get("name") == name)

    def num(el: ET.Element, path: str) -> float:
        found = el.find(path)
        return 0.0 if found is None else float(found.text)

    act = spec10["actuators"]
    for surface, scale, actuator in (("elevator", "fcs/elevator-control", "fcs/elevator-actuator"),
                                     ("aileron", "fcs/left-aileron-control",
                                      "fcs/left-aileron-actuator"),
                                     ("rudder", "fcs/rudder-control", None)):
        sc = named("aerosurface_scale", scale)
        assert [num(sc, "range/min"), num(sc, "range/max")] == act[surface]["range_deg"]
        assert num(sc, "gain") == actuators.DEG_GAIN
        if actuator is None:
            assert act[surface]["hysteresis_width_rad"] == 0.0 and act[surface]["clip_rad"] is None
            continue
        a = named("actuator", actuator)
        for key, path in (("lag_per_s", "lag"), ("rate_limit_radps", "rate_limit"),
                          ("hysteresis_width_rad", "hysteresis_width"), ("bias_rad", "bias")):
            assert num(a, path) == act[surface][key], (surface, key)
        assert [num(a, "clipto/min"), num(a, "clipto/max")] == act[surface]["clip_rad"]
    right = named("actuator", "fcs/right-aileron-actuator")
    left = named("actuator", "fcs/left-aileron-actuator")
    assert ET.tostring(right.find("clipto")) == ET.tostring(left.find("clipto"))
    assert named("aerosurface_scale", "fcs/right-aileron-control").find("input").text.strip() \
        == "-fcs/roll-trim-sum"
