"""One JSBSim c172x episode: trim, perturb, excite, fly, record (SPEC §1).

A fresh `FGFDMExec` per episode; mass/inertia through point masses (`massprops`), aero and
density scaling through the density override (written every step: the override does not
follow altitude), the control delay as a FIFO and the backlash compensation (`actuators`), the
OU wind (`wind`), observation noise (`noise`), and the flight-envelope check (`envelope`).
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from functools import lru_cache
from typing import Any

import numpy as np

from ustar.channels import CONTROL_NAMES, POSITION_SLICE, PSI_INDEX, STATE_NAMES, VELOCITY
from ustar.data.generation import actuators, envelope, maneuvers, massprops, noise, sampling
from ustar.data.generation.wind import ou_wind
from ustar.frames import FT, dcm_ned_to_body, geodetic_to_ned

#: JSBSim properties read every sample (fps, rad, rad/s, geodetic), in this order
READ = ("velocities/u-fps", "velocities/v-fps", "velocities/w-fps",
        "velocities/p-rad_sec", "velocities/q-rad_sec", "velocities/r-rad_sec",
        "attitude/phi-rad", "attitude/theta-rad", "attitude/psi-rad",
        "velocities/v-north-fps", "velocities/v-east-fps", "velocities/v-down-fps",
        "position/lat-geod-rad", "position/long-gc-rad", "position/h-sl-ft")
#: read every step for the density override (standard pressure and temperature)
ATMOSPHERE = ("atmosphere/P-psf", "atmosphere/T-R")
#: command properties, in CONTROL_NAMES order
WRITE_CONTROLS = ("fcs/elevator-cmd-norm", "fcs/aileron-cmd-norm", "fcs/rudder-cmd-norm",
                  "fcs/throttle-cmd-norm")
WRITE_WIND = ("atmosphere/wind-north-fps", "atmosphere/wind-east-fps",
              "atmosphere/wind-down-fps")
DENSITY = "atmosphere/override/density"


class GenerationError(RuntimeError):
    """An episode could not be generated (trim failure, envelope violation, JSBSim fault)."""


@contextlib.contextmanager
def quiet() -> Iterator[None]:
    """Silence file descriptors 1 and 2 (JSBSim prints harmless notes from C++ on resets)."""
    saved = [os.dup(1), os.dup(2)]
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 1)
        os.dup2(null, 2)
        yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, null):
            os.close(fd)


@lru_cache(maxsize=1)
def _scratch() -> str:
    """Per-process scratch folder for the CSV the c172x's <output> insists on creating."""
    return tempfile.mkdtemp(prefix="ustar_jsbsim_")


def new_fdm(spec: dict[str, Any]) -> Any:
    """A fresh, loaded FGFDMExec with dt set before the model (notes: order matters)."""
    os.environ["JSBSIM_DEBUG"] = "0"  # must be set before the instance exists
    import jsbsim

    with quiet():
        fdm = jsbsim.FGFDMExec(None)
        fdm.set_output_path(_scratch())
        fdm.set_dt(float(spec["dt"]))
        if not fdm.load_model(spec["aircraft"]):
            raise GenerationError(f"aircraft={spec['aircraft']!r}: JSBSim cannot load it from "
                                  f"{jsbsim.get_default_root_dir()}")
        fdm.disable_output()
    return fdm


@lru_cache(maxsize=4)
def _gas_constant(aircraft: str, dt: float) -> float:
    fdm = new_fdm({"aircraft": aircraft, "dt": dt})
    with quiet():
        fdm.run_ic()
    return float(fdm["atmosphere/P-psf"]
                 / (fdm["atmosphere/rho-slugs_ft3"] * fdm["atmosphere/T-R"]))


def gas_constant(spec: dict[str, Any]) -> float:
    """JSBSim's gas constant from its own standard atmosphere, rho = P / (R T).

    Measured once per process on a fresh model at its default initial condition (the same
    expression and state every episode used to evaluate, so the same bits).
    """
    return _gas_constant(str(spec["aircraft"]), float(spec["dt"]))


@lru_cache(maxsize=4)
def _reference(aircraft: str, dt: float) -> massprops.MassReference:
    fdm = new_fdm({"aircraft": aircraft, "dt": dt})
    with quiet():
        return massprops.measure_reference(fdm)


def mass_reference(spec: dict[str, Any]) -> massprops.MassReference:
    """Nominal and empty-airframe mass properties (measured once per process)."""
    return _reference(str(spec["aircraft"]), float(spec["dt"]))


def n_samples(spec: dict[str, Any]) -> int:
    """Samples per episode: t = 0, dt, ..., episode_s."""
    return round(float(spec["episode_s"]) / float(spec["dt"])) + 1


def _trim(fdm: Any, spec: dict[str, Any], params: dict[str, Any], rho_scale: float,
          r_gas: float) -> dict[str, float]:
    """Level-flight trim at the sampled airspeed and heading, with the density override on."""
    import jsbsim

    trim = spec["trim"]
    ic = [("ic/vw-mag-fps", 0.0), ("ic/vt-kts", params["airspeed_kt"]), ("ic/alpha-deg", 0.0),
          ("ic/beta-deg", 0.0), ("ic/gamma-deg", 0.0), ("ic/phi-deg", 0.0),
          ("ic/psi-true-deg", params["heading_deg"]), ("ic/lat-geod-deg", trim["lat_deg"]),
          ("ic/long-gc-deg", trim["lon_deg"]), ("ic/h-sl-ft", trim["altitude_m"] / FT)]
    with quiet():
        for name, value in ic:
            fdm[name] = float(value)
        fdm.run_ic()
        fdm["propulsion/set-running"] = -1
        fdm["propulsion/fuel_freeze"] = 1
        fdm[DENSITY] = rho_scale * fdm["atmosphere/P-psf"] / (r_gas * fdm["atmosphere/T-R"])
        try:
            fdm["simulation/do_simple_trim"] = 1
        except jsbsim.TrimFailureError as err:
            raise GenerationError(
                f"episode {params['episode_id']} ({params['subset']}): trim failed at "
                f"airspeed {params['airspeed_kt']:.3f} kt, heading {params['heading_deg']:.2f} "
                f"deg, altitude {trim['altitude_m']} m ({err}); narrow trim.airspeed_kt") from err
    keys = {"throttle": "fcs/throttle-cmd-norm", "elevator": "fcs/pitch-trim-cmd-norm",
            "aileron": "fcs/aileron-cmd-norm", "rudder": "fcs/rudder-cmd-norm",
            "alpha_rad": "aero/alpha-rad", "theta_rad": "attitude/theta-rad",
            "phi_rad": "attitude/phi-rad", "psi_rad": "attitude/psi-rad",
            "u_mps": "velocities/u-fps", "v_mps": "velocities/v-fps", "w_mps": "velocities/w-fps"}
    out = {k: float(fdm[p]) for k, p in keys.items()}
    for k in ("u_mps", "v_mps", "w_mps"):
        out[k] *= FT
    if fdm["fcs/elevator-cmd-norm"] != 0.0:
        raise GenerationError("trim moved fcs/elevator-cmd-norm; the command split assumes not")
    return out


def _perturb(fdm: Any, spec: dict[str, Any], params: dict[str, Any],
             trim: dict[str, float]) -> np.ndarray:
    """Write the perturbed initial state (Earth-relative velocity = air + mean wind)."""
    d = params["perturbation"]
    att = np.array([trim["phi_rad"] + d["phi_rad"], trim["theta_rad"] + d["theta_rad"],
                    trim["psi_rad"] + d["psi_rad"]])
    air = np.array([trim["u_mps"] + d["u_mps"], trim["v_mps"] + d["v_mps"],
                    trim["w_mps"] + d["w_mps"]])
    uvw = air + dcm_ned_to_body(*att) @ np.asarray(params["wind_mean_mps"])
    pqr = np.array([d["p_radps"], d["q_radps"], d["r_radps"]])
    alt_ft = (spec["trim"]["altitude_m"] - d["pos_d_m"]) / FT
    order = [("ic/phi-rad", att[0]), ("ic/theta-rad", att[1]), ("ic/psi-true-rad", att[2]),
             ("ic/u-fps", uvw[0] / FT), ("ic/v-fps", uvw[1] / FT), ("ic/w-fps", uvw[2] / FT),
             ("ic/p-rad_sec", pqr[0]), ("ic/q-rad_sec", pqr[1]), ("ic/r-rad_sec", pqr[2]),
             ("ic/h-sl-ft", alt_ft)]
    with quiet():
        for name, value in order:
            fdm[name] = float(value)
        fdm.run_ic()
    want = np.concatenate([uvw / FT, pqr, att[:2], [alt_ft]])
    got = np.array([fdm[p] for p in READ[:8]] + [fdm["position/h-sl-ft"]])
    dpsi = np.angle(np.exp(1j * (fdm["attitude/psi-rad"] - att[2])))
    if not (np.allclose(got, want, rtol=0, atol=1e-6) and abs(dpsi) < 1e-6):
        raise GenerationError(f"episode {params['episode_id']}: JSBSim did not take the "
                              f"perturbed initial state (wanted {want}, got {got})")
    return uvw


def command_sequences(spec: dict[str, Any], params: dict[str, Any], trim: dict[str, float],
                      t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Commands the model sees, what reaches JSBSim, and the trim command (T,4), (T,4), (4,).

    Elevator is the total pitch command (fcs/pitch-trim-cmd-norm + fcs/elevator-cmd-norm),
    the others the fcs/*-cmd-norm values the trim wrote plus excitation.
    """
    base = np.array([trim[c] for c in CONTROL_NAMES])
    cmd = base + maneuvers.sinusoid(spec, params["excitation"], t) \
        + maneuvers.profile_offsets(spec, params["profile"], t)
    cmd[:, :3] = np.clip(cmd[:, :3], -1.0, 1.0)
    cmd[:, 3] = np.clip(cmd[:, 3], 0.0, 1.0)
    applied = actuators.delay_line(cmd, int(params["delay_steps"]), base)
    return cmd, applied, base


def surface_chains(spec: dict[str, Any]) -> dict[str, list[actuators.SurfaceChain]]:
    """The c172x surface chains per control channel (elevator, aileron, rudder)."""
    act, dt = spec["actuators"], float(spec["dt"])
    return {"elevator": [actuators.SurfaceChain.from_spec(act["elevator"], dt)],
            "aileron": [actuators.SurfaceChain.from_spec(act["aileron"], dt, 1.0),    # left
                        actuators.SurfaceChain.from_spec(act["aileron"], dt, -1.0)],  # right
            "rudder": [actuators.SurfaceChain.from_spec(act["rudder"], dt)]}


def _backlash(spec: dict[str, Any], applied: np.ndarray, base: np.ndarray) -> np.ndarray:
    """Backlash compensation of the surface channels (columns 0-2; module actuators).

    The chains start in the trimmed steady state of the trim command `base` (during the
    trim JSBSim's actuators pass their input through; tests check the chain model).
    """
    act = spec["actuators"]
    if not act["compensate_backlash"]:
        return applied
    out = applied.copy()
    tol = float(act["settle_tol_rad"])
    for i, chains in enumerate(surface_chains(spec).values()):
        if any(c.hysteresis_width_rad for c in chains):
            out[:, i] = actuators.compensate(applied[:, i], chains, float(base[i]), tol)
    return out


def _fly(fdm: Any, episode_id: int, t: np.ndarray, controls: np.ndarray, wind_fps: np.ndarray,
         rho_scale: float, r_gas: float,
         extra_reads: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
    """The per-step loop: read READ, write the next row's controls and wind and the density, step.

    JSBSim's `run()` integrates first, with the accelerations the previous pass computed,
    and then computes new ones from the properties written before it. So the inputs that
    fly the step k -> k+1 must be written before the run that yields sample k: row k+1's
    are written after sample k is read, and row 0's before one unrecorded warm-up run
    after the initialisation (whose own pass, `run_ic`, computes its accelerations in
    still air with the trim commands: the warm-up integrates those, and sample 0 is the
    state after it). Row k's controls and wind then fly the step k -> k+1, as the
    dataset's rows say (docs/data.md); JSBSim's actuators see the same command sequence
    as before (trim, then row 0, 1, ...), as the backlash compensation assumes.

    Only JSBSim calls on cached property nodes and Python floats run per step (everything
    else is precomputed or computed on the whole arrays afterwards).

    Returns:
        (T, len(READ)) raw reads and (T, len(extra_reads)) extra reads, sample k before
        the step that row k of `controls` and `wind_fps` flies.
    """
    node = fdm.get_property_manager().get_node
    gu, gv, gw, gp, gq, gr, gphi, gtheta, gpsi, gvn, gve, gvd, glat, glon, gh = (
        node(p).get_double_value for p in READ)
    get_p, get_t = (node(p).get_double_value for p in ATMOSPHERE)
    s_el, s_ail, s_rud, s_thr, s_wn, s_we, s_wd = (
        node(p).set_double_value for p in (*WRITE_CONTROLS, *WRITE_WIND))
    set_rho = node(DENSITY, True).set_double_value
    extra_get = [node(p).get_double_value for p in extra_reads]
    c_el, c_ail, c_rud, c_thr = controls.T.tolist()
    w_n, w_e, w_d = wind_fps.T.tolist()
    rows: list[tuple[float, ...]] = []
    extra: list[list[float]] = []
    add, add_extra, run = rows.append, extra.append, fdm.run
    last = len(t) - 1
    for k in range(-1, last + 1):  # k = -1: the warm-up run, which writes row 0
        if k >= 0:
            add((gu(), gv(), gw(), gp(), gq(), gr(), gphi(), gtheta(), gpsi(), gvn(), gve(),
                 gvd(), glat(), glon(), gh()))
            if extra_get:
                add_extra([g() for g in extra_get])
        if k == last:
            break
        s_el(c_el[k + 1])  # row k+1 flies the step k+1 -> k+2 (docstring)
        s_ail(c_ail[k + 1])
        s_rud(c_rud[k + 1])
        s_thr(c_thr[k + 1])
        s_wn(w_n[k + 1])
        s_we(w_e[k + 1])
        s_wd(w_d[k + 1])
        # the override does not follow altitude: scale x the standard density, every step
        set_rho(rho_scale * get_p() / (r_gas * get_t()))
        if not run():
            raise GenerationError(f"episode {episode_id}: JSBSim stopped at "
                                  f"t={t[max(k, 0)]:.2f} s")
    return np.array(rows), np.array(extra).reshape(len(t), len(extra_reads))


def simulate_episode(spec: dict[str, Any], episode_id: int,
                     overrides: dict[str, Any] | None = None,
                     extra_reads: tuple[str, ...] = ()) -> tuple[dict[str, np.ndarray],
                                                                 dict[str, Any]]:
    """Generate one episode.

    Args:
        spec: the resolved dataset definition (plain dict).
        episode_id: global episode id (selects subset and random stream).
        overrides: replace sampled parameters (tests: e.g. {"delay_steps": 5}).
        extra_reads: further JSBSim properties to record each sample, returned raw as
            ``jsbsim:<name>`` (diagnostics; never written to a dataset).

    Returns:
        columns: every column of ustar.data.episodes.COLUMNS, (T,) each, SI units.
        params: the sampled parameters and the trim values.

    Raises:
        GenerationError: trim failure or flight-envelope violation, naming the episode.
    """
    rngs = sampling.streams(spec, episode_id)
    params = sampling.sample_params(spec, episode_id, rngs)
    params.update(overrides or {})
    dt, T = float(spec["dt"]), n_samples(spec)
    t = np.arange(T) * dt
    ref = mass_reference(spec)

    fdm = new_fdm(spec)
    massprops.apply_scale(fdm, ref, float(params["mass_inertia_scale"]))
    r_gas = gas_constant(spec)
    rho_scale = float(params["aero_scale"]) * float(params["density_scale"])
    trim = _trim(fdm, spec, params, rho_scale, r_gas)
    params["trim"] = trim
    _perturb(fdm, spec, params, trim)

    cmd, delayed, base = command_sequences(spec, params, trim, t)
    applied = _backlash(spec, delayed, base)
    written = applied.copy()
    written[:, 0] -= base[0]  # fcs/elevator-cmd-norm is added to the pitch trim
    wind = ou_wind(np.asarray(params["wind_mean_mps"]), np.asarray(params["wind_sd_mps"]),
                   float(params["wind_tau_s"]), dt, T, rngs["wind"])

    raw, extra = _fly(fdm, episode_id, t, written, wind / FT, rho_scale, r_gas, extra_reads)

    cols: dict[str, np.ndarray] = {"t": t}
    states = np.empty((T, len(STATE_NAMES)))  # raw columns are in READ order
    states[:, VELOCITY] = raw[:, 0:3] * FT
    states[:, VELOCITY.stop:PSI_INDEX] = raw[:, 3:8]  # p q r phi theta
    states[:, PSI_INDEX] = np.unwrap(raw[:, 8])
    v_ned = raw[:, 9:12] * FT
    # kinematic position: trapezoidal integration of the NED velocity
    states[:, POSITION_SLICE] = np.concatenate(
        [np.zeros((1, 3)), np.cumsum(0.5 * dt * (v_ned[1:] + v_ned[:-1]), axis=0)])
    jsb = geodetic_to_ned(raw[:, 12], raw[:, 13], raw[:, 14] * FT)
    cols.update({n: states[:, i] for i, n in enumerate(STATE_NAMES)})
    cols.update({f"jsb_pos_{a}": jsb[:, i] for i, a in enumerate("ned")})
    cols.update({n: cmd[:, i] for i, n in enumerate(CONTROL_NAMES)})
    cols.update({f"{n}_applied": applied[:, i] for i, n in enumerate(CONTROL_NAMES)})
    cols.update({f"wind_{a}": wind[:, i] for i, a in enumerate("ned")})
    obs, avail = noise.observe(states, spec, float(params["noise_multiplier"]), rngs["noise"])
    cols.update({f"obs_{n}": obs[:, i] for i, n in enumerate(STATE_NAMES)})
    cols["obs_available"] = avail
    for i, name in enumerate(extra_reads):
        cols[f"jsbsim:{name}"] = extra[:, i]
    envelope.check(spec, params, states, wind)
    return cols, params
