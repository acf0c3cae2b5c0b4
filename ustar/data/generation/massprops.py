"""Mass and inertia scaling of the c172x through its point masses and fuel tanks (SPEC §1.5).

JSBSim's inertia tensor and mass are read-only; only the point masses (six) and the tank
positions can change at run time. To scale mass and inertia by one common factor s while
keeping the CG, every movable mass (point masses and both tanks) is re-placed: their total
mass makes the aircraft mass s*M0, their centroid puts the CG back at its nominal place, and
their second-moment matrix is diagonalised so that three symmetric point-mass pairs (and the
tank pair) along its principal axes reproduce s*J0 exactly. The floor is the empty
airframe's own inertia: below it the required covariance is no longer positive.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

N_POINTMASSES = 6
N_TANKS = 2


@dataclass(frozen=True)
class MassReference:
    """Nominal and empty mass properties of the aircraft (slug, ft, body axes about nominal CG)."""

    mass0: float                 # nominal mass [slug]
    cg0_in: np.ndarray           # nominal CG, structural frame [in]
    J0: np.ndarray               # nominal inertia tensor about cg0, body axes [slug ft^2]
    mass_fixed: float            # empty airframe [slug]
    J_fixed: np.ndarray          # empty airframe (+ tanks' local) inertia about cg0 [slug ft^2]
    delta_fixed: np.ndarray      # empty-airframe CG relative to cg0, body axes [ft]
    tank_mass: float             # fuel in both tanks (kept) [slug]
    lbs_per_slug: float          # weight/mass ratio JSBSim uses


def inertia_tensor(fdm: object) -> np.ndarray:
    """The inertia tensor JSBSim uses, from its properties (their sign convention).

    JSBSim reports ``ixy`` and ``iyz`` as products of inertia (minus the tensor element)
    and ``ixz`` as the tensor element itself; checked against the parallel-axis theorem.
    """
    g = {k: fdm[f"inertia/{k}-slugs_ft2"] for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
    return np.array([[g["ixx"], -g["ixy"], g["ixz"]],
                     [-g["ixy"], g["iyy"], -g["iyz"]],
                     [g["ixz"], -g["iyz"], g["izz"]]])


def cg_in(fdm: object) -> np.ndarray:
    """Current CG in the structural frame [in]."""
    return np.array([fdm[f"inertia/cg-{a}-in"] for a in "xyz"])


def structural_to_body_ft(r_in: np.ndarray, origin_in: np.ndarray) -> np.ndarray:
    """Structural point [in] to body axes [ft] relative to `origin_in` (x aft->fwd, z up->down)."""
    d = (np.asarray(r_in) - origin_in) / 12.0
    return np.array([-d[0], d[1], -d[2]])


def body_ft_to_structural(r_ft: np.ndarray, origin_in: np.ndarray) -> np.ndarray:
    """Inverse of `structural_to_body_ft`."""
    return origin_in + 12.0 * np.array([-r_ft[0], r_ft[1], -r_ft[2]])


def measure_reference(fdm: object) -> MassReference:
    """Measure the nominal and empty mass properties on a freshly loaded instance.

    The instance is left with empty point masses and tanks: use a throwaway one.
    """
    fdm.run_ic()
    mass0 = fdm["inertia/mass-slugs"]
    lbs_per_slug = fdm["inertia/weight-lbs"] / mass0
    cg0 = cg_in(fdm)
    J0 = inertia_tensor(fdm)
    tank_lbs = sum(fdm[f"propulsion/tank[{i}]/contents-lbs"] for i in range(N_TANKS))
    # the tanks' own (local) inertia moves with them and stays, since their contents stay
    J_tanks = sum(np.diag([fdm[f"propulsion/tank[{i}]/local-i{a}{a}-slug_ft2"] for a in "xyz"])
                  for i in range(N_TANKS))
    for i in range(N_POINTMASSES):
        fdm[f"inertia/pointmass-weight-lbs[{i}]"] = 0.0
    for i in range(N_TANKS):
        fdm[f"propulsion/tank[{i}]/contents-lbs"] = 0.0
    fdm.run_ic()
    mass_f = fdm["inertia/mass-slugs"]
    delta = structural_to_body_ft(cg_in(fdm), cg0)
    # parallel-axis shift of the empty airframe's inertia from its own CG to cg0
    J_f = inertia_tensor(fdm) + mass_f * (delta @ delta * np.eye(3) - np.outer(delta, delta)) \
        + J_tanks
    return MassReference(mass0, cg0, J0, mass_f, J_f, delta, tank_lbs / lbs_per_slug,
                         lbs_per_slug)


def _movable_covariance(ref: MassReference, scale: float) -> tuple[np.ndarray, float, np.ndarray]:
    """Covariance (about their centroid), total mass and centroid the movable masses need."""
    m_mov = scale * ref.mass0 - ref.mass_fixed
    centroid = -ref.mass_fixed * ref.delta_fixed / m_mov   # puts the total CG at cg0
    J_mov = scale * ref.J0 - ref.J_fixed
    second = np.trace(J_mov) / 2.0 * np.eye(3) - J_mov      # sum m r r^T about cg0
    return second - m_mov * np.outer(centroid, centroid), m_mov, centroid


def feasible(ref: MassReference, scale: float) -> bool:
    """Whether point masses and tanks can realise the common factor `scale`."""
    cov, m_mov, _ = _movable_covariance(ref, scale)
    return m_mov > ref.tank_mass and float(np.linalg.eigvalsh(cov).min()) >= 0.0


def inertia_floor(ref: MassReference) -> float:
    """Smallest common mass/inertia factor point masses and tanks can reach."""
    lo, hi = 0.1, 1.0
    for _ in range(60):  # bisection to ~1e-16 of the minimal feasible factor
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if feasible(ref, mid) else (mid, hi)
    return hi


def placement(ref: MassReference, scale: float) -> tuple[list[tuple[float, np.ndarray]],
                                                         list[np.ndarray]]:
    """Point masses (weight [lbs], location [in]) and tank locations [in] for `scale`.

    Raises:
        ValueError: if `scale` is below the inertia floor.
    """
    cov, m_mov, centroid = _movable_covariance(ref, scale)
    lam, vecs = np.linalg.eigh(cov)
    if m_mov <= ref.tank_mass or lam.min() < 0.0:
        raise ValueError(f"mass_inertia_scale={scale}: below the inertia floor "
                         f"{inertia_floor(ref):.4f} that point masses and tanks can reach")
    m_pm = m_mov - ref.tank_mass
    k_tank = int(np.argmax(lam))           # the tank pair shares the largest principal axis
    masses: list[tuple[float, np.ndarray]] = []
    for k in range(3):
        # pair k: two masses m_pm/6 at centroid +- a e_k give covariance (m_pm/3) a^2 e_k e_k^T
        share = m_pm / m_mov if k == k_tank else 1.0
        a = np.sqrt(lam[k] * share / (m_pm / 3.0))
        for sign in (1.0, -1.0):
            loc = body_ft_to_structural(centroid + sign * a * vecs[:, k], ref.cg0_in)
            masses.append((m_pm / 6.0 * ref.lbs_per_slug, loc))
    b = np.sqrt(lam[k_tank] * (ref.tank_mass / m_mov) / ref.tank_mass)
    tanks = [body_ft_to_structural(centroid + sign * b * vecs[:, k_tank], ref.cg0_in)
             for sign in (1.0, -1.0)]
    return masses, tanks


def apply_scale(fdm: object, ref: MassReference, scale: float) -> None:
    """Write the point masses and tank positions that scale mass and inertia by `scale`.

    Takes effect at the next `run_ic()`/`run()`; tank contents stay nominal (fuel frozen).
    """
    masses, tanks = placement(ref, scale)
    for i, (weight, loc) in enumerate(masses):
        fdm[f"inertia/pointmass-weight-lbs[{i}]"] = weight
        for axis, value in zip("XYZ", loc):
            fdm[f"inertia/pointmass-location-{axis}-inches[{i}]"] = float(value)
    for i, loc in enumerate(tanks):
        for axis, value in zip("xyz", loc):
            fdm[f"propulsion/tank[{i}]/{axis}-position"] = float(value)
