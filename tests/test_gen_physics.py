"""Physics of the generator: positions, surfaces, delay, mass, density, wind, noise (SPEC §1)."""

from __future__ import annotations

import numpy as np
import pytest

from ustar.data.generate import compose_dataset_config, to_spec
from ustar.data.generation import actuators, massprops, sim
from ustar.data.generation.wind import ou_wind

pytestmark = pytest.mark.jsbsim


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


def test_kinematic_position_matches_jsbsim_local_position(spec10):
    cols, _ = sim.simulate_episode(spec10, 3)
    for axis in "ned":
        err = np.abs(cols[f"pos_{axis}"] - cols[f"jsb_pos_{axis}"]).max()
        assert err < 2e-3, (axis, err)
    assert np.abs(cols["pos_n"]).max() + np.abs(cols["pos_e"]).max() > 400.0  # it did fly


def test_initial_state_is_trim_plus_perturbation(spec10):
    cols, params = sim.simulate_episode(spec10, 5)
    trim, d = params["trim"], params["perturbation"]
    assert cols["phi"][0] == pytest.approx(trim["phi_rad"] + d["phi_rad"], abs=1e-9)
    assert cols["theta"][0] == pytest.approx(trim["theta_rad"] + d["theta_rad"], abs=1e-9)
    assert cols["q"][0] == pytest.approx(d["q_radps"], abs=1e-9)
    assert cols["wind_n"][0] == params["wind_mean_mps"][0]  # OU starts at its mean
    assert 0.7 < trim["throttle"] < 0.82  # SPEC §1.2: trim throttle about 0.72-0.80
    assert abs(d["u_mps"]) <= 1.0 and abs(d["phi_rad"]) <= 0.03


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
