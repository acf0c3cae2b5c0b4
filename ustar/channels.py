"""Channel names, units and state groups: the data schema shared by every ustar package.

Torch-free on purpose, so data tools (generation, verification, PX4 conversion) load fast.
State order (SPEC §1.1, §3): the dynamic states d = (u, v, w, p, q, r) first, then the
kinematic states (phi, theta, psi, pos_n, pos_e, pos_d) that follow from d by rigid-body
kinematics. Every array with a state axis uses this order.
"""

from __future__ import annotations

STATE_NAMES: tuple[str, ...] = (
    "u", "v", "w", "p", "q", "r", "phi", "theta", "psi", "pos_n", "pos_e", "pos_d",
)  # fmt: skip
CONTROL_NAMES: tuple[str, ...] = ("elevator", "aileron", "rudder", "throttle")
WIND_NAMES: tuple[str, ...] = ("wind_n", "wind_e", "wind_d")
JSB_POSITION_NAMES: tuple[str, ...] = ("jsb_pos_n", "jsb_pos_e", "jsb_pos_d")

STATE_DIM = len(STATE_NAMES)
CONTROL_DIM = len(CONTROL_NAMES)
WIND_DIM = len(WIND_NAMES)
#: Channels of one network input sample: states, controls, wind (SPEC §2).
INPUT_DIM = STATE_DIM + CONTROL_DIM + WIND_DIM

#: State index groups, the only place they are spelled out (slices along the state axis).
VELOCITY = slice(0, 3)       # u v w, body axes
RATES = slice(3, 6)          # p q r, body axes
DYNAMIC = slice(0, 6)        # the dynamic states d = (u, v, w, p, q, r)
ATTITUDE = slice(6, 9)       # phi theta psi
POSITION_SLICE = slice(9, 12)  # pos_n pos_e pos_d
PSI_INDEX = STATE_NAMES.index("psi")
NORTH_INDEX, EAST_INDEX, DOWN_INDEX = (STATE_NAMES.index(n) for n in ("pos_n", "pos_e", "pos_d"))
#: States a network sees relative to the current sample (heading, position): contiguous.
HEADING_RELATIVE = slice(PSI_INDEX, DOWN_INDEX + 1)
DYNAMIC_DIM = DYNAMIC.stop

#: Physical unit of every stored column (SPEC §1.1).
UNITS: dict[str, str] = {
    **dict.fromkeys(("u", "v", "w"), "m/s"),
    **dict.fromkeys(("p", "q", "r"), "rad/s"),
    **dict.fromkeys(("phi", "theta", "psi"), "rad"),
    **dict.fromkeys(("pos_n", "pos_e", "pos_d"), "m"),
    **dict.fromkeys(JSB_POSITION_NAMES, "m"),
    **dict.fromkeys(("elevator", "aileron", "rudder"), "1 (normalised, [-1, 1])"),
    "throttle": "1 (normalised, [0, 1])",
    **dict.fromkeys(WIND_NAMES, "m/s"),
    "t": "s",
    "obs_available": "{0, 1}",
}

#: State groups for grouped RMSE in physical units (SPEC §4): name -> state indices.
STATE_GROUPS: dict[str, tuple[int, ...]] = {
    "velocity_mps": tuple(range(STATE_DIM))[VELOCITY],
    "rates_radps": tuple(range(STATE_DIM))[RATES],
    "attitude_rad": tuple(range(STATE_DIM))[ATTITUDE],
    "position_m": tuple(range(STATE_DIM))[POSITION_SLICE],
}

#: Groups of the uncertainty metrics (``<subset>/picp95/<group>``): the four physical groups
#: and the dynamic states d, the headline (the kinematic states are reconstructed from d).
UNCERTAINTY_GROUPS: dict[str, slice] = {
    "velocity": VELOCITY, "rates": RATES, "attitude": ATTITUDE, "position": POSITION_SLICE,
    "dynamic": DYNAMIC,
}


def group_unit(group: str) -> str:
    """The unit of a `STATE_GROUPS` group (that of its states), "" for an unknown group."""
    members = STATE_GROUPS.get(group)
    return UNITS[STATE_NAMES[members[0]]] if members else ""


def rate_unit(unit: str) -> str:
    """The unit of the time derivative of a quantity in `unit`: m/s -> m/s², rad -> rad/s."""
    return f"{unit[:-2]}/s²" if unit.endswith("/s") else f"{unit}/s"
