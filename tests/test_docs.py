"""The examples in README.md run as written."""

import re
import types
from pathlib import Path

import numpy as np

import vpi_marl
from vpi_marl import plugins, registry

README = (Path(__file__).parent.parent / "README.md").read_text()
BLOCKS = re.findall(r"```python\n(.*?)```", README, flags=re.DOTALL)


def test_readme_has_the_three_python_examples():
    assert len(BLOCKS) == 3


def test_rl_and_simulation_examples_run():
    for block in BLOCKS[:2]:
        namespace: dict = {}
        exec(block, namespace)
    assert namespace["result"].metrics["collided"] is False


def test_plugin_example_registers_a_working_predictor():
    namespace: dict = {}
    exec(BLOCKS[2], namespace)
    plugin = types.SimpleNamespace(register_predictors=namespace["register_predictors"])
    name = plugins.register_plugin(plugin, name="readme-example")
    try:
        predictor = registry.resolve("predictor", "last_velocity").factory(None)
        history = np.array([[0.0, -1.0, 0.5, 1.5]])
        out = predictor.predict(history, 3, 0.1)
        assert out.shape == (3, 4)
        assert np.allclose(out[2], [0.15, -0.55, 0.5, 1.5])
        metrics = vpi_marl.run_episode(predictor="last_velocity", seed=0).metrics
        assert metrics["predictor_layer"] == "last_velocity"
    finally:
        plugins.unregister_plugin(name)
    assert "last_velocity" not in registry.names("predictor")
