"""Tests of the compact c172x physics prior (ustar.physics, SPEC §3).

The JSBSim tests trim the bundled c172x at 1000 m (notes/jsbsim-c172x.md: IC write order,
``set_dt(0.02)`` before ``load_model``, ``JSBSIM_DEBUG=0``, output to a temp dir) and
compare f_phys with the simulator: near-zero derivatives at trim, and the right sign and
size of every dynamic derivative in a 10 s manoeuvre.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import hydra
import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from ustar.physics import (
    COEFFICIENT_NAMES,
    C172Prior,
    PhysicsStep,
    body_to_ned,
    euler_rates,
    kinematic_step,
    rk4_step,
)

CONFIG = Path(__file__).resolve().parents[1] / "conf/model/physics/c172x_linear.yaml"
DT = 0.02
FT = 0.3048
F64 = torch.float64


def _config() -> dict:
    cfg = OmegaConf.to_container(OmegaConf.load(CONFIG), resolve=True)
    assert isinstance(cfg, dict)
    return cfg


def _build(**overrides: object) -> C172Prior:
    cfg = _config()
    cfg.update(overrides)
    return hydra.utils.instantiate(cfg)


def _direct(**overrides: object) -> C172Prior:
    """Construct without Hydra (whose InstantiationException would wrap our ValueError)."""
    cfg = _config()
    cfg.pop("_target_")
    cfg.update(overrides)
    return C172Prior(**{k: v for k, v in cfg.items() if v is not _DROP})


_DROP = object()


@pytest.fixture(scope="module")
def prior() -> C172Prior:
    return _build().double()


def _t(x: object) -> torch.Tensor:
    return torch.as_tensor(np.asarray(x, dtype=np.float64), dtype=F64)


# --------------------------------------------------------------------------- JSBSim helpers
def _trimmed(kt: float, *, gamma_deg: float = 0.0, psi_deg: float = 0.0,
             wind_fps: float = 0.0, wind_dir_deg: float = 0.0, tmp: Path) -> object:
    """A fresh c172x trimmed in level flight at 1000 m, `kt` true airspeed."""
    os.environ["JSBSIM_DEBUG"] = "0"
    jsbsim = pytest.importorskip("jsbsim")
    fdm = jsbsim.FGFDMExec(None)
    fdm.set_output_path(str(tmp))
    fdm.set_dt(DT)  # before load_model, or the FCS keeps 1/120 s
    assert fdm.load_model("c172x")
    fdm["ic/vw-mag-fps"] = 0.0  # first: with vt = 0 writing beta would reset psi
    for name, value in (("ic/vt-kts", kt), ("ic/alpha-deg", 0.0), ("ic/beta-deg", 0.0),
                        ("ic/gamma-deg", gamma_deg), ("ic/phi-deg", 0.0),
                        ("ic/psi-true-deg", psi_deg), ("ic/lat-geod-deg", 45.0),
                        ("ic/long-gc-deg", 0.0), ("ic/h-sl-ft", 1000.0 / FT),
                        ("ic/vw-mag-fps", wind_fps), ("ic/vw-dir-deg", wind_dir_deg)):
        fdm[name] = value
    fdm.run_ic()
    fdm["propulsion/set-running"] = -1  # every reset stops the engine
    fdm["propulsion/fuel_freeze"] = 1
    fdm["simulation/do_simple_trim"] = 1  # raises jsbsim.TrimFailureError on failure
    return fdm


def _state(fdm: object) -> list[float]:
    g = fdm.__getitem__  # type: ignore[attr-defined]
    return [g("velocities/u-fps") * FT, g("velocities/v-fps") * FT, g("velocities/w-fps") * FT,
            g("velocities/p-rad_sec"), g("velocities/q-rad_sec"), g("velocities/r-rad_sec"),
            g("attitude/phi-rad"), g("attitude/theta-rad"), g("attitude/psi-rad"), 0.0, 0.0, 0.0]


def _commands(fdm: object) -> list[float]:
    """The normalised commands the model sees: command + trim, as the c172x summers add them."""
    g = fdm.__getitem__  # type: ignore[attr-defined]
    return [g("fcs/elevator-cmd-norm") + g("fcs/pitch-trim-cmd-norm"),
            g("fcs/aileron-cmd-norm") + g("fcs/roll-trim-cmd-norm"),
            g("fcs/rudder-cmd-norm") + g("fcs/yaw-trim-cmd-norm"),
            g("fcs/throttle-cmd-norm")]


def _wind(fdm: object) -> list[float]:
    g = fdm.__getitem__  # type: ignore[attr-defined]
    return [g(f"atmosphere/wind-{a}-fps") * FT for a in ("north", "east", "down")]


def _surface_commands(fdm: object, prior: C172Prior) -> list[float]:
    """Commands equivalent to JSBSim's actual surface angles (backlash and lag removed).

    The generator compensates the actuator backlash so that surfaces follow commands; here
    we invert the prior's own command-to-surface map on the real surface angles instead,
    which also removes the 1/60 s elevator lag and the one-step write delay.
    """
    g = fdm.__getitem__  # type: ignore[attr-defined]
    sm = prior.surfaces
    elev = g("fcs/elevator-pos-rad") - sm.elevator_bias_rad
    lo, hi = sm.elevator_range_deg
    elev_cmd = elev / (sm.gain_rad_per_deg * (hi if elev >= 0 else -lo))
    a_lo, a_hi = sm.aileron_range_deg
    ail_cmd = g("fcs/effective-aileron-pos") / (sm.gain_rad_per_deg * 0.5 * (a_hi - a_lo))
    r_lo, r_hi = sm.rudder_range_deg
    rud = g("fcs/rudder-pos-rad")
    rud_cmd = rud / (sm.gain_rad_per_deg * (r_hi if rud >= 0 else -r_lo))
    return [elev_cmd, ail_cmd, rud_cmd, g("fcs/throttle-pos-norm")]


def _manoeuvre(tmp: Path, prior: C172Prior, seconds: float = 10.0) -> dict[str, np.ndarray]:
    """Fly from a 100 kt trim: elevator, aileron, rudder doublets, then a throttle step.

    Returns states (N, 12) with pos from the trapezoid of JSBSim's NED velocity, the NED
    velocity (N, 3), unwrapped psi, commands (N, 4), surface-equivalent commands (N, 4).
    """
    fdm = _trimmed(100.0, psi_deg=359.5, tmp=tmp)  # heading crosses north: psi wraps in JSBSim
    trim = _commands(fdm)
    aileron_trim = fdm["fcs/aileron-cmd-norm"]
    throttle_trim = fdm["fcs/throttle-cmd-norm"]
    rows, vel, cmds, surf = [], [], [], []
    for k in range(round(seconds / DT) + 1):
        t = k * DT
        rows.append(_state(fdm))
        vel.append([fdm[f"velocities/v-{a}-fps"] * FT for a in ("north", "east", "down")])
        surf.append(_surface_commands(fdm, prior))
        de = 0.1 if 1.0 <= t < 2.0 else -0.1 if 2.0 <= t < 3.0 else 0.0
        da = 0.1 if 3.0 <= t < 4.0 else -0.1 if 4.0 <= t < 5.0 else 0.0
        dr = 0.2 if 5.0 <= t < 6.0 else -0.2 if 6.0 <= t < 7.0 else 0.0
        dt_ = 0.1 if t >= 7.0 else 0.0
        fdm["fcs/elevator-cmd-norm"] = de
        fdm["fcs/aileron-cmd-norm"] = aileron_trim + da
        fdm["fcs/rudder-cmd-norm"] = trim[2] + dr
        fdm["fcs/throttle-cmd-norm"] = throttle_trim + dt_
        cmds.append(_commands(fdm))
        fdm.run()
    states = np.array(rows)
    states[:, 8] = np.unwrap(states[:, 8])
    v = np.array(vel)
    states[1:, 9:12] = np.cumsum(0.5 * DT * (v[1:] + v[:-1]), axis=0)  # SPEC §1.1 trapezoid
    return {"states": states, "ned_velocity": v, "commands": np.array(cmds),
            "surfaces": np.array(surf)}


# --------------------------------------------------------------------------- config
def test_config_declares_package_target_and_every_coefficient() -> None:
    first = CONFIG.read_text().splitlines()[0]
    assert first == "# @package model.net.physics"
    cfg = _config()
    assert cfg["_target_"] == "ustar.physics.C172Prior"
    assert cfg["trainable"] is False
    assert set(COEFFICIENT_NAMES) <= set(cfg)
    # every coefficient line names its source (table/function or fit) in a comment
    for line in CONFIG.read_text().splitlines():
        key = line.split(":")[0].strip()
        if key in COEFFICIENT_NAMES:
            assert "#" in line, f"{key} has no source comment"


def test_bad_config_is_rejected_with_the_key() -> None:
    with pytest.raises(ValueError, match=r"missing \['Cm_alpha'\]"):
        _direct(Cm_alpha=_DROP)
    with pytest.raises(ValueError, match=r"unknown \['CM_alpha'\]"):
        _direct(CM_alpha=1.0)
    with pytest.raises(ValueError, match="inertia_kgm2"):
        _direct(inertia_kgm2=[[1.0, 2.0, 0.0], [2.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    with pytest.raises(ValueError, match="mass_kg"):
        _direct(mass_kg=0.0)
    with pytest.raises(ValueError, match="elevator_range_deg"):
        _direct(elevator_range_deg=[5.0, 23.0])
    with pytest.raises(ValueError, match="thrust_offset_m"):
        _direct(thrust_offset_m=[1.0, 0.0])


# --------------------------------------------------------------------------- trim
# Tolerances: 0.1 m/s^2 is 1 % of g; 0.02 rad/s^2 is about 2 % of the pitch acceleration of
# the data's 0.1 elevator doublet (0.04 rad of elevator -> 0.9 rad/s^2 at 100 kt). At 90
# and 110 kt the alpha-dependent tables (CDwbh, Clr, CLalpha) sit further from where they
# were linearised, hence 1.5x. Measured: |d uvw| <= 0.025, |d pqr| <= 0.0045 (docs/physics.md).
@pytest.mark.jsbsim
@pytest.mark.parametrize(("kt", "tol_acc", "tol_ang"), [(100.0, 0.1, 0.02), (90.0, 0.15, 0.03),
                                                        (110.0, 0.15, 0.03)])
def test_trim_point_is_an_equilibrium(prior: C172Prior, tmp_path: Path, kt: float,
                                      tol_acc: float, tol_ang: float) -> None:
    fdm = _trimmed(kt, tmp=tmp_path)
    d = prior(_t(_state(fdm)), _t(_commands(fdm)), _t(_wind(fdm)))
    assert d[:3].abs().max() < tol_acc, d[:3]
    assert d[3:6].abs().max() < tol_ang, d[3:6]
    # kinematic part: level flight at the trim airspeed
    assert abs(float(d[11])) < 0.05  # climb rate [m/s]
    assert float(torch.linalg.vector_norm(d[9:12])) == pytest.approx(kt * 1852 / 3600, rel=1e-3)


@pytest.mark.jsbsim
def test_trim_in_wind_needs_the_relative_airflow(prior: C172Prior, tmp_path: Path) -> None:
    # 6 m/s crosswind: 6.7 deg of sideslip at trim. Only the wind-relative airflow balances it.
    fdm = _trimmed(100.0, psi_deg=30.0, wind_fps=6.0 / FT, wind_dir_deg=300.0, tmp=tmp_path)
    wind = _t(_wind(fdm))
    assert float(torch.linalg.vector_norm(wind)) == pytest.approx(6.0, rel=1e-6)
    x, c = _t(_state(fdm)), _t(_commands(fdm))
    d = prior(x, c, wind)
    assert d[:3].abs().max() < 0.15, d[:3]
    assert d[3:6].abs().max() < 0.04, d[3:6]
    still = prior(x, c, torch.zeros(3, dtype=F64))
    assert (still[:6] - d[:6]).abs().max() > 0.3  # ignoring the wind is far from trim


@pytest.mark.jsbsim
def test_thrust_constants_reproduce_jsbsim_propeller(prior: C172Prior, tmp_path: Path) -> None:
    # Steady trims off the fit's centre: climbing, descending, slow, fast.
    for kt, gamma in ((90.0, 2.0), (100.0, -2.0), (110.0, 1.0), (95.0, 0.0)):
        fdm = _trimmed(kt, gamma_deg=gamma, tmp=tmp_path)
        x = _t(_state(fdm))
        fm = prior.forces_moments(x, _t(_commands(fdm)), _t(_wind(fdm)))
        thrust_n = fdm["propulsion/engine/thrust-lbs"] * 4.448222
        assert float(fm["thrust_force"][0]) == pytest.approx(thrust_n, abs=80.0)
        torque = fdm["moments/l-prop-lbsft"] * 1.355818
        assert float(fm["thrust_moment"][0]) == pytest.approx(torque, abs=30.0)


@pytest.mark.jsbsim
def test_surface_map_matches_the_c172x_flight_controls(prior: C172Prior, tmp_path: Path) -> None:
    # The actuators have backlash: a surface approached from above rests at input + w/2,
    # from below at input - w/2. The mean of both approaches is the backlash-free map.
    fdm = _trimmed(100.0, tmp=tmp_path)
    fdm["fcs/pitch-trim-cmd-norm"] = 0.0
    for cmd in (-0.6, -0.15, 0.15, 0.6):
        reached = []
        for start in (cmd - 0.3, cmd + 0.3):
            for value in (start, cmd):
                fdm["fcs/elevator-cmd-norm"] = value
                fdm["fcs/aileron-cmd-norm"] = value
                fdm["fcs/rudder-cmd-norm"] = value
                for _ in range(25):  # 0.5 s: the 1/60 s elevator lag and the rate limit settle
                    fdm.run()
            reached.append([fdm["fcs/elevator-pos-rad"], fdm["fcs/effective-aileron-pos"],
                            fdm["fcs/rudder-pos-rad"]])
        want = prior.surfaces(_t([cmd, cmd, cmd, 0.7])).numpy()
        np.testing.assert_allclose(np.mean(reached, axis=0), want, atol=1e-4)


# --------------------------------------------------------------------------- real flight
def _derivative_agreement(prior: C172Prior, flight: dict[str, np.ndarray],
                          controls: str) -> tuple[np.ndarray, np.ndarray]:
    states = flight["states"]
    truth = (states[2:, :6] - states[:-2, :6]) / (2 * DT)  # central differences
    pred = prior(_t(states[1:-1]), _t(flight[controls][1:-1]),
                 torch.zeros(3, dtype=F64)).numpy()[:, :6]
    corr = np.array([np.corrcoef(pred[:, i], truth[:, i])[0, 1] for i in range(6)])
    ratio = np.sqrt((pred**2).mean(0) / (truth**2).mean(0))
    return corr, ratio


@pytest.mark.jsbsim
def test_derivatives_have_right_sign_and_size_in_flight(prior: C172Prior,
                                                        tmp_path: Path) -> None:
    flight = _manoeuvre(tmp_path, prior)
    corr, ratio = _derivative_agreement(prior, flight, "surfaces")
    # measured (docs/physics.md): corr >= 0.95, RMS ratio 0.9-1.15 for every derivative
    assert (corr > 0.8).all(), corr
    assert ((ratio > 0.5) & (ratio < 2.0)).all(), ratio
    # Raw commands, actuator backlash left in (this test does not compensate it; the
    # generator does): the elevator doublet's 0.1 moves the surface by less than half as
    # much, so q_dot is overestimated (measured ratio 5.7); every other channel stays sane.
    corr_raw, ratio_raw = _derivative_agreement(prior, flight, "commands")
    assert (corr_raw > 0.3).all(), corr_raw
    others = [0, 1, 2, 3, 5]
    assert ((ratio_raw[others] > 0.2) & (ratio_raw[others] < 5.0)).all(), ratio_raw
    assert ratio_raw[4] > 2.0  # the backlash effect is real: compensate it in the data


@pytest.mark.jsbsim
def test_kinematic_step_reproduces_a_jsbsim_trajectory(tmp_path: Path, prior: C172Prior) -> None:
    flight = _manoeuvre(tmp_path, prior)
    x = _t(flight["states"])
    assert float(x[0, 8]) < 2 * math.pi < float(x[:, 8].max())  # crossed north, unwrapped
    # one step from every recorded state
    one = kinematic_step(x[:-1], x[1:, :6], DT)
    assert (one[:, :6] == x[1:, :6]).all()
    # Heun vs JSBSim's own attitude step (rates at k): differs by dt/2 * (rate jump), at
    # most 2.2e-4 rad right after the aileron step, 4e-5 rad RMS.
    assert (one[:, 6:9] - x[1:, 6:9]).abs().max() < 5e-4  # rad
    assert (one[:, 6:9] - x[1:, 6:9]).square().mean().sqrt() < 1e-4
    assert (one[:, 9:12] - x[1:, 9:12]).abs().max() < 2e-4  # m: the data's own trapezoid
    jsb = kinematic_step(x[:-1], x[1:, :6], DT, attitude_scheme="euler")
    assert (jsb[:, 6:9] - x[1:, 6:9]).abs().max() < 5e-6  # JSBSim's scheme: near exact
    # recursively over 10 s: attitude from the rates alone, position from attitude + uvw
    state = x[0]
    for k in range(1, x.shape[0]):
        state = kinematic_step(state, x[k, :6], DT)
    assert (state[6:9] - x[-1, 6:9]).abs().max() < 2e-3
    assert (state[9:12] - x[-1, 9:12]).abs().max() < 0.5  # of about 500 m flown


# --------------------------------------------------------------------------- integration
def test_rk4_matches_an_analytic_oscillator_with_fourth_order_error() -> None:
    omega = 6.2  # rad/s, the c172x short-period frequency

    def f(x: torch.Tensor, c: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
        return torch.stack((x[..., 1], -(omega**2) * x[..., 0]), dim=-1)

    errors = []
    exact = torch.tensor([math.cos(omega), -omega * math.sin(omega)], dtype=F64)
    for dt in (0.02, 0.01):
        x = torch.tensor([1.0, 0.0], dtype=F64)
        for _ in range(round(1.0 / dt)):
            x = rk4_step(f, x, torch.zeros(4), torch.zeros(3), dt)
        err = x - exact
        errors.append(float(torch.hypot(err[0], err[1] / omega)))  # amplitude-scaled
    assert errors[0] < 2e-5
    assert errors[0] / errors[1] == pytest.approx(16.0, rel=0.1)  # 4th order


def test_rk4_of_the_prior_in_free_fall_without_air() -> None:
    # No aerodynamics, no thrust: free fall in the body frame of a level aircraft.
    zero = dict.fromkeys(COEFFICIENT_NAMES, 0.0)
    falling = _build(**zero).double()
    x0 = _t([50.0, 0, 0, 0, 0, 0, 0, 0, 0.3, 0, 0, 0])
    x = x0
    for _ in range(50):
        x = rk4_step(falling, x, _t([0, 0, 0, 0.5]), torch.zeros(3, dtype=F64), DT)
    g, t = falling.gravity_mps2, 1.0
    assert float(x[2]) == pytest.approx(g * t, rel=1e-9)
    assert float(x[11]) == pytest.approx(0.5 * g * t * t, rel=1e-9)
    assert float(x[9]) == pytest.approx(50.0 * t * math.cos(0.3), rel=1e-9)
    assert float(x[10]) == pytest.approx(50.0 * t * math.sin(0.3), rel=1e-9)


def test_physics_step_holds_trim_and_flies_forward(prior: C172Prior) -> None:
    # Reconstructed trim at 100 kt (values of the JSBSim trim, rounded).
    x = _t([51.4348, 0.0, 0.9481, 0, 0, 0, -0.0031, 0.01843, 1.0, 0, 0, 0])
    c = _t([0.204876, -0.0815089, -0.0019022, 0.746694])
    step = PhysicsStep(prior, DT)
    nxt = step(x, c, torch.zeros(3, dtype=F64))
    assert (nxt[:6] - x[:6]).abs().max() < 2e-3  # dynamic states barely move
    assert float(nxt[8]) == pytest.approx(1.0, abs=1e-4)
    horizontal = float(torch.hypot(nxt[9], nxt[10]))
    assert horizontal == pytest.approx(51.44 * DT, rel=2e-3)
    with pytest.raises(ValueError, match="dt"):
        PhysicsStep(prior, 0.0)


def test_kinematic_step_constant_rates_and_unwrapped_psi() -> None:
    # Level turn: r constant, phi = theta = 0 -> psi grows linearly, no wrapping past pi.
    x = _t([50.0, 0, 0, 0, 0, 0.2, 0, 0, math.pi - 0.01, 0, 0, 0])
    for _ in range(50):
        x = kinematic_step(x, x[:6], DT)
    assert float(x[8]) == pytest.approx(math.pi - 0.01 + 0.2, abs=1e-12)
    # the trapezoid of a circle: chord of radius V/r, to the trapezoid's O(dt^2)
    radius, ang = 50.0 / 0.2, 0.2
    psi0 = math.pi - 0.01
    exact_n = radius * (math.sin(psi0 + ang) - math.sin(psi0))
    exact_e = -radius * (math.cos(psi0 + ang) - math.cos(psi0))
    assert float(x[9]) == pytest.approx(exact_n, abs=0.01)
    assert float(x[10]) == pytest.approx(exact_e, abs=0.01)


# --------------------------------------------------------------------------- rotation
def test_body_to_ned_is_a_rotation_with_aerospace_convention() -> None:
    angles = torch.rand(7, 3, dtype=F64) * 2 - 1
    rot = body_to_ned(angles[:, 0], angles[:, 1], angles[:, 2])
    assert rot.shape == (7, 3, 3)
    eye = torch.eye(3, dtype=F64).expand(7, 3, 3)
    assert torch.allclose(rot @ rot.transpose(-1, -2), eye, atol=1e-12)
    assert torch.allclose(torch.linalg.det(rot), torch.ones(7, dtype=F64))
    east = body_to_ned(_t(0.0), _t(0.0), _t(math.pi / 2)) @ _t([1.0, 0, 0])
    assert torch.allclose(east, _t([0.0, 1.0, 0.0]), atol=1e-12)  # heading 90: nose east
    climb = body_to_ned(_t(0.0), _t(0.1), _t(0.0)) @ _t([1.0, 0, 0])
    assert float(climb[2]) == pytest.approx(-math.sin(0.1))  # nose up: velocity upward
    rates = euler_rates(_t([0.3, 0.0, 0.0]), _t([0.0, 0.1, 0.0]))
    assert torch.allclose(rates, _t([0.0, 0.1 * math.cos(0.3), 0.1 * math.sin(0.3)]))


# --------------------------------------------------------------------------- batching, grads
def test_batched_broadcast_equals_loop_and_bad_shapes_fail(prior: C172Prior) -> None:
    gen = torch.Generator().manual_seed(0)
    base = _t([51.4, 0.0, 0.95, 0, 0, 0, 0, 0.018, 0.0, 0, 0, 0])
    x = base + 0.05 * torch.randn(3, 5, 12, generator=gen, dtype=F64)
    c = _t([0.2, -0.08, 0.0, 0.75])  # (4,) broadcast over (3, 5)
    w = 2.0 * torch.randn(5, 3, generator=gen, dtype=F64)  # broadcast over the first axis
    out = prior(x, c, w)
    assert out.shape == (3, 5, 12)
    for i in range(3):
        for j in range(5):
            assert torch.allclose(out[i, j], prior(x[i, j], c, w[j]), atol=1e-12)
    assert out.dtype == F64
    assert prior.float()(x.float(), c.float(), w.float()).dtype == torch.float32
    prior.double()
    with pytest.raises(ValueError, match="control"):
        prior(x, torch.zeros(3, dtype=F64), w)
    with pytest.raises(ValueError, match="state"):
        prior(x[..., :6], c, w)
    with pytest.raises(ValueError, match="next_dynamic"):
        kinematic_step(x, x, DT)
    with pytest.raises(ValueError, match="attitude_scheme"):
        kinematic_step(x, x[..., :6], DT, attitude_scheme="rk4")


def test_dynamics_are_invariant_to_position_and_still_air_heading(prior: C172Prior) -> None:
    x = _t([51.4, 0.3, 0.95, 0.01, -0.02, 0.03, 0.05, 0.018, 0.0, 0, 0, 0])
    c, still = _t([0.2, -0.08, 0.0, 0.75]), torch.zeros(3, dtype=F64)
    moved = x.clone()
    moved[8:12] = _t([2.0, 100.0, -30.0, 7.0])
    assert torch.allclose(prior(x, c, still)[:9], prior(moved, c, still)[:9], atol=1e-12)
    # ... but the heading matters once there is wind
    wind = _t([5.0, 0.0, 0.0])
    assert (prior(x, c, wind)[:6] - prior(moved, c, wind)[:6]).abs().max() > 0.1


def test_gradients_flow_and_gradcheck(prior: C172Prior) -> None:
    x = _t([51.4, 0.3, 0.95, 0.01, -0.02, 0.03, 0.05, 0.018, 0.2, 0, 0, 0]).requires_grad_()
    c = _t([0.2, -0.08, 0.01, 0.75]).requires_grad_()
    w = _t([1.0, -2.0, 0.1]).requires_grad_()
    assert torch.autograd.gradcheck(prior, (x, c, w))
    step = PhysicsStep(prior, DT)
    step(x, c, w).sum().backward()
    for g in (x.grad, c.grad, w.grad):
        assert g is not None and torch.isfinite(g).all() and g.abs().sum() > 0


def test_trainable_makes_coefficients_parameters() -> None:
    fixed = _build()
    assert list(fixed.parameters()) == []
    learn = _build(trainable=True).double()
    params = dict(learn.named_parameters())
    assert list(params) == ["coefficients"]
    assert params["coefficients"].shape == (len(COEFFICIENT_NAMES),)
    x = _t([51.4, 0.3, 0.95, 0.01, -0.02, 0.03, 0.05, 0.018, 0.2, 0, 0, 0])
    learn(x, _t([0.2, -0.08, 0.01, 0.75]), _t([1.0, -2.0, 0.1])).square().sum().backward()
    grad = dict(zip(COEFFICIENT_NAMES, params["coefficients"].grad))
    assert all(torch.isfinite(v) for v in grad.values())
    for name in ("CL_alpha", "Cm_de", "Cn_beta", "thrust_throttle_N"):
        assert grad[name] != 0, name
    assert float(learn.coefficient_dict()["Cm_alpha"].detach()) == pytest.approx(-1.8)



def test_density_model_isa_and_optional_altitude_dependence() -> None:
    fixed = _build().double()
    assert float(fixed.nominal_density) == pytest.approx(1.111668, abs=5e-5)  # JSBSim, 1000 m
    varying = _build(density_follows_pos_d=True).double()
    x = _t([51.4, 0.0, 0.95, 0, 0, 0, 0, 0.018, 0.0, 0, 0, 0])
    higher = x.clone()
    higher[11] = -500.0  # 500 m above the start
    assert float(varying.density(x)) == pytest.approx(float(fixed.nominal_density), rel=1e-9)
    assert float(varying.density(higher)) == pytest.approx(1.05807, abs=1e-4)  # ISA 1500 m
    c, w = _t([0.2, -0.08, 0.0, 0.75]), torch.zeros(3, dtype=F64)
    # thinner air: less lift, so the aircraft sinks (w_dot > 0) relative to sea-level density
    assert float(varying(higher, c, w)[2]) > float(varying(x, c, w)[2]) + 0.3
    assert torch.equal(fixed(higher, c, w)[:9], fixed(x, c, w)[:9])  # default: invariant
