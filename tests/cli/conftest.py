"""Fixtures of the command tests: broken plugin distributions, and the command beside them.

``plugin_site`` is a directory of genuine distributions (:mod:`tests.broken_plugins`);
``run_cli`` runs ``python -m vpi_marl.cli`` in a subprocess with that directory on
``PYTHONPATH`` and plugin autoloading on (the test process has it off,
tests/conftest.py), so the installed plugins load too.
"""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

from tests.broken_plugins import DISTRIBUTIONS, write_distribution
from vpi_marl.plugins import DISABLE_AUTOLOAD_ENV


@pytest.fixture(scope="session")
def plugin_site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A directory holding every distribution of :data:`DISTRIBUTIONS`."""
    site = tmp_path_factory.mktemp("site")
    for name, (entry_point, module, source) in DISTRIBUTIONS.items():
        write_distribution(site, name, entry_point, module, source)
    return site


@pytest.fixture
def run_cli(plugin_site: Path) -> Callable[..., subprocess.CompletedProcess[str]]:
    """Run ``python -m vpi_marl.cli ARGS`` with the broken distributions installed."""

    def run(*args: str) -> subprocess.CompletedProcess[str]:
        env = {k: v for k, v in os.environ.items() if k != DISABLE_AUTOLOAD_ENV}
        env["PYTHONPATH"] = os.pathsep.join(
            [str(plugin_site), *filter(None, [os.environ.get("PYTHONPATH")])]
        )
        return subprocess.run(
            [sys.executable, "-m", "vpi_marl.cli", *args],
            capture_output=True,
            text=True,
            env=env,
            timeout=300,
        )

    return run
