"""Scenario and model parameters (paper Table I) and the two presets.

``paper`` is Table I as printed; ``reference`` reproduces the published reference code,
quirks included. Every field carries its unit and a one-line description in its
metadata, and every field can be overridden by name::

    params = make_params("paper", d_safe=2.5)
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import sys
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

from vpi_marl.settings import Settings, setting, unknown_names

#: Allowed values of :attr:`Params.obstruction_radius`.
OBSTRUCTION_RADII = ("pedestrian_radius", "velocity_x")
#: Allowed values of :attr:`Params.finish_rule`.
FINISH_RULES = ("vehicle_lane", "far_road_edge")


@dataclass(frozen=True)
class Params(Settings):
    """Every parameter of the scenario, the two agents and their layers.

    Coordinates: x along the road (the vehicle drives toward +x, the pedestrian crosses
    at x = 0), y across it (the road occupies 0 <= y <= num_lanes * lane_width, the
    vehicle drives in the near lane, the pedestrian starts at y < 0).
    """

    # -- time --------------------------------------------------------------------------
    dt: float = setting(0.1, "s", "simulation time step", gt=0.0)
    time_limit: float = setting(10.0, "s", "episode length (truncation)", gt=0.0)

    # -- road and scenario geometry ----------------------------------------------------
    lane_width: float = setting(3.2, "m", "lane width W_lane", gt=0.0)
    num_lanes: int = setting(2, "-", "number of lanes; the vehicle drives in the near one", ge=1)
    ped_start_y: float = setting(-2.0, "m", "pedestrian start, y (x = 0)")
    wait_y: float = setting(-0.5, "m", "centre of the waiting area, y (x = 0)")
    wait_tolerance: float = setting(0.5, "m", "waiting area reached when y > wait_y - this", gt=0.0)
    destination_y: float = setting(10.0, "m", "crossing destination, y (x = 0)")
    finish_tolerance: float = setting(
        0.5, "m", "with finish_rule='far_road_edge': finished when |y - far edge| < this", gt=0.0
    )
    finish_rule: str = setting(
        "vehicle_lane",
        "-",
        "cross -> finish: 'vehicle_lane' (the paper: the body has left the vehicle's lane, "
        "y >= W_lane + R_p) or 'far_road_edge' (the reference code: near the far road edge)",
        choices=FINISH_RULES,
    )
    vehicle_length: float = setting(4.5, "m", "vehicle contour length", gt=0.0)
    vehicle_width: float = setting(2.0, "m", "vehicle contour width", gt=0.0)
    rear_overhang: float = setting(
        1.0, "m", "distance from the rear bumper to the reference point s", ge=0.0
    )

    # -- pedestrian (Table I) ----------------------------------------------------------
    ped_mass: float = setting(80.0, "kg", "pedestrian mass m_p", gt=0.0)
    ped_radius: float = setting(0.27, "m", "pedestrian radius R_p", ge=0.0)
    ped_max_speed: float = setting(2.5, "m/s", "pedestrian speed limit v_p,max", gt=0.0)
    ped_max_accel: float = setting(5.0, "m/s^2", "pedestrian acceleration limit a_p,max", gt=0.0)
    ped_speed_mean: float = setting(1.4, "m/s", "desired walking speed mean mu_v0", gt=0.0)
    ped_speed_std: float = setting(0.2, "m/s", "desired walking speed std sigma_v0", ge=0.0)
    gap_mean: float = setting(2.5, "s", "accepted gap threshold mean mu_gap")
    gap_std: float = setting(4.0, "s", "accepted gap threshold std sigma_gap", ge=0.0)
    repulsion_strength: float = setting(200.0, "N", "vehicle repulsion magnitude A_veh", ge=0.0)
    repulsion_decay: float = setting(2.6, "1/m", "vehicle repulsion decay b_veh", ge=0.0)
    contour_extension: float = setting(0.2, "m", "vehicle contour extension l_e", ge=0.0)
    sigma_des: float = setting(1.0, "m", "destination-force softening sigma_des", ge=0.0)
    k_des: float = setting(300.0, "N s/m", "destination-force gain k_des", gt=0.0)
    sigma_des_squared: bool = setting(
        True, "-", "square sigma_des under the root (False: the reference code's form)"
    )

    # -- vehicle (Table I) -------------------------------------------------------------
    vehicle_mass: float = setting(2000.0, "kg", "vehicle mass M", gt=0.0)
    drag: float = setting(100.0, "kg/s", "drag coefficient alpha", ge=0.0)
    u_min: float = setting(-7.0, "m/s^2", "minimum control action u_min", le=0.0)
    u_max: float = setting(7.0, "m/s^2", "maximum control action u_max", ge=0.0)
    v_min: float = setting(0.0, "m/s", "minimum vehicle speed v_min", ge=0.0)
    v_max: float = setting(22.5, "m/s", "maximum vehicle speed v_max", gt=0.0)
    du_min: float = setting(-5.0, "m/s^3", "minimum control rate Delta u_min", le=0.0)
    du_max: float = setting(5.0, "m/s^3", "maximum control rate Delta u_max", ge=0.0)
    d_safe: float = setting(3.0, "m", "safe distance d_safe", ge=0.0)
    k_p: float = setting(1.0, "1/s", "VKC proportional gain K_P", ge=0.0)
    k_i: float = setting(0.1, "1/s^2", "VKC integral gain K_I", ge=0.0)
    integral_includes_dt: bool = setting(
        True,
        "-",
        "VKC integral I accumulates (v_0,veh - v) dt (a physical PI law, as the reference "
        "code) instead of eq. 10's literal sum of (v_0,veh - v)",
    )
    pi_anti_windup: bool = setting(
        True,
        "-",
        "the PI law's integral is held while the actuator cannot apply its command (the "
        "command or rate limits) or OAC overrides it (conditional integration; neither "
        "the paper nor the reference code)",
    )
    mpc_horizon: int = setting(15, "steps", "MPC prediction horizon N_pred", ge=1)
    w_v: float = setting(1.0, "-", "MPC speed-tracking weight w_v", ge=0.0)
    w_u: float = setting(1.0, "-", "MPC control weight w_u", ge=0.0)

    # -- perception and obstruction test ----------------------------------------------
    prediction_steps: int = setting(
        15, "steps", "predictor horizon N (the prediction OAC and the MPC use)", ge=1
    )
    obstruction_radius: str = setting(
        "pedestrian_radius",
        "-",
        "radius in the lane-obstruction test: 'pedestrian_radius' (R_p) or 'velocity_x' "
        "(the reference code reads column 2 of the prediction, v_x)",
        choices=OBSTRUCTION_RADII,
    )
    obstruction_includes_current: bool = setting(
        False, "-", "also test the current observed state, as the reference code does"
    )
    collision_only_while_crossing: bool = setting(
        False, "-", "test for collisions only in the crossing state (the reference code)"
    )

    # -- the paper's experiment grid ---------------------------------------------------
    d_front_grid: tuple[float, ...] = setting(
        (11.5, 16.5, 21.5, 26.5, 31.5, 36.5),
        "m",
        "initial front-bumper distances d_front,0",
        ge=0.0,
        min_length=1,
    )
    speed_grid: tuple[float, ...] = setting(
        (2.0, 4.0, 6.0, 8.0, 10.0),
        "m/s",
        "initial (and desired) vehicle speeds",
        ge=0.0,
        min_length=1,
    )

    WHAT: ClassVar[str] = "parameter"

    def __post_init__(self) -> None:
        super().__post_init__()
        _check_order("u_min", self.u_min, "u_max", self.u_max)
        _check_order("v_min", self.v_min, "v_max", self.v_max)
        _check_order("du_min", self.du_min, "du_max", self.du_max)
        _check_order("rear_overhang", self.rear_overhang, "vehicle_length", self.vehicle_length)
        if self.drag * self.dt / self.vehicle_mass > 1.0:
            raise ValueError(
                f"drag * dt / vehicle_mass = {self.drag * self.dt / self.vehicle_mass!r}: "
                "the discretised drag must be <= 1 (reduce drag or dt, or raise vehicle_mass)"
            )
        if self.ped_speed_mean > self.ped_max_speed:
            raise ValueError(
                f"ped_speed_mean = {self.ped_speed_mean!r} exceeds ped_max_speed = "
                f"{self.ped_max_speed!r}: the desired walking speed must be reachable"
            )
        chance = speed_chance(self.ped_speed_mean, self.ped_speed_std, self.ped_max_speed)
        if chance < MIN_SPEED_CHANCE:
            raise ValueError(
                f"ped_speed_std = {self.ped_speed_std!r} is too wide: a draw of N(ped_speed_mean "
                f"= {self.ped_speed_mean!r}, ped_speed_std) lies in (0, ped_max_speed] = (0, "
                f"{self.ped_max_speed!r}] m/s, where v0 is redrawn until it does, with a chance "
                f"of {chance:.2g}; at least {MIN_SPEED_CHANCE:g} is needed"
            )
        check_mpc_weights(self.w_v, self.w_u)
        if self.vehicle_width > self.lane_width:
            raise ValueError(
                f"vehicle_width = {self.vehicle_width!r} exceeds lane_width = "
                f"{self.lane_width!r}: the vehicle must fit in its lane"
            )

    # -- derived geometry ------------------------------------------------------------
    @property
    def road_width(self) -> float:
        """Width of the road [m]: ``num_lanes * lane_width``."""
        return self.num_lanes * self.lane_width

    @property
    def lane_centre_y(self) -> float:
        """Lateral position of the vehicle's centre line [m] (centre of the near lane)."""
        return 0.5 * self.lane_width

    @property
    def front_overhang(self) -> float:
        """Distance from the reference point s to the front bumper [m]."""
        return self.vehicle_length - self.rear_overhang

    @property
    def n_steps(self) -> int:
        """Number of steps in an episode: ``round(time_limit / dt)``."""
        return max(1, round(self.time_limit / self.dt))


#: The least chance a desired speed drawn from N(mean, std) lies in (0, ped_max_speed],
#: where it is redrawn until it does (at most 100 draws on average); a wider one is refused.
MIN_SPEED_CHANCE = 0.01


def speed_chance(mean: float, std: float, high: float) -> float:
    """The probability that a draw of N(mean, std) lies in ``(0, high]``."""
    if std == 0.0:
        return float(0.0 < mean <= high)
    cdf = [0.5 * math.erfc((mean - bound) / (std * math.sqrt(2.0))) for bound in (0.0, high)]
    return cdf[1] - cdf[0]


def check_mpc_weights(w_v: float | None, w_u: float | None) -> None:
    """Raise ValueError if both MPC weights are 0: the cost then has no unique optimum."""
    if w_v == 0.0 and w_u == 0.0:
        raise ValueError(f"w_v = {w_v!r} and w_u = {w_u!r}: the MPC's cost needs one of them > 0")


def _check_order(low_name: str, low: float, high_name: str, high: float) -> None:
    if not low < high:
        raise ValueError(f"{low_name} = {low!r} must be < {high_name} = {high!r}")


PARAM_NAMES: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(Params))

#: The presets by name. ``paper``: Table I as printed (mu_gap = 2.5 s and sigma_gap =
#: 4.0 s, most likely printed swapped; N_pred = 15 for the MPC and the predictor; R_p in
#: the obstruction test), eq. 10 read as a physical PI law (x dt, anti-windup).
#: ``reference``: the published reference code, quirks included; it sets every
#: parameter in which it differs from ``paper``, so a change of the defaults keeps it.
PRESETS: dict[str, Params] = {
    "paper": Params(),
    "reference": Params(
        gap_mean=4.0,
        gap_std=2.5,
        sigma_des_squared=False,
        mpc_horizon=30,
        prediction_steps=30,
        obstruction_radius="velocity_x",
        obstruction_includes_current=True,
        collision_only_while_crossing=True,
        finish_rule="far_road_edge",
        integral_includes_dt=True,
        pi_anti_windup=False,
    ),
}


#: The keys of a preset file: the built-in preset it starts from, and its parameters.
PRESET_FILE_KEYS: tuple[str, ...] = ("base", "parameters")


def is_preset_file(preset: object) -> bool:
    """Whether ``preset`` names a preset file (a path ending in ``.toml``)."""
    return isinstance(preset, str | Path) and str(preset).endswith(".toml")


def read_preset_file(path: str | Path) -> tuple[str, dict[str, Any]]:
    """A preset file's ``(base, parameters)``: a built-in preset and overrides by name.

    The file is TOML: ``base = "paper"`` (or ``"reference"``) and a ``[parameters]``
    table of :class:`Params` fields (``ped_speed_mean = 1.24``), each checked.

    Raises:
        ValueError: naming the file, for a missing file, text that is not TOML, an
            unknown key, base or parameter, or a value of the wrong type or range.
    """
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover - Python 3.10
        import tomli as tomllib

    where = f"preset file {str(path)!r}"
    try:
        data = tomllib.loads(Path(path).read_text())
    except OSError as error:
        raise ValueError(f"{where}: {error.strerror or error}") from None
    except tomllib.TOMLDecodeError as error:
        raise ValueError(f"{where}: not valid TOML ({error})") from None
    unknown = sorted(set(data) - set(PRESET_FILE_KEYS))
    if unknown:
        raise ValueError(f"{where}: {unknown_names('key', unknown, PRESET_FILE_KEYS)}")
    base = data.get("base", "paper")
    if base not in PRESETS:
        raise ValueError(f"{where}: base = {base!r}: expected one of {sorted(PRESETS)}")
    parameters = data.get("parameters", {})
    if not isinstance(parameters, dict):
        raise ValueError(f"{where}: parameters = {parameters!r}: expected a table by name")
    try:
        make_params(base, **parameters)
    except ValueError as error:
        raise ValueError(f"{where}: {error}") from None
    return base, dict(parameters)


def write_preset_file(
    path: str | Path,
    base: str,
    parameters: Mapping[str, Any],
    comments: Mapping[str, str] | None = None,
    header: Sequence[str] = (),
) -> None:
    """Write a preset file that :func:`read_preset_file` reads back as ``(base, parameters)``.

    ``header`` lines become comments at the top; ``comments`` by parameter name become a
    comment after the parameter's line, or a comment line of its own for a name not in
    ``parameters`` (a parameter left at the base's value, say why). The parameters are
    checked first and the file replaced in one step, so a failure leaves nothing
    half-written.

    Raises:
        ValueError: for a path that :func:`preset_file_problem` refuses, parameters that
            :func:`make_params` refuses, or a failure to write (naming ``path``; the
            temporary file is removed).
    """
    target = Path(path)
    problem = preset_file_problem(target)
    if problem is not None:
        raise ValueError(f"path = {str(target)!r}: {problem}")
    make_params(base, **parameters)
    notes = dict(comments or {})
    lines = [f"# {line}" for line in header]
    lines += [f"base = {json.dumps(base)}", "", "[parameters]"]
    for name, value in parameters.items():
        note = notes.pop(name, "")
        lines.append(f"{name} = {_toml_value(value)}" + (f"  # {note}" if note else ""))
    lines += [f"# {name}: {note}" for name, note in notes.items()]
    # a temporary file of its own in the same directory, renamed over the target
    handle, name = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".partial")
    temporary = Path(name)
    try:
        with os.fdopen(handle, "w") as file:
            file.write("\n".join(lines) + "\n")
        temporary.replace(target)
    except OSError as error:
        temporary.unlink(missing_ok=True)
        raise ValueError(f"path = {str(target)!r}: cannot write it: {error.strerror}") from None


def preset_file_problem(path: str | Path) -> str | None:
    """Why :func:`write_preset_file` cannot write ``path``, or None if it can.

    The name must end in ``.toml`` after a stem (not ``.toml`` alone, a hidden file), its
    directory must exist, and it must not be a directory.
    """
    target = Path(path)
    if not is_preset_file(target) or target.name == ".toml":
        return "a preset file's name must end in .toml (after a name: not .toml alone)"
    if not target.parent.is_dir():
        return f"no such directory {str(target.parent)!r}"
    if target.is_dir():
        return "a directory; expected a preset file to write"
    return None


def _toml_value(value: Any) -> str:
    """``value`` (a parameter's: bool, number, text or list of numbers) as TOML."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, tuple | list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return repr(float(value)) if isinstance(value, float) else repr(value)


def make_params(preset: str | Path | Params = "paper", **overrides: Any) -> Params:
    """The parameters of ``preset`` with ``overrides`` applied by name.

    ``preset`` is a built-in preset's name (:data:`PRESETS`), a preset file
    (:func:`read_preset_file`; its parameters first, then ``overrides``) or a
    :class:`Params`.

    Raises:
        ValueError: for an unknown preset or a bad preset file, an unknown parameter
            name (the message lists the valid ones) or a value outside its allowed
            range.
    """
    if isinstance(preset, Params):
        base = preset
    elif isinstance(preset, str) and preset in PRESETS:
        base = PRESETS[preset]
    elif is_preset_file(preset):
        name, parameters = read_preset_file(preset)
        return make_params(name, **{**parameters, **overrides})
    else:
        raise ValueError(
            f"preset = {preset!r}: expected one of {sorted(PRESETS)} or a preset file "
            "(.toml: base and [parameters])"
        )
    unknown = sorted(set(overrides) - set(PARAM_NAMES))
    if unknown:
        raise ValueError(unknown_names("parameter", unknown, PARAM_NAMES))
    if not overrides:
        return base
    return dataclasses.replace(base, **overrides)


def parse_override(text: str) -> tuple[str, Any]:
    """A ``NAME=VALUE`` override (the ``--set`` flags) as ``(name, value)``, checked.

    The value is read as :meth:`Settings.parse_value` reads it (``2.5``, ``true`` or
    ``True``, ``[2, 10]``; text parameters such as ``finish_rule=far_road_edge`` as
    they are) and checked alone (its type and range); the checks between parameters
    are left to :func:`make_params`.

    Raises:
        ValueError: for text without ``=``, an empty or unknown name, or a value of the
            wrong type or out of range, each quoting the text.
    """
    name, sep, raw = text.partition("=")
    name = name.strip()
    if not sep or not name:
        raise ValueError(f"override {text!r}: expected NAME=VALUE (e.g. d_safe=2.5)")
    if name not in PARAM_NAMES:
        raise ValueError(f"override {text!r}: {unknown_names('parameter', [name], PARAM_NAMES)}")
    try:
        return name, Params.check_value(name, Params.parse_value(name, raw))
    except ValueError as error:
        raise ValueError(f"override {text!r}: {error}") from None


def describe_params(params: Params) -> list[tuple[str, Any, str, str]]:
    """Rows ``(name, value, unit, description)`` for every parameter, for docs and CLI."""
    return [
        (f.name, getattr(params, f.name), f.metadata["unit"], f.metadata["doc"])
        for f in dataclasses.fields(params)
    ]
