"""``vpi-marl demo``: the paper's qualitative scenario under every built-in controller."""

from __future__ import annotations

import argparse
import warnings
from typing import Any

from vpi_marl import registry
from vpi_marl.cli.common import preset_argument, table
from vpi_marl.experiments.config import order_conditions
from vpi_marl.failures import describe_layer, layer_failure
from vpi_marl.params import PRESETS
from vpi_marl.runner import run_episode
from vpi_marl.scenario import QUALITATIVE_SCENARIO

HEADERS = (
    "controller",
    "collision",
    "min distance [m]",
    "mean speed [m/s]",
    "max |a| [m/s^2]",
    "min speed [m/s]",
    "crossing starts [s]",
)


def built_in_controllers() -> list[str]:
    """Every registered vehicle controller that runs by name and takes no RL actions.

    The paper's VKC, OAC and MPC first, in its order, then the others by name.
    Controllers with required settings (``policy`` needs a checkpoint) are left out;
    one whose factory fails is left out with a warning naming its distribution, rather
    than failing the demo.
    """
    names = []
    for name, entry in sorted(registry.layers()["vehicle"].items()):
        if entry.required_settings:
            continue
        try:
            learned = registry.takes_actions("vehicle", name)
        except Exception as error:  # a third party's broken factory must not stop the demo
            warnings.warn(
                f"{describe_layer('vehicle', name, name)} could not be built: "
                f"{type(error).__name__}: {error}; left out of the demo",
                RuntimeWarning,
                stacklevel=2,
            )
            continue
        if not learned:
            names.append(name)
    return order_conditions(names)


def add_parser(sub: Any) -> None:
    """Add the ``demo`` command to ``sub``."""
    parser = sub.add_parser("demo", help="the paper's qualitative scenario, every controller")
    parser.add_argument(
        "--preset",
        default="all",
        type=lambda text: text if text == "all" else preset_argument(text),
        help="a preset's name, a preset file (.toml), or all (every built-in preset)",
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """The paper's qualitative scenario under every built-in vehicle controller.

    A controller whose episode raises is left out of that preset's table, with a warning
    naming its distribution; the others still run.
    """
    presets = list(PRESETS) if args.preset == "all" else [args.preset]
    scenario = ", ".join(f"{k} = {v}" for k, v in QUALITATIVE_SCENARIO.items())
    print(f"The paper's qualitative scenario: {scenario}")
    controllers = built_in_controllers()
    for preset in presets:
        rows = []
        for controller in controllers:
            try:
                m = run_episode(preset, vehicle=controller, options=QUALITATIVE_SCENARIO).metrics
            except Exception as error:  # a third party's broken controller must not stop the demo
                failure = layer_failure(error) or (
                    f"{describe_layer('vehicle', controller, controller)} failed: "
                    f"{type(error).__name__}: {error}"
                )
                warnings.warn(
                    f"{failure}; left out of preset {preset!r}", RuntimeWarning, stacklevel=1
                )
                continue
            rows.append(
                [
                    controller,
                    m["collided"],
                    m["min_distance"],
                    m["mean_speed"],
                    m["max_abs_accel"],
                    m["min_vehicle_speed"],
                    m["crossing_start_time"],
                ]
            )
        print(f"\npreset {preset!r}")
        print(table(HEADERS, rows))
    return 0
