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


# --------------------------------------------------------------------------- frozen reference
# A deliberately plain transcription of the first (op-by-op) implementation of f_phys and
# kinematic_step, kept here to pin the fast implementation to it; benchmarks/physics.py
# times it as the "before". Change it only together with the physics it describes.
class ReferencePrior:
    """The original C172Prior.forward, one small torch op at a time (from the YAML values)."""

    def __init__(self, cfg: dict, dtype: torch.dtype = F64,
                 coefficients: torch.Tensor | None = None) -> None:
        self.cfg, self.dtype = cfg, dtype

        def buffer(values: object) -> torch.Tensor:
            # built in the default dtype, then cast: what `C172Prior(...).to(dtype)` holds
            return torch.as_tensor(values).to(torch.get_default_dtype()).to(dtype)

        names = COEFFICIENT_NAMES
        values = buffer([float(cfg[n]) for n in names]) if coefficients is None else coefficients
        self.c = dict(zip(names, values.unbind(0)))
        inertia = torch.tensor(cfg["inertia_kgm2"], dtype=F64)
        self.mass = buffer(float(cfg["mass_kg"]))
        self.inertia, self.inertia_inv = buffer(inertia), buffer(torch.linalg.inv(inertia))
        self.aero_rp = buffer(cfg["aero_rp_offset_m"])
        self.thrust_rp = buffer(cfg["thrust_offset_m"])
        t0, lapse = cfg["isa_sea_level_temperature_K"], cfg["isa_lapse_rate_K_per_m"]
        self.isa_exponent = cfg["isa_gravity_mps2"] / (cfg["isa_gas_constant_J_per_kgK"]
                                                       * lapse) - 1.0
        theta = 1.0 - lapse * torch.tensor(float(cfg["density_altitude_m"]), dtype=F64) / t0
        self.rho0 = float(cfg["isa_sea_level_density_kgm3"] * theta.clamp_min(1e-3)
                          ** self.isa_exponent)

    def density(self, state: torch.Tensor) -> torch.Tensor:
        cfg = self.cfg
        if cfg["density_follows_pos_d"]:
            h = cfg["density_altitude_m"] - state[..., 11]
            theta = 1.0 - cfg["isa_lapse_rate_K_per_m"] * h / cfg["isa_sea_level_temperature_K"]
            rho = cfg["isa_sea_level_density_kgm3"] * theta.clamp_min(1e-3) ** self.isa_exponent
            return rho.to(state)
        return state.new_full(state.shape[:-1], self.rho0)

    def surfaces(self, control: torch.Tensor) -> torch.Tensor:
        cfg = self.cfg

        def scale(command: torch.Tensor, rng: list) -> torch.Tensor:
            lo, hi = rng
            deg = torch.where(command >= 0, command * hi, -command * lo)
            return deg * cfg["surface_gain_rad_per_deg"]

        cmd = control[..., :3].clamp(-1.0, 1.0)
        lim = cfg["elevator_limit_rad"]
        elev = scale(cmd[..., 0], cfg["elevator_range_deg"]) + cfg["elevator_bias_rad"]
        elev = elev.clamp(-lim, lim)
        lo, hi = cfg["aileron_limits_rad"]
        left = scale(cmd[..., 1], cfg["aileron_range_deg"]).clamp(lo, hi)
        right = scale(-cmd[..., 1], cfg["aileron_range_deg"]).clamp(lo, hi)
        rudder = scale(cmd[..., 2], cfg["rudder_range_deg"])
        return torch.stack((elev, 0.5 * (left - right), rudder), dim=-1)

    def aero(self, air: torch.Tensor, rates: torch.Tensor, surf: torch.Tensor,
             rho: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        cfg, c = self.cfg, self.c
        b, cbar = cfg["wing_span_m"], cfg["chord_m"]
        u, v, w = air.unbind(-1)
        p, q, r = rates.unbind(-1)
        de, da, dr = surf.unbind(-1)
        speed = torch.linalg.vector_norm(air, dim=-1).clamp_min(cfg["min_airspeed_mps"])
        alpha = torch.atan2(w, u)
        beta = torch.atan2(v, torch.sqrt(u * u + w * w + 1e-12))
        qbar_s = 0.5 * rho * speed * speed * cfg["wing_area_m2"]
        p_hat, q_hat, r_hat = p * b / (2.0 * speed), q * cbar / (2.0 * speed), r * b / (2.0 * speed)
        lift = c["CL_0"] + c["CL_alpha"] * alpha + c["CL_q"] * q_hat + c["CL_de"] * de
        drag = (c["CD_0"] + c["CD_alpha"] * alpha + c["CD_de_abs"] * de.abs()
                + c["CD_beta_abs"] * beta.abs())
        side = (c["CY_beta"] * beta + c["CY_p"] * p_hat + c["CY_r"] * r_hat + c["CY_da"] * da
                + c["CY_dr"] * dr)
        roll = (c["Cl_beta"] * beta + c["Cl_p"] * p_hat + c["Cl_r"] * r_hat + c["Cl_da"] * da
                + c["Cl_dr"] * dr)
        pitch = c["Cm_0"] + c["Cm_alpha"] * alpha + c["Cm_q"] * q_hat + c["Cm_de"] * de
        yaw = (c["Cn_beta"] * beta + c["Cn_p"] * p_hat + c["Cn_r"] * r_hat + c["Cn_da"] * da
               + c["Cn_dr"] * dr)
        ca, sa, cb, sb = torch.cos(alpha), torch.sin(alpha), torch.cos(beta), torch.sin(beta)
        fx = -drag * ca * cb - side * ca * sb + lift * sa
        fy = -drag * sb + side * cb
        fz = -drag * sa * cb - side * sa * sb - lift * ca
        force = torch.stack((fx, fy, fz), dim=-1) * qbar_s.unsqueeze(-1)
        moment = torch.stack((roll * b, pitch * cbar, yaw * b), dim=-1) * qbar_s.unsqueeze(-1)
        return force, moment

    def __call__(self, state: torch.Tensor, control: torch.Tensor,
                 wind: torch.Tensor) -> torch.Tensor:
        cfg, c = self.cfg, self.c
        batch = torch.broadcast_shapes(state.shape[:-1], control.shape[:-1], wind.shape[:-1])
        state, control = state.expand(*batch, 12), control.expand(*batch, 4)
        wind = wind.expand(*batch, 3)
        uvw, omega, euler = state[..., 0:3], state[..., 3:6], state[..., 6:9]
        phi, theta = euler[..., 0], euler[..., 1]
        rot = _reference_rotation(phi, theta, euler[..., 2])
        air = uvw - (rot.transpose(-1, -2) @ wind.unsqueeze(-1)).squeeze(-1)
        rho = self.density(state)
        force_a, moment_rp = self.aero(air, omega, self.surfaces(control), rho)
        moment_a = moment_rp + torch.linalg.cross(self.aero_rp.expand_as(force_a), force_a, dim=-1)
        speed = torch.linalg.vector_norm(air, dim=-1)
        t = control[..., 3].clamp(0.0, 1.0)
        ref = cfg["thrust_reference_density_kgm3"]
        thrust = (c["thrust_0_N"] + c["thrust_throttle_N"] * t + c["thrust_throttle2_N"] * t * t
                  + c["thrust_airspeed_Ns_per_m"] * speed) * rho / ref
        zeros = torch.zeros_like(thrust)
        force_t = torch.stack((thrust, zeros, zeros), dim=-1)
        torque = (c["prop_roll_moment_0_Nm"] * rho / ref
                  + c["prop_roll_moment_per_thrust_m"] * thrust)
        moment_t = torch.linalg.cross(self.thrust_rp.expand_as(force_t), force_t, dim=-1)
        moment_t = moment_t + torch.stack((torque, zeros, zeros), dim=-1)
        g = cfg["gravity_mps2"]
        gravity = torch.stack((-g * torch.sin(theta), g * torch.sin(phi) * torch.cos(theta),
                               g * torch.cos(phi) * torch.cos(theta)), dim=-1)
        uvw_dot = ((force_a + force_t) / self.mass + gravity
                   - torch.linalg.cross(omega, uvw, dim=-1))
        j_omega = (self.inertia @ omega.unsqueeze(-1)).squeeze(-1)
        rhs = moment_a + moment_t - torch.linalg.cross(omega, j_omega, dim=-1)
        omega_dot = (self.inertia_inv @ rhs.unsqueeze(-1)).squeeze(-1)
        euler_dot = _reference_euler_rates(euler, omega)
        pos_dot = (rot @ uvw.unsqueeze(-1)).squeeze(-1)
        return torch.cat((uvw_dot, omega_dot, euler_dot, pos_dot), dim=-1)


def _reference_rotation(phi: torch.Tensor, theta: torch.Tensor,
                        psi: torch.Tensor) -> torch.Tensor:
    cf, sf, ct, st = torch.cos(phi), torch.sin(phi), torch.cos(theta), torch.sin(theta)
    cp, sp = torch.cos(psi), torch.sin(psi)
    rows = ((ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp),
            (ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp),
            (-st, sf * ct, cf * ct))
    return torch.stack([torch.stack(r, dim=-1) for r in rows], dim=-2)


def _reference_euler_rates(euler: torch.Tensor, rates: torch.Tensor) -> torch.Tensor:
    phi, theta = euler[..., 0], euler[..., 1]
    p, q, r = rates.unbind(-1)
    cf, sf, ct, tt = torch.cos(phi), torch.sin(phi), torch.cos(theta), torch.tan(theta)
    a = q * sf + r * cf
    return torch.stack((p + a * tt, q * cf - r * sf, a / ct), dim=-1)


def reference_kinematic_step(state: torch.Tensor, next_dynamic: torch.Tensor, dt: float,
                             scheme: str = "heun") -> torch.Tensor:
    """The original kinematic_step (Heun or Euler attitude, trapezoidal position)."""
    pad = next_dynamic.new_zeros((*next_dynamic.shape[:-1], 6))
    state, nxt = torch.broadcast_tensors(state, torch.cat((next_dynamic, pad), dim=-1))
    nxt = nxt[..., :6]
    euler0 = state[..., 6:9]
    rate0 = _reference_euler_rates(euler0, state[..., 3:6])
    predictor = euler0 + dt * rate0
    euler1 = predictor if scheme == "euler" else euler0 + 0.5 * dt * (
        rate0 + _reference_euler_rates(predictor, nxt[..., 3:6]))

    def ned(e: torch.Tensor, uvw: torch.Tensor) -> torch.Tensor:
        rot = _reference_rotation(e[..., 0], e[..., 1], e[..., 2])
        return (rot @ uvw.unsqueeze(-1)).squeeze(-1)

    pos1 = state[..., 9:12] + 0.5 * dt * (ned(euler0, state[..., 0:3]) + ned(euler1, nxt[..., 0:3]))
    return torch.cat((nxt, euler1, pos1), dim=-1)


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


# --------------------------------------------------------------------------- fast == frozen
def _cfg_plain(**overrides: object) -> dict:
    cfg = _config()
    cfg.pop("_target_")
    cfg.update(overrides)
    return cfg


def _wide_batch(n: int, dtype: torch.dtype, seed: int = 0) -> tuple[torch.Tensor, ...]:
    """States, commands and wind well beyond the data's envelope.

    Big angles and rates, commands past their clips (|c| up to 1.2, throttle -0.2..1.2), 3 m/s
    wind.
    """
    gen = torch.Generator().manual_seed(seed)
    base = _t([51.4, 0.0, 0.95, 0, 0, 0, 0, 0.018, 0, 0, 0, 0])
    spread = _t([5, 3, 3, 0.3, 0.3, 0.3, 0.5, 0.3, 3, 100, 100, 50])
    x = base + spread * torch.randn(n, 12, generator=gen, dtype=F64)
    c = torch.rand(n, 4, generator=gen, dtype=F64) * 2.4 - 1.2
    w = 3.0 * torch.randn(n, 3, generator=gen, dtype=F64)
    return x.to(dtype), c.to(dtype), w.to(dtype)


def _assert_same(fast: torch.Tensor, ref: torch.Tensor, rel: float) -> None:
    """|fast - ref| <= rel * (largest |ref| of that channel over the batch), per channel.

    Relative to the channel's scale, not to each value: near trim u_dot is a difference of
    terms of ~10 m/s^2, so float32 rounding alone is ~1e-6 m/s^2 whatever the code.
    """
    assert fast.shape == ref.shape and fast.dtype == ref.dtype
    flat = ref.reshape(-1, ref.shape[-1])
    scale = flat.abs().amax(0).clamp_min(1e-300)
    err = ((fast - ref).reshape(flat.shape).abs().amax(0) / scale).max()
    assert float(err) <= rel, float(err)


# Computed with the first implementation (commit 7735901) in float64 before the rewrite.
_FROZEN_X = [[51.4348, 0.0, 0.9481, 0, 0, 0, -0.0031, 0.01843, 1.0, 0, 0, 0],
             [48.0, 2.5, 3.0, 0.2, -0.15, 0.1, 0.4, -0.1, -2.5, 120.0, -40.0, -30.0],
             [60.0, -4.0, -1.5, -0.3, 0.25, -0.2, -0.7, 0.3, 7.0, -5.0, 8.0, 12.0]]
_FROZEN_C = [[0.204876, -0.0815089, -0.0019022, 0.746694], [-0.6, 0.9, -0.4, 0.3],
             [1.3, -1.2, 1.1, 1.4]]
_FROZEN_W = [[0.0, 0.0, 0.0], [3.0, -2.0, 0.5], [-6.0, 4.0, -1.0]]
_FROZEN_XDOT = [
    [-0.02216260148309676, -0.005188865723753353, 0.003015692351535648,
     -3.2362030131845274e-05, 0.004275103184204896, -0.001798495914583847, 0.0, 0.0, 0.0,
     27.792588685271404, 43.289832048869435, 4.473050521669464e-05],
    [1.5388244804361317, -0.7159679604665778, -16.251946042870458, 5.278423346856997,
     6.527701548593077, 0.14204868793565573, 0.19661938897154188, -0.1771009833312978,
     0.033862519605208176, -37.285007023028804, -29.26870426106603, 8.510064757153648],
    [-0.04368181199547161, 9.535455125741388, 33.54573272507477, -5.073615534905163,
     -5.9424125580382325, -1.8632278932222284, -0.39713865357713407, 0.062367009373583915,
     -0.32870393085658983, 46.177154854969245, 34.90117780534031, -16.36545622035055],
]
_FROZEN_DYN_STEP = [0.1, -0.05, 0.02, 0.05, -0.03, 0.04]  # next dynamic = x[:6] + this
_FROZEN_KIN = [
    [51.534800000000004, -0.05, 0.9681000000000001, 0.05, -0.03, 0.04, -0.002592610058829727,
     0.01813124143951278, 1.0004009961767475, 0.5566444500819182, 0.8664803561118282,
     0.0003377325666651565],
    [48.1, 2.45, 3.02, 0.25, -0.18, 0.14, 0.4044059380690926, -0.1039764025993539,
     -2.499078388087621, 119.25362915084052, -40.58554335460227, -29.827774739173663],
    [60.1, -4.05, -1.48, -0.25, 0.22, -0.16, -0.7072935455183949, 0.30125457718983145,
     6.99394205801743, -4.073515673165674, 8.695747935041629, 11.672405323315585],
]


def test_prior_and_reference_reproduce_the_frozen_values(prior: C172Prior) -> None:
    x, c, w = _t(_FROZEN_X), _t(_FROZEN_C), _t(_FROZEN_W)
    want = _t(_FROZEN_XDOT)
    _assert_same(ReferencePrior(_cfg_plain())(x, c, w), want, 1e-15)  # the reference is frozen
    _assert_same(prior(x, c, w), want, 1e-10)
    nxt = x[:, :6] + _t(_FROZEN_DYN_STEP)
    _assert_same(reference_kinematic_step(x, nxt, DT), _t(_FROZEN_KIN), 1e-15)
    _assert_same(kinematic_step(x, nxt, DT), _t(_FROZEN_KIN), 1e-10)


@pytest.mark.parametrize("follows", [False, True])
@pytest.mark.parametrize(("dtype", "rel"), [(F64, 1e-10), (torch.float32, 1e-6)])
def test_fast_prior_equals_the_frozen_reference(follows: bool, dtype: torch.dtype,
                                                rel: float) -> None:
    cfg = _cfg_plain(density_follows_pos_d=follows)
    fast, ref = C172Prior(**cfg).to(dtype), ReferencePrior(cfg, dtype)
    x, c, w = _wide_batch(2048, dtype)
    assert (c.abs() > 1.0).any() and (x[:, 11].abs() > 50).any()  # clips and altitude hit
    _assert_same(fast(x, c, w), ref(x, c, w), rel)
    # leading batch dims and broadcasting: (4, 8, 12) against (8, 4) commands, (3,) wind
    xb, cb = x[:32].view(4, 8, 12), c[:8]
    _assert_same(fast(xb, cb, w[0]), ref(xb, cb, w[0]), rel)
    _assert_same(fast(x[0], c[0], w[0]), ref(x[0], c[0], w[0]), rel)  # unbatched


@pytest.mark.parametrize("scheme", ["heun", "euler"])
@pytest.mark.parametrize(("dtype", "rel"), [(F64, 1e-12), (torch.float32, 1e-6)])
def test_fast_kinematic_step_equals_the_frozen_reference(scheme: str, dtype: torch.dtype,
                                                         rel: float) -> None:
    x, _, _ = _wide_batch(1024, dtype, seed=1)
    nxt = x[:, :6] * 1.01 + 0.01
    _assert_same(kinematic_step(x, nxt, DT, attitude_scheme=scheme),
                 reference_kinematic_step(x, nxt, DT, scheme), rel)
    # broadcast: one state, many next dynamic states
    _assert_same(kinematic_step(x[0], nxt.view(4, 256, 6), DT, attitude_scheme=scheme),
                 reference_kinematic_step(x[0], nxt.view(4, 256, 6), DT, scheme), rel)
    angles = x[:64, 6:9]
    rot = body_to_ned(angles[:, 0], angles[:, 1], angles[:, 2])
    _assert_same(rot, _reference_rotation(angles[:, 0], angles[:, 1], angles[:, 2]), rel)
    _assert_same(euler_rates(angles, x[:64, 3:6]), _reference_euler_rates(angles, x[:64, 3:6]),
                 rel)


def test_fast_prior_gradients_equal_the_reference() -> None:
    # Gradients to the inputs and, with trainable=True, to every coefficient.
    cfg = _cfg_plain(trainable=True)
    fast = C172Prior(**cfg).double()
    x, c, w = (t.requires_grad_() for t in _wide_batch(64, F64, seed=2))
    weights = torch.randn(64, 12, generator=torch.Generator().manual_seed(3), dtype=F64)
    (fast(x, c, w) * weights).sum().backward()
    grads_fast = [t.grad.clone() for t in (x, c, w)] + [fast.coefficients.grad.clone()]
    for t in (x, c, w):
        t.grad = None
    coeff = fast.coefficients.detach().clone().requires_grad_()
    ref = ReferencePrior(cfg, F64, coefficients=coeff)
    (ref(x, c, w) * weights).sum().backward()
    grads_ref = [t.grad for t in (x, c, w)] + [coeff.grad]
    for name, got, want in zip(("state", "control", "wind", "coefficients"), grads_fast,
                               grads_ref):
        assert torch.isfinite(got).all(), name
        torch.testing.assert_close(got, want, rtol=1e-9, atol=1e-9 * float(want.abs().max()),
                                   msg=name)
    assert (grads_fast[3] != 0).sum() == len(COEFFICIENT_NAMES)  # every coefficient matters


def test_fast_path_follows_changed_buffers_and_coefficients() -> None:
    # The matrices are cached: in-place edits, load_state_dict and dtype moves must show.
    prior = _build()
    x, c, w = _wide_batch(16, torch.float32, seed=4)
    before = prior(x, c, w)
    state = prior.state_dict()
    assert set(state) == {"mass_kg", "inertia", "inertia_inv", "aero_rp_offset",
                          "thrust_offset", "coefficients"}  # checkpoints unchanged
    cm = COEFFICIENT_NAMES.index("Cm_alpha")
    state["coefficients"] = state["coefficients"].clone()
    state["coefficients"][cm] *= 2.0
    prior.load_state_dict(state)
    cfg = _cfg_plain(Cm_alpha=2.0 * _config()["Cm_alpha"])
    _assert_same(prior(x, c, w), ReferencePrior(cfg, torch.float32)(x, c, w), 1e-6)
    with torch.no_grad():
        prior.mass_kg.mul_(2.0)  # in place
    assert not torch.allclose(prior(x, c, w)[:, 0:3], before[:, 0:3])
    prior.mass_kg.div_(2.0)
    prior.coefficients[cm] /= 2.0
    _assert_same(prior(x, c, w), before, 1e-6)
    double = prior.double()(x.double(), c.double(), w.double())
    assert double.dtype == F64
    _assert_same(double, ReferencePrior(_cfg_plain(), F64)(x.double(), c.double(), w.double()),
                 1e-10)
    # trainable: an optimiser step (in place, under no_grad) shows in the next no-grad call;
    # matrices cached in inference mode never leak into autograd
    learn = _build(trainable=True)
    with torch.inference_mode():
        learn(x, c, w)
    learn(x, c, w).square().sum().backward()
    torch.optim.SGD(learn.parameters(), lr=1e-6).step()
    with torch.no_grad():
        moved = ReferencePrior(_cfg_plain(), torch.float32,
                               coefficients=learn.coefficients.detach().clone())(x, c, w)
        _assert_same(learn(x, c, w), moved, 1e-6)
        assert not torch.equal(learn(x, c, w), before)


def test_forward_agrees_with_forces_moments_breakdown(prior: C172Prior) -> None:
    # `forces_moments` (the readable per-source breakdown) and the fused forward agree.
    x, c, w = _wide_batch(256, F64, seed=5)
    fm = prior.forces_moments(x, c, w)
    omega, uvw = x[:, 3:6], x[:, 0:3]
    g = prior.gravity_mps2
    theta, phi = x[:, 7], x[:, 6]
    gravity = torch.stack((-g * torch.sin(theta), g * torch.sin(phi) * torch.cos(theta),
                           g * torch.cos(phi) * torch.cos(theta)), dim=-1)
    uvw_dot = ((fm["aero_force"] + fm["thrust_force"]) / prior.mass_kg + gravity
               - torch.linalg.cross(omega, uvw, dim=-1))
    moment = fm["aero_moment"] + fm["thrust_moment"]
    rhs = moment - torch.linalg.cross(omega, omega @ prior.inertia.T, dim=-1)
    out = prior(x, c, w)
    _assert_same(out[:, 0:3], uvw_dot, 1e-10)
    _assert_same(out[:, 3:6], rhs @ prior.inertia_inv.T, 1e-10)


# --------------------------------------------------------------------------- wind to body axes
def _jsbsim_tw2b(alpha: torch.Tensor, beta: torch.Tensor) -> torch.Tensor:
    """JSBSim's FGAuxiliary::UpdateWindMatrices, written out: wind axes to body axes."""
    ca, sa, cb, sb = alpha.cos(), alpha.sin(), beta.cos(), beta.sin()
    zero = torch.zeros_like(alpha)
    return torch.stack((torch.stack((ca * cb, -ca * sb, -sa), -1),
                        torch.stack((sb, cb, zero), -1),
                        torch.stack((sa * cb, -sa * sb, ca), -1)), -2)


def test_wind_to_body_table_is_jsbsims_rotation() -> None:
    """The fast prior's Tw2b terms rebuild JSBSim's matrix, a rotation (det 1, orthonormal).

    A sign slip in Tw2b(3,2) (+sa sb instead of -sa sb) once broke both.
    """
    from ustar.physics.rigid_body import _TW2B_TERMS
    gen = torch.Generator().manual_seed(0)
    alpha = (torch.rand(64, generator=gen, dtype=F64) - 0.5) * 1.2
    beta = (torch.rand(64, generator=gen, dtype=F64) - 0.5) * 1.2
    factors = torch.stack((alpha.cos(), alpha.sin(), beta.cos(), beta.sin(),
                           torch.ones_like(alpha)), -1)
    table = torch.zeros(64, 3, 3, dtype=F64)
    for row, col, first, second, sign in _TW2B_TERMS:
        table[:, row, col] = sign * factors[:, first] * factors[:, second]
    want = _jsbsim_tw2b(alpha, beta)
    torch.testing.assert_close(table, want, rtol=0, atol=1e-15)
    eye = torch.eye(3, dtype=F64).expand(64, 3, 3)
    torch.testing.assert_close(table @ table.transpose(-1, -2), eye, rtol=0, atol=1e-14)


def test_aero_force_is_tw2b_times_wind_axis_loads() -> None:
    """aero_forces_moments returns Tw2b @ (-D, Y, -L) qbar S, with JSBSim's Tw2b."""
    from ustar.physics import AERO_COEFFICIENTS, aero_forces_moments
    gen = torch.Generator().manual_seed(1)
    coeff = {n: torch.rand((), generator=gen, dtype=F64) - 0.5 for n in AERO_COEFFICIENTS}
    air = torch.tensor([[50.0, 6.0, 4.0], [40.0, -8.0, 9.0], [55.0, 3.0, -2.0]], dtype=F64)
    rates = torch.zeros(3, 3, dtype=F64)
    surfaces = torch.zeros(3, 3, dtype=F64)
    kw = dict(wing_area_m2=1.0, wing_span_m=1.0, chord_m=1.0, min_airspeed_mps=1.0)
    force, _ = aero_forces_moments(coeff, air, rates, surfaces, torch.tensor(2.0, dtype=F64),
                                   **kw)
    u, v, w = air.unbind(-1)
    alpha, beta = torch.atan2(w, u), torch.atan2(v, torch.sqrt(u * u + w * w))
    c = coeff
    lift = c["CL_0"] + c["CL_alpha"] * alpha
    drag = c["CD_0"] + c["CD_alpha"] * alpha + c["CD_beta_abs"] * beta.abs()
    side = c["CY_beta"] * beta
    qbar_s = 0.5 * 2.0 * (air * air).sum(-1)
    loads = torch.stack((-drag, side, -lift), -1) * qbar_s.unsqueeze(-1)
    want = (_jsbsim_tw2b(alpha, beta) @ loads.unsqueeze(-1)).squeeze(-1)
    torch.testing.assert_close(force, want, rtol=1e-12, atol=1e-10)


# --------------------------------------------------------------------------- prior fidelity
def _fidelity(name: str) -> dict:
    spec = OmegaConf.to_container(OmegaConf.load(CONFIG.parents[2] / f"fidelity/{name}.yaml"))
    assert isinstance(spec, dict)
    return spec


def test_exact_fidelity_is_the_files_prior(prior: C172Prior) -> None:
    exact = _build(fidelity=_fidelity("exact")).double()
    assert torch.equal(exact.coefficients, prior.coefficients)
    assert torch.equal(exact.inertia, prior.inertia)
    x, c, w = _t(_FROZEN_X), _t(_FROZEN_C), _t(_FROZEN_W)
    assert torch.equal(exact(x, c, w), prior(x, c, w))


def test_coarse_fidelity_scales_derivatives_thrust_and_inertia(prior: C172Prior) -> None:
    from ustar.physics.rigid_body import TRIM_TERMS

    spec = _fidelity("coarse")
    coarse = _build(fidelity=spec).double()
    assert coarse.fidelity["name"] == "coarse"
    have, file = coarse.coefficient_dict(), prior.coefficient_dict()
    for name in COEFFICIENT_NAMES:
        if name in TRIM_TERMS or name.startswith("prop_roll_moment"):
            factor = 1.0  # trim terms kept; the propeller torque follows the thrust
        elif name.startswith("thrust_"):
            factor = spec["thrust_scale"]
        else:
            factor = spec["aero_derivative_scale"]
        torch.testing.assert_close(have[name], file[name] * factor, rtol=1e-6, atol=0)  # float32
    torch.testing.assert_close(coarse.inertia, prior.inertia * spec["inertia_scale"])
    x, c, w = _t(_FROZEN_X), _t(_FROZEN_C), _t(_FROZEN_W)
    moved = (coarse(x, c, w) - prior(x, c, w))[:, :6].abs().amax()
    assert moved > 0.1  # m/s^2 or rad/s^2: a prior wrong enough to matter


@pytest.mark.parametrize(("spec", "message"), [
    ({"thrust_scale": 0.0}, "positive and finite"),
    ({"inertia_scale": float("nan")}, "positive and finite"),
    ({"mass_scale": 0.9}, "unknown keys"),
])
def test_bad_fidelity_is_refused(spec: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        _direct(fidelity=spec)


@pytest.mark.slow  # torch.compile's first call takes about a minute on 2 cores
def test_compiled_prior_equals_the_eager_one_with_gradients() -> None:
    """``compile=true`` (train.py) swaps in the compiled derivative under autograd only."""
    eager, compiled = _build(), _build()
    compiled.compiled = True
    x, c, w = _wide_batch(256, torch.float32, seed=4)
    xs = [x.clone().requires_grad_() for _ in range(2)]
    weights = torch.randn(256, 12, generator=torch.Generator().manual_seed(5))
    outs = [rk4_step(p, xi, c, w, DT) for p, xi in ((eager, xs[0]), (compiled, xs[1]))]
    _assert_same(outs[1], outs[0], 1e-5)
    for out in outs:
        (out * weights).sum().backward()
    torch.testing.assert_close(xs[1].grad, xs[0].grad, rtol=1e-4,
                               atol=1e-5 * float(xs[0].grad.abs().max()))
    with torch.no_grad():  # evaluation stays eager: bit for bit
        assert torch.equal(compiled(x, c, w), eager(x, c, w))
