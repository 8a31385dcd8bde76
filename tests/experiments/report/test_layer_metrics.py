"""The layer-metrics section: the layers' extra metrics per condition."""

import json
import math

import pytest

from tests.experiments.report.rows import failed, row
from vpi_marl.experiments.report import layer_metrics
from vpi_marl.experiments.report.layer_metrics import layer_metric_summary


def extra(**values):
    return json.dumps(values)


def test_numbers_get_mean_std_and_n_text_its_counts():
    rows = [
        row("k", 21.5, 10.0, 0, extra=extra(calls=10, mood="calm", ok=True)),
        row("k", 21.5, 10.0, 1, extra=extra(calls=20, mood="calm", ok=False)),
        row("k", 21.5, 2.0, 0, extra=extra(calls=None, mood="busy")),
        row("k", 21.5, 2.0, 1),  # reported nothing
        {**failed("k", 21.5, 2.0, 2), "extra": extra(calls=1000)},  # left out
        row("vkc", 21.5, 2.0, 0, extra=extra(calls=3)),
    ]
    summary = {(s["condition"], s["metric"]): s for s in layer_metric_summary(rows, ["k"])}
    assert list(summary) == [("k", "calls"), ("k", "mood"), ("k", "ok"), ("vkc", "calls")]
    calls = summary["k", "calls"]
    assert (calls["n"], calls["missing"], calls["mean"]) == (2, 2, 15.0)
    assert calls["std"] == pytest.approx(math.sqrt(50.0))
    mood = summary["k", "mood"]
    assert (mood["n"], mood["mean"], mood["text"]) == (0, None, {"calm": 2, "busy": 1})
    assert summary["k", "ok"]["mean"] == 0.5  # booleans count as 0/1
    assert summary["vkc", "calls"]["std"] is None  # one value


def test_the_section_shows_each_metric_or_says_there_is_none():
    rows = [
        row("k", 21.5, 10.0, r, extra=extra(calls=10 * r, mood=["a", "b", "c", "d", "e", "f"][r]))
        for r in range(6)
    ] + [row("k", 21.5, 10.0, 6, extra=extra(mood="a"))]
    text = "\n".join(layer_metrics.section(rows))
    assert "## Layer metrics" in text
    assert "| k | `calls` | 25.000 | 18.708 | 6 | 1 | - |" in text
    assert "| k | `mood` | - | - | 0 | 7 | a (2), b (1), c (1), d (1), e (1), 1 more |" in text
    none = "\n".join(layer_metrics.section([row("vkc", 21.5, 2.0, 0)]))
    assert "No layer reported metrics beyond the fixed columns." in none
