"""The compact c172x physics prior f_phys: 6-DoF rigid-body equations (SPEC §3).

Flat, non-rotating Earth; constant mass; body axes at the centre of gravity. Forces: the
linear aerodynamic model of `ustar.physics.aero` (computed from the velocity relative to the
air), a steady-state propeller thrust along the body x axis, and gravity. Moments: the
aerodynamic moments transferred from the AERORP to the CG, the thrust moment from the
propeller's offset from the CG, and the propeller's torque reaction in roll. The CG of the
nominal c172x loading is off the centre line (an 80 lb point mass sits 12 ft out on the
right wing), which is why both offsets have a y component.

Position never enters the dynamics (unless the density is asked to follow ``pos_d``), and
heading enters only through the wind.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from ustar.physics.aero import AERO_COEFFICIENTS, SurfaceMap, aero_forces_moments
from ustar.physics.atmosphere import isa_density
from ustar.physics.kinematics import (
    _check_last_dim,
    _gather_plan,
    attitude_matrices,
    body_to_ned,
)
from ustar.types import (
    ATTITUDE,
    CONTROL_DIM,
    DOWN_INDEX,
    DYNAMIC,
    POSITION_SLICE,
    RATES,
    STATE_DIM,
    VELOCITY,
    WIND_DIM,
)

#: Steady-state propeller model constants (see `C172Prior.thrust`).
THRUST_COEFFICIENTS: tuple[str, ...] = (
    "thrust_0_N",
    "thrust_throttle_N",
    "thrust_throttle2_N",
    "thrust_airspeed_Ns_per_m",
    "prop_roll_moment_0_Nm",
    "prop_roll_moment_per_thrust_m",
)
#: Every coefficient that ``trainable=True`` turns into a parameter, in storage order.
COEFFICIENT_NAMES: tuple[str, ...] = AERO_COEFFICIENTS + THRUST_COEFFICIENTS


class C172Prior(nn.Module):
    """f_phys: time derivative of all 12 states (SI units, STATE_NAMES order).

    Every constant is a constructor argument; ``conf/model/physics/c172x_linear.yaml`` holds
    the nominal c172x values and says where each was read. The aerodynamic and propeller
    coefficients (`COEFFICIENT_NAMES`) are one vector, a buffer or, with ``trainable=True``,
    an ``nn.Parameter``; mass, inertia and geometry are always buffers.

    Args:
        mass_kg: aircraft mass.
        inertia_kgm2: 3x3 inertia tensor about the CG in body axes, as used in
            ``J @ omega`` (symmetric, positive definite).
        wing_area_m2: reference area S.
        wing_span_m: reference span b.
        chord_m: mean aerodynamic chord cbar.
        aero_rp_offset_m: AERORP minus CG, body axes (x fwd, y right, z down).
        thrust_offset_m: propeller hub minus CG, body axes.
        gravity_mps2: gravitational acceleration in the equations of motion.
        surface_gain_rad_per_deg: see `SurfaceMap`.
        elevator_range_deg: see `SurfaceMap`.
        elevator_bias_rad: see `SurfaceMap`.
        elevator_limit_rad: see `SurfaceMap`.
        aileron_range_deg: see `SurfaceMap`.
        aileron_limits_rad: see `SurfaceMap`.
        rudder_range_deg: see `SurfaceMap`.
        density_altitude_m: altitude at which the ISA density is taken.
        density_follows_pos_d: if true, the density altitude is ``density_altitude_m -
            pos_d`` (pos_d is relative to the episode start); if false it is constant.
        isa_sea_level_density_kgm3: ISA rho0.
        isa_sea_level_temperature_K: ISA T0.
        isa_lapse_rate_K_per_m: ISA troposphere lapse rate.
        isa_gas_constant_J_per_kgK: specific gas constant of dry air.
        isa_gravity_mps2: the ISA's standard gravity g0.
        thrust_reference_density_kgm3: density at which the thrust constants hold; thrust
            and propeller torque scale with ``density / reference``.
        min_airspeed_mps: numerical floor on the airspeed in the aerodynamic terms.
        trainable: make the coefficients an ``nn.Parameter``.
        fidelity: a deliberately degraded prior (`fidelity_scales`): ``aero_derivative_scale``
            multiplies every aerodynamic coefficient except the zero-angle terms
            (`TRIM_TERMS`), ``thrust_scale`` the thrust fit (the propeller's roll torque
            follows the thrust), ``inertia_scale`` the inertia tensor; None or all 1 is the
            file's prior (conf/fidelity/).
        **coefficients: every name in `COEFFICIENT_NAMES` as a float.

    Raises:
        ValueError: a coefficient is missing or unknown, or mass/inertia are not physical.
    """

    mass_kg: Tensor
    inertia: Tensor
    inertia_inv: Tensor
    aero_rp_offset: Tensor
    thrust_offset: Tensor
    coefficients: Tensor

    def __init__(
        self,
        *,
        mass_kg: float,
        inertia_kgm2: Sequence[Sequence[float]],
        wing_area_m2: float,
        wing_span_m: float,
        chord_m: float,
        aero_rp_offset_m: Sequence[float],
        thrust_offset_m: Sequence[float],
        gravity_mps2: float,
        surface_gain_rad_per_deg: float,
        elevator_range_deg: Sequence[float],
        elevator_bias_rad: float,
        elevator_limit_rad: float,
        aileron_range_deg: Sequence[float],
        aileron_limits_rad: Sequence[float],
        rudder_range_deg: Sequence[float],
        density_altitude_m: float,
        density_follows_pos_d: bool,
        isa_sea_level_density_kgm3: float,
        isa_sea_level_temperature_K: float,
        isa_lapse_rate_K_per_m: float,
        isa_gas_constant_J_per_kgK: float,
        isa_gravity_mps2: float,
        thrust_reference_density_kgm3: float,
        min_airspeed_mps: float,
        trainable: bool = False,
        fidelity: Mapping[str, Any] | None = None,
        **coefficients: float,
    ) -> None:
        super().__init__()
        scales = fidelity_scales(fidelity)
        missing = [n for n in COEFFICIENT_NAMES if n not in coefficients]
        unknown = sorted(set(coefficients) - set(COEFFICIENT_NAMES))
        if missing or unknown:
            raise ValueError(
                f"physics coefficients: missing {missing}, unknown {unknown}; the prior "
                f"needs exactly {list(COEFFICIENT_NAMES)} (see "
                "conf/model/physics/c172x_linear.yaml)."
            )
        if not mass_kg > 0.0:
            raise ValueError(f"physics.mass_kg: must be positive, got {mass_kg}.")
        inertia = torch.tensor(inertia_kgm2, dtype=torch.float64) * scales["inertia_scale"]
        if inertia.shape != (3, 3) or not torch.allclose(inertia, inertia.T):
            raise ValueError(
                f"physics.inertia_kgm2: expected a symmetric 3x3 matrix, got {inertia_kgm2}."
            )
        if not bool((torch.linalg.eigvalsh(inertia) > 0).all()):
            raise ValueError(
                f"physics.inertia_kgm2: not positive definite: {inertia_kgm2}; "
                "off-diagonal entries are the tensor's entries (J[0][2] multiplies r in J @ w)."
            )
        for name, vec in (("aero_rp_offset_m", aero_rp_offset_m),
                          ("thrust_offset_m", thrust_offset_m)):
            if len(vec) != 3:
                raise ValueError(f"physics.{name}: expected [x, y, z] metres, got {vec}.")

        self.surfaces = SurfaceMap(
            gain_rad_per_deg=float(surface_gain_rad_per_deg),
            elevator_range_deg=_pair(elevator_range_deg, "elevator_range_deg"),
            elevator_bias_rad=float(elevator_bias_rad),
            elevator_limit_rad=float(elevator_limit_rad),
            aileron_range_deg=_pair(aileron_range_deg, "aileron_range_deg"),
            aileron_limits_rad=_pair(aileron_limits_rad, "aileron_limits_rad"),
            rudder_range_deg=_pair(rudder_range_deg, "rudder_range_deg"),
        )
        self.geometry = {
            "wing_area_m2": float(wing_area_m2),
            "wing_span_m": float(wing_span_m),
            "chord_m": float(chord_m),
            "min_airspeed_mps": float(min_airspeed_mps),
        }
        self.gravity_mps2 = float(gravity_mps2)
        self.density_altitude_m = float(density_altitude_m)
        self.density_follows_pos_d = bool(density_follows_pos_d)
        self.isa = {
            "sea_level_density_kgm3": float(isa_sea_level_density_kgm3),
            "sea_level_temperature_K": float(isa_sea_level_temperature_K),
            "lapse_rate_K_per_m": float(isa_lapse_rate_K_per_m),
            "gas_constant_J_per_kgK": float(isa_gas_constant_J_per_kgK),
            "gravity_mps2": float(isa_gravity_mps2),
        }
        self.thrust_reference_density_kgm3 = float(thrust_reference_density_kgm3)
        dtype = torch.get_default_dtype()
        self.register_buffer("mass_kg", torch.tensor(float(mass_kg), dtype=dtype))
        self.register_buffer("inertia", inertia.to(dtype))
        self.register_buffer("inertia_inv", torch.linalg.inv(inertia).to(dtype))
        self.register_buffer("aero_rp_offset", torch.tensor(list(aero_rp_offset_m), dtype=dtype))
        self.register_buffer("thrust_offset", torch.tensor(list(thrust_offset_m), dtype=dtype))
        #: ISA density at `density_altitude_m` [kg/m^3] (a float, exact in any dtype).
        self.nominal_density = float(isa_density(self.density_altitude_m, **self.isa))
        #: the fidelity level's name and scales (``exact``: all 1, the file's values)
        self.fidelity = {"name": str((fidelity or {}).get("name", "exact")), **scales}
        values = torch.tensor([float(coefficients[n]) * _coefficient_scale(n, scales)
                               for n in COEFFICIENT_NAMES], dtype=dtype)
        self.trainable = bool(trainable)
        if self.trainable:
            self.coefficients = nn.Parameter(values)
        else:
            self.register_buffer("coefficients", values)
        self._static_cache: tuple | None = None  # see `_fast_matrices`
        # torch.compile the derivative under autograd (training; train.py's `compile`)
        self.compiled = False
        self._coefficient_cache: tuple | None = None

    # ------------------------------------------------------------------ pieces
    def coefficient_dict(self) -> dict[str, Tensor]:
        """Every coefficient by name (views into the one vector, so gradients flow)."""
        return dict(zip(COEFFICIENT_NAMES, self.coefficients.unbind(0)))

    def density(self, state: Tensor) -> Tensor:
        """Air density [kg/m^3] for each state; shape (...,)."""
        if self.density_follows_pos_d:
            altitude = self.density_altitude_m - state[..., DOWN_INDEX]
            return isa_density(altitude, **self.isa).to(state)
        return state.new_full(state.shape[:-1], self.nominal_density)

    def thrust(self, throttle: Tensor, airspeed: Tensor, density: Tensor) -> Tensor:
        """Steady propeller thrust ``(rho/rho_ref)(T0 + T1 t + T2 t^2 + Tv V)`` [N].

        A fit to JSBSim's IO-320 + 75-inch propeller at steady state (the engine and
        propeller rpm dynamics are not modelled).

        Shapes:
            throttle, airspeed, density: (...,)  ->  (...,)
        """
        c = self.coefficient_dict()
        t = throttle.clamp(0.0, 1.0)
        static = (
            c["thrust_0_N"]
            + c["thrust_throttle_N"] * t
            + c["thrust_throttle2_N"] * t * t
            + c["thrust_airspeed_Ns_per_m"] * airspeed
        )
        return static * density / self.thrust_reference_density_kgm3

    def forces_moments(self, state: Tensor, control: Tensor, wind: Tensor) -> dict[str, Tensor]:
        """Body-axis forces [N] and moments about the CG [N m] by source.

        Returns:
            ``aero_force``, ``aero_moment``, ``thrust_force``, ``thrust_moment`` (each
            (..., 3)), ``air_velocity`` (..., 3), ``density`` (...,).
        """
        euler = state[..., ATTITUDE]
        rot = body_to_ned(euler[..., 0], euler[..., 1], euler[..., 2])  # (..., 3, 3)
        wind_body = (rot.transpose(-1, -2) @ wind.unsqueeze(-1)).squeeze(-1)
        air_velocity = state[..., VELOCITY] - wind_body  # relative airflow
        density = self.density(state)
        c = self.coefficient_dict()
        surfaces = self.surfaces(control)
        force_a, moment_rp = aero_forces_moments(
            c, air_velocity, state[..., RATES], surfaces, density,
            **self.geometry,
        )
        offset_a = self.aero_rp_offset.expand_as(force_a)
        moment_a = moment_rp + torch.linalg.cross(offset_a, force_a, dim=-1)
        airspeed = torch.linalg.vector_norm(air_velocity, dim=-1)
        thrust = self.thrust(control[..., 3], airspeed, density)
        zeros = torch.zeros_like(thrust)
        force_t = torch.stack((thrust, zeros, zeros), dim=-1)
        torque = (c["prop_roll_moment_0_Nm"] * density / self.thrust_reference_density_kgm3
                  + c["prop_roll_moment_per_thrust_m"] * thrust)
        moment_t = torch.linalg.cross(self.thrust_offset.expand_as(force_t), force_t, dim=-1)
        moment_t = moment_t + torch.stack((torque, zeros, zeros), dim=-1)
        return {
            "aero_force": force_a,
            "aero_moment": moment_a,
            "thrust_force": force_t,
            "thrust_moment": moment_t,
            "air_velocity": air_velocity,
            "density": density,
        }

    # ------------------------------------------------------------------ fast path
    # `forward` runs four times per RK4 step of every rollout and training batch, at batch
    # sizes (1-256) where each torch op costs microseconds of dispatch whatever its size.
    # So it computes the equations of `forces_moments` + Euler's equations with few fused
    # ops: the attitude matrices from one gather (`attitude_matrices`); the command-to-
    # surface map as one matrix product of (cmd, |cmd|); the linear aerodynamics as one
    # matrix product over (alpha, beta, surface paths, p_hat, q_hat, r_hat, and their
    # magnitudes); and the CG moments, the propeller and both equations of motion as a last
    # one. Those matrices derive from the buffers and coefficients (`_fast_matrices`).
    def _fast_matrices(self, dtype: torch.dtype, device: torch.device) -> dict[str, Tensor]:
        """The fast path's matrices in `dtype` on `device`.

        Cached until a buffer or the coefficients change (in place, by ``load_state_dict``
        or an optimiser, or by ``.to()``); with trainable coefficients under autograd the
        coefficient part is rebuilt on every call, so gradients reach the coefficients.
        """
        b = self._buffers
        sources = (b["mass_kg"], b["inertia"], b["inertia_inv"], b["aero_rp_offset"],
                   b["thrust_offset"])
        key = (dtype, device, torch.is_inference_mode_enabled(),
               tuple(map(id, sources)), tuple(t._version for t in sources))
        cached = self._static_cache
        if cached is None or cached[0] != key:
            cached = (key, sources, self._static_matrices(sources, dtype, device))
            self._static_cache = cached
        static = cached[2]
        coeff = self.coefficients
        track = coeff.requires_grad and torch.is_grad_enabled()
        ckey = (key, id(coeff), coeff._version)
        cached = self._coefficient_cache
        if not track and cached is not None and cached[0] == ckey:
            return cached[2]
        matrices = self._coefficient_matrices(static, coeff.to(device, dtype))
        if not track:
            self._coefficient_cache = (ckey, coeff, matrices)
        return matrices

    def _static_matrices(self, sources: tuple[Tensor, ...], dtype: torch.dtype,
                         device: torch.device) -> dict[str, Tensor]:
        """Parts of the fast path's matrices that do not depend on the coefficients."""
        mass, inertia, inertia_inv, r_a, r_t = (t.detach().to(device, dtype) for t in sources)
        kw = {"dtype": dtype, "device": device}
        sm, geo = self.surfaces, self.geometry

        # Surface paths (elevator, left aileron, right aileron, rudder) from (cmd, |cmd|):
        # the zero-centred scale "max * c if c >= 0 else -min * c" is a c + b |c|.
        def slopes(rng: tuple[float, float]) -> tuple[float, float]:
            lo, hi = rng
            g = sm.gain_rad_per_deg
            return 0.5 * (hi - lo) * g, 0.5 * (hi + lo) * g

        surface = torch.zeros(4, 8, **kw)
        for row, (rng, col, sign) in enumerate(((sm.elevator_range_deg, 0, 1.0),
                                                (sm.aileron_range_deg, 1, 1.0),
                                                (sm.aileron_range_deg, 1, -1.0),
                                                (sm.rudder_range_deg, 2, 1.0))):
            a, c = slopes(rng)
            surface[row, col], surface[row, 4 + col] = sign * a, c
        (al_lo, al_hi), lim, inf = sm.aileron_limits_rad, sm.elevator_limit_rad, float("inf")

        # The last product, see `_EOM_COLUMNS`: rows (u v w p q r)_dot, euler_dot, pos_dot.
        col = _EOM_COLUMNS
        eom = torch.zeros(12, col["speeds"], **kw)  # + thrust columns: `_coefficient_matrices`
        eye = torch.eye(3, **kw)
        skew_a = torch.zeros(3, 3, **kw)  # r_a x F = skew_a @ F (aero moment to the CG)
        skew_a[0, 1], skew_a[0, 2], skew_a[1, 2] = -r_a[2], r_a[1], -r_a[0]
        skew_a = skew_a - skew_a.T
        per_force = torch.cat((eye / mass, inertia_inv @ skew_a))  # (6, 3): F_aero -> accel
        for n, (i, _j, _, _, sign) in enumerate(_TW2B_TERMS):  # F_aero_i += sign T_ij L_j
            eom[0:6, col["tw2b_loads"] + n] = sign * per_force[:, i]
        eom[RATES, col["loads"] + 3 : col["loads"] + 6] = inertia_inv
        eom[VELOCITY, col["w_x_v"] : col["w_x_v"] + 3] = -eye
        eom[RATES, col["w_x_jw"] : col["w_x_jw"] + 3] = -inertia_inv
        # R^T (0, 0, g) is g times R's last row (entries 6-8 of the flattened matrices)
        eom[VELOCITY, col["attitude"] + 6 : col["attitude"] + 9] = self.gravity_mps2 * eye
        eom[ATTITUDE, col["kin"] + 3 : col["kin"] + 6] = eye  # E omega
        eom[POSITION_SLICE, col["kin"] : col["kin"] + 3] = eye  # R uvw
        # per newton of thrust along body x: force / m and moment (r_t x e_x) through J^-1
        thrust_dir = torch.zeros(12, **kw)
        thrust_dir[0] = 1.0 / mass
        zero = torch.zeros((), **kw)
        thrust_dir[3:6] = inertia_inv @ torch.stack((zero, r_t[2], -r_t[1]))
        roll_dir = torch.zeros(12, **kw)  # per N m of propeller torque about body x
        roll_dir[3:6] = inertia_inv[:, 0]
        span, chord = geo["wing_span_m"], geo["chord_m"]
        qbar_area = 0.5 * geo["wing_area_m2"]
        if not self.density_follows_pos_d:
            qbar_area *= self.nominal_density  # constant density: qbar S = this * V^2
        rho_ratio = 1.0 if self.density_follows_pos_d else (
            self.nominal_density / self.thrust_reference_density_kgm3)
        # aerodynamic matrix: rows (-D, Y, -L, l, m, n) / qbar S times (1, 1, 1, b, c, b);
        # the rate columns take p/V, q/V, r/V, so they carry b/2, c/2, b/2
        column_scale = torch.ones(19, **kw)
        column_scale[7:10] = torch.tensor([0.5 * span, 0.5 * chord, 0.5 * span], **kw)
        row_scale = torch.tensor([1.0, 1.0, 1.0, span, chord, span], **kw) * qbar_area
        return {
            "control_lo": torch.tensor([-1.0, -1.0, -1.0, 0.0], **kw),
            "control_hi": torch.ones(4, **kw),
            "surface": surface,
            "surface_bias": torch.tensor([sm.elevator_bias_rad, 0.0, 0.0, 0.0], **kw),
            "surface_lo": torch.tensor([-lim, al_lo, al_lo, -inf], **kw),
            "surface_hi": torch.tensor([lim, al_hi, al_hi, inf], **kw),
            # (V^2, u^2 + w^2 + 1e-12, V^2 + 1e-12): 1e-12 keeps beta smooth at u = w = 0
            "speed": torch.tensor([[1.0, 1.0, 1.0], [1.0, 0.0, 1.0], [1.0, 1.0, 1.0]], **kw),
            "speed_bias": torch.tensor([0.0, 1e-12, 1e-12], **kw),
            "angle_index": torch.tensor(_ANGLE_INDEX, device=device),
            "tw2b_index": torch.tensor(_TW2B_INDEX, device=device),
            "aero_index": torch.tensor(_AERO_INDEX, device=device),
            "aero_scale": torch.tensor(_AERO_SCALE, **kw) * column_scale * row_scale[:, None],
            "thrust_index": torch.tensor(_THRUST_INDEX, device=device),
            "inertia": inertia,
            "eom": eom,
            "thrust_dir": thrust_dir,
            "roll_dir": roll_dir,
            "rho_ratio": torch.tensor(rho_ratio, **kw),
        }

    def _coefficient_matrices(self, k: dict[str, Tensor], coeff: Tensor) -> dict[str, Tensor]:
        """The aerodynamic matrix and the last product's matrix from the coefficients."""
        padded = F.pad(coeff, (0, 1))  # index len(COEFFICIENT_NAMES) reads 0
        aero = padded[k["aero_index"]] * k["aero_scale"]  # (6, 1 + 18): bias, weights
        t0, t1, t2, tv, torque0, torque_per_n = coeff[k["thrust_index"]].unbind()
        thrust_dir = k["thrust_dir"] + torque_per_n * k["roll_dir"]  # torque reaction k T
        # thrust (rho/rho_ref)(T0 + T1 t + T2 t^2 + Tv V) on (V, V_uw, V_eps, t, t^2, 1), and
        # the propeller torque's constant (rho/rho_ref) L0
        zero = torch.zeros_like(tv)
        weights = torch.stack((tv, zero, zero, t1, t2, t0)) * k["rho_ratio"]
        thrust = thrust_dir.unsqueeze(1) * weights  # (12, 6)
        thrust = thrust + (torque0 * k["rho_ratio"]) * F.pad(k["roll_dir"].unsqueeze(1), (5, 0))
        eom = torch.cat((k["eom"], thrust), dim=1)
        return {**k, "aero_weight": aero[:, 1:], "aero_bias": aero[:, 0],
                "eom": eom[:, :-1], "eom_bias": eom[:, -1], "eom_full": eom}

    # ------------------------------------------------------------------ f_phys
    def forward(self, state: Tensor, control: Tensor, wind: Tensor) -> Tensor:
        """Time derivative of the 12 states.

        Args:
            state: (u v w p q r phi theta psi pos_n pos_e pos_d), SI units.
            control: (elevator, aileron, rudder) normalised commands in [-1, 1] with the
                trim included, throttle in [0, 1].
            wind: NED wind (the direction the air moves to) [m/s].

        Returns:
            d state / dt: (u_dot v_dot w_dot p_dot q_dot r_dot phi_dot theta_dot psi_dot
            vn ve vd).

        Shapes:
            state: (..., 12), control: (..., 4), wind: (..., 3)  ->  (..., 12) (batch
            shapes broadcast).
        """
        _check_last_dim(state, STATE_DIM, "state")
        _check_last_dim(control, CONTROL_DIM, "control")
        _check_last_dim(wind, WIND_DIM, "wind")
        batch = state.shape[:-1]
        if not batch == control.shape[:-1] == wind.shape[:-1]:
            batch = torch.broadcast_shapes(batch, control.shape[:-1], wind.shape[:-1])
            state = state.expand(*batch, STATE_DIM)
            control = control.expand(*batch, CONTROL_DIM)
            wind = wind.expand(*batch, WIND_DIM)
        dtype = state.dtype
        if not control.dtype == wind.dtype == self.mass_kg.dtype == dtype:
            dtype = torch.promote_types(torch.promote_types(dtype, control.dtype),
                                        torch.promote_types(wind.dtype, self.mass_kg.dtype))
            state, control, wind = state.to(dtype), control.to(dtype), wind.to(dtype)
        k = self._fast_matrices(dtype, state.device)
        plan = _gather_plan(("R", "E"), state)
        if self.compiled and torch.is_grad_enabled():
            return _compiled_derivative()(self, state, control, wind, k, plan)
        return self._derivative(state, control, wind, k, plan)

    def _derivative(self, state: Tensor, control: Tensor, wind: Tensor,
                    k: dict[str, Tensor], plan: tuple[Tensor, Tensor]) -> Tensor:
        """`forward` on broadcast inputs of one dtype, its matrices `k` and attitude `plan`.

        Pure tensor code (the caches are read by `forward`), so ``torch.compile`` traces it
        whole (``compiled``).
        """
        batch = state.shape[:-1]
        # Attitude: (R uvw, E omega) in one product, then R^T wind. (Every tensor here stays
        # under 32768 elements at batch 256: a larger one starts the thread pool, which costs
        # more than it saves at this size.)
        uvw, omega = state[..., VELOCITY], state[..., RATES]
        mats = attitude_matrices(state[..., ATTITUDE], ("R", "E"), plan)  # (..., 2, 3, 3)
        kin = (mats @ state[..., DYNAMIC].view(*batch, 2, 3, 1)).view(*batch, 6)
        air = uvw - (wind.unsqueeze(-2) @ mats[..., 0, :, :]).view(*batch, 3)  # v - R^T wind

        # Surface paths: clip the commands, zero-centred scales, bias, actuator clips.
        cmd = torch.clamp(control, k["control_lo"], k["control_hi"])
        paths = torch.clamp(F.linear(torch.cat((cmd, cmd.abs()), dim=-1), k["surface"],
                                     k["surface_bias"]), k["surface_lo"], k["surface_hi"])

        # Airspeed, alpha = atan2(w, u), beta = atan2(v, V_uw) with V_uw = sqrt(u^2 + w^2),
        # and the cosines and sines of both as ratios of (u, v, w, V_uw, V) rather than as
        # cos/sin calls (which, like sqrt, start the thread pool at batch ~100 and up).
        speeds = F.linear(air * air, k["speed"], k["speed_bias"]).sqrt()  # V, V_uw, V_eps
        ratios = torch.cat((air, speeds), dim=-1).index_select(-1, k["angle_index"])
        angles = torch.atan2(ratios[..., 0:2], ratios[..., 2:4])  # (alpha, beta)
        trig = F.pad(ratios[..., 4:8] / ratios[..., 8:12], (0, 1), value=1.0)  # ca sa cb sb 1

        # Linear aerodynamics: loads (-D, Y, -L, l, m, n) in N and N m, wind/body axes.
        floor = speeds[..., 0:1].clamp_min(self.geometry["min_airspeed_mps"])
        head = torch.cat((angles, paths, omega / floor), dim=-1)
        coeffs = F.linear(torch.cat((head, head.abs()), dim=-1), k["aero_weight"],
                          k["aero_bias"])
        if self.density_follows_pos_d:
            rho = self.density(state).unsqueeze(-1)
            loads = coeffs * (floor * floor * rho)
        else:
            loads = coeffs * (floor * floor)
        # Tw2b(alpha, beta) @ (-D, Y, -L) enters the last product as the terms T_ij L_j.
        factors = torch.cat((trig, loads), dim=-1).index_select(-1, k["tw2b_index"])
        n = len(_TW2B_TERMS)
        tw2b_loads = factors[..., 0:n] * factors[..., n : 2 * n] * factors[..., 2 * n :]

        # m (v_dot + w x v) = F + m g, J w_dot = M - w x J w, the propeller, kinematics.
        throttle = cmd[..., 3:4]
        inputs = [tw2b_loads, loads, torch.linalg.cross(omega, uvw, dim=-1),
                  torch.linalg.cross(omega, F.linear(omega, k["inertia"]), dim=-1),
                  mats.view(*batch, 18), kin]
        if self.density_follows_pos_d:
            ratio = rho / self.thrust_reference_density_kgm3
            tail = torch.cat((speeds, throttle, throttle * throttle, torch.ones_like(throttle)),
                             dim=-1) * ratio
            return F.linear(torch.cat((*inputs, tail), dim=-1), k["eom_full"])
        return F.linear(torch.cat((*inputs, speeds, throttle, throttle * throttle), dim=-1),
                        k["eom"], k["eom_bias"])


@functools.cache
def _compiled_derivative() -> Any:
    """`C172Prior._derivative` compiled by ``torch.compile`` (inductor), built once."""
    return torch.compile(C172Prior._derivative)


def _aero_tables() -> tuple[list[list[int]], list[list[float]]]:
    """Coefficient index and factor of each entry of the (6, 19) aerodynamic matrix.

    Rows: -D, Y, -L, l, m, n (wind-axis forces as JSBSim's Tw2b takes them, body moments);
    columns: bias, then the features alpha, beta, elevator, left aileron, right aileron,
    rudder, p_hat, q_hat, r_hat and the magnitudes of those nine. The effective aileron is
    (left - right) / 2.
    """
    columns = ("1", "alpha", "beta", "de", "dal", "dar", "dr", "p", "q", "r",
               "|alpha|", "|beta|", "|de|")
    rows: tuple[tuple[float, dict[str, str]], ...] = (
        (-1.0, {"1": "CD_0", "alpha": "CD_alpha", "|beta|": "CD_beta_abs",
                "|de|": "CD_de_abs"}),
        (1.0, {"beta": "CY_beta", "p": "CY_p", "r": "CY_r", "da": "CY_da", "dr": "CY_dr"}),
        (-1.0, {"1": "CL_0", "alpha": "CL_alpha", "q": "CL_q", "de": "CL_de"}),
        (1.0, {"beta": "Cl_beta", "p": "Cl_p", "r": "Cl_r", "da": "Cl_da", "dr": "Cl_dr"}),
        (1.0, {"1": "Cm_0", "alpha": "Cm_alpha", "q": "Cm_q", "de": "Cm_de"}),
        (1.0, {"beta": "Cn_beta", "p": "Cn_p", "r": "Cn_r", "da": "Cn_da", "dr": "Cn_dr"}),
    )
    absent = len(COEFFICIENT_NAMES)  # reads the zero appended to the coefficient vector
    n_cols = 1 + 18
    index = [[absent] * n_cols for _ in rows]
    scale = [[0.0] * n_cols for _ in rows]
    for i, (sign, row) in enumerate(rows):
        for name, coefficient in row.items():
            targets = {"da": (("dal", 0.5), ("dar", -0.5))}.get(name, ((name, 1.0),))
            for col, factor in targets:
                j = columns.index(col)
                index[i][j], scale[i][j] = COEFFICIENT_NAMES.index(coefficient), sign * factor
    return index, scale


_AERO_INDEX, _AERO_SCALE = _aero_tables()
_THRUST_INDEX = [COEFFICIENT_NAMES.index(n) for n in THRUST_COEFFICIENTS]
# Of (u, v, w, V, V_uw, V_eps): atan2 numerators (w, v) and denominators (u, V_uw), then
# ratios giving cos alpha = u/V_uw, sin alpha = w/V_uw, cos beta = V_uw/V_eps, sin beta = v/V_eps.
_ANGLE_INDEX = (2, 1, 0, 4, 0, 2, 4, 1, 4, 4, 5, 5)
# Tw2b = [[ca cb, -ca sb, -sa], [sb, cb, 0], [sa cb, -sa sb, ca]] as (row, column, first,
# second factor, sign), factors indexing (ca, sa, cb, sb, 1); the zero entry is left out.
_TW2B_TERMS = ((0, 0, 0, 2, 1.0), (0, 1, 0, 3, -1.0), (0, 2, 1, 4, -1.0),
               (1, 0, 3, 4, 1.0), (1, 1, 2, 4, 1.0),
               (2, 0, 1, 2, 1.0), (2, 1, 1, 3, -1.0), (2, 2, 0, 4, 1.0))
_TW2B_INDEX = ([t[2] for t in _TW2B_TERMS] + [t[3] for t in _TW2B_TERMS]
               + [5 + t[1] for t in _TW2B_TERMS])  # third factor: the load L_j
#: Columns of the last product's input (``forward``): the eight Tw2b_ij L_j, the six loads,
#: w x v, w x Jw, both attitude matrices flattened (R, E), (R uvw, E omega),
#: (V, V_uw, V_eps), throttle, throttle^2 and, with a varying density, 1.
_EOM_COLUMNS = {"tw2b_loads": 0, "loads": 8, "w_x_v": 14, "w_x_jw": 17, "attitude": 20,
                "kin": 38, "speeds": 44, "throttle": 47, "one": 49}


#: Zero-angle aerodynamic terms the fidelity knob leaves alone: a user's prior usually has the
#: trim (lift, drag, pitching moment at zero alpha) right and the derivatives wrong.
TRIM_TERMS: tuple[str, ...] = ("CL_0", "CD_0", "Cm_0")
_FIDELITY_KEYS = ("aero_derivative_scale", "thrust_scale", "inertia_scale")


def fidelity_scales(fidelity: Mapping[str, Any] | None) -> dict[str, float]:
    """The three positive scales of a fidelity level (all 1.0 when None), validated."""
    spec = dict(fidelity or {})
    spec.pop("name", None)
    unknown = sorted(set(spec) - set(_FIDELITY_KEYS))
    if unknown:
        raise ValueError(f"physics.fidelity: unknown keys {unknown}; expected name and "
                         f"{list(_FIDELITY_KEYS)} (conf/fidelity/).")
    scales = {k: float(spec.get(k, 1.0)) for k in _FIDELITY_KEYS}
    bad = {k: v for k, v in scales.items() if not (math.isfinite(v) and v > 0.0)}
    if bad:
        raise ValueError(f"physics.fidelity: scales must be positive and finite, got {bad}; "
                         "use fidelity=moderate|coarse, or set model.net.physics.fidelity.<key> "
                         "to a positive number.")
    return scales


def _coefficient_scale(name: str, scales: Mapping[str, float]) -> float:
    """The factor of coefficient `name` at a fidelity level."""
    if name in THRUST_COEFFICIENTS:  # the thrust fit; the propeller torque constants are
        # kept (its per-newton part then follows the scaled thrust)
        return 1.0 if name.startswith("prop_roll_moment") else scales["thrust_scale"]
    return 1.0 if name in TRIM_TERMS else scales["aero_derivative_scale"]


def _pair(values: Sequence[float], name: str) -> tuple[float, float]:
    """Two floats from a config list, or a clear error naming the key."""
    if len(values) != 2:
        raise ValueError(f"physics.{name}: expected [min, max], got {list(values)}.")
    return float(values[0]), float(values[1])
