"""The report's configuration section: the run's settings and each condition's layers."""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any

from vpi_marl.experiments.config import condition_label
from vpi_marl.experiments.crowds import CAR_FOLLOWING
from vpi_marl.experiments.report.common import table
from vpi_marl.kinds import KIND_NAMES
from vpi_marl.specs import spec_label


def section(config: Mapping[str, Any], conditions: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """Markdown lines: ``config`` as recorded, then a table of each condition's layers.

    ``conditions`` maps each condition to its layers by kind
    (:func:`vpi_marl.experiments.config.stored_conditions`); for a 0.1.0 store they are
    mapped from its ``controllers`` and ``predictor``, which the report says.
    """
    lines = ["## Configuration", ""]
    settings = {
        key: value for key, value in config.items() if key not in ("conditions", "parameters")
    }
    if settings:
        lines += table(
            ["setting", "value"],
            [[f"`{key}`", json.dumps(value, default=str)] for key, value in settings.items()],
        )
    else:
        lines.append("No configuration was recorded.")
    lines.append("")
    parameters = config.get("parameters")
    if isinstance(parameters, Mapping):
        lines += ["### Parameters", "", "Every model parameter the run used.", ""]
        lines += table(
            ["parameter", "value"],
            [[f"`{name}`", json.dumps(value)] for name, value in parameters.items()],
        )
        lines.append("")
    if not conditions:
        return lines
    lines += ["### Conditions", ""]
    if "conditions" not in config:
        lines += [
            "Written by vpi_marl 0.1.0, which recorded each condition's controller and the "
            "predictor; the other layers are the ones that version always used.",
            "",
        ]
    kinds = [
        kind for kind in (*KIND_NAMES, CAR_FOLLOWING) if any(kind in c for c in conditions.values())
    ]
    lines += table(
        ["condition", *kinds],
        [
            [condition_label(name), *(spec_label(layers[k]) if k in layers else "-" for k in kinds)]
            for name, layers in conditions.items()
        ],
    )
    return [*lines, ""]
