"""Env steps for an instruction count: ``valgrind --tool=callgrind`` is load-independent.

Runs ``STEPS`` steps of the parallel env (both roles learned, fixed actions); the
difference between the counts of ``STEPS`` and ``0`` divided by ``STEPS`` is the cost of
one step in instructions (docs/performance.md). ``make bench`` does it
(``bench.env_step_instructions``), as::

    export PYTHONHASHSEED=0 VPI_MARL_DISABLE_PLUGIN_AUTOLOAD=1
    setarch "$(uname -m)" -R valgrind --tool=callgrind python benchmarks/env_instructions.py 20000
    setarch "$(uname -m)" -R valgrind --tool=callgrind python benchmarks/env_instructions.py 0
"""

import argparse

import numpy as np

from vpi_marl import crossing_v0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("steps", type=int, help="env steps to run (0: imports and reset only)")
    steps = parser.parse_args().steps
    env = crossing_v0.parallel_env(preset="paper")
    env.reset(seed=0)
    actions = {
        "pedestrian": np.array([0.5, 1.2], dtype=np.float32),
        "vehicle": np.array([0.3], dtype=np.float32),
    }
    for _ in range(steps):
        env.step(actions)
        if not env.agents:
            env.reset()


if __name__ == "__main__":
    main()
