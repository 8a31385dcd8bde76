"""Every public object of the API reference has a docstring, and every module is placed.

The public modules are the ones the API reference pages (docs/api/*.md) render with
``::: module``; within them, the names in ``__all__`` or, without it, every name not
starting with ``_`` defined in that module, and their public methods and properties.
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import re
import types
from pathlib import Path

import pytest

import vpi_marl

ROOT = Path(__file__).parent.parent
DIRECTIVE = re.compile(r"^::: ([\w.]+)$", flags=re.MULTILINE)
RENDERED = sorted(
    {
        name
        for page in (ROOT / "docs" / "api").glob("*.md")
        for name in DIRECTIVE.findall(page.read_text())
    }
)
#: Modules that are not API, with their submodules: the command line (docs: README,
#: getting started) and internals that no layer or user needs.
INTERNAL = {"vpi_marl.cli", "vpi_marl.geometry", "vpi_marl.text"}


def _internal(name: str) -> bool:
    return any(name == module or name.startswith(module + ".") for module in INTERNAL)


def _module_of(name: str) -> str:
    parts = name.split(".")
    for end in range(len(parts), 0, -1):
        candidate = ".".join(parts[:end])
        try:
            importlib.import_module(candidate)
        except ImportError:
            continue
        return candidate
    raise AssertionError(f"{name}: not importable")


MODULES = sorted({_module_of(name) for name in RENDERED})


def _public(module: object) -> list[tuple[str, object]]:
    names = getattr(module, "__all__", None)
    if names is None:
        names = [
            n
            for n, obj in vars(module).items()
            if not n.startswith("_") and getattr(obj, "__module__", None) == module.__name__
        ]
    return [(n, getattr(module, n)) for n in names]


def _undocumented(module_name: str) -> list[str]:
    return _undocumented_in(importlib.import_module(module_name))


def _undocumented_in(module: types.ModuleType) -> list[str]:
    module_name = module.__name__
    missing = [] if inspect.getdoc(module) else [module_name]
    for name, obj in _public(module):
        if not (inspect.isclass(obj) or inspect.isfunction(obj)):
            continue
        if not (obj.__doc__ or "").strip():
            missing.append(f"{module_name}.{name}")
        if inspect.isclass(obj):
            for attr, member in vars(obj).items():
                if attr.startswith("_"):
                    continue
                target = member.fget if isinstance(member, property) else member
                if inspect.isfunction(target) and not (target.__doc__ or "").strip():
                    missing.append(f"{module_name}.{name}.{attr}")
    return missing


def test_the_api_pages_render_the_package_and_its_public_modules() -> None:
    assert "vpi_marl" in RENDERED
    for needed in (
        "crossing_v0",
        "protocols",
        "hookspecs",
        "registry",
        "plugins",
        "runner",
        "testing",
    ):
        assert any(name.startswith(f"vpi_marl.{needed}") for name in RENDERED), needed


def test_every_module_is_in_the_api_reference_or_internal() -> None:
    found = {info.name for info in pkgutil.walk_packages(vpi_marl.__path__, "vpi_marl.")}
    packages = {
        info.name for info in pkgutil.walk_packages(vpi_marl.__path__, "vpi_marl.") if info.ispkg
    }
    placed = set(MODULES) | set(RENDERED) | packages  # a module needing an extra is rendered
    missing = sorted(name for name in found - placed if not _internal(name))
    assert missing == [], "add them to a docs/api page or to INTERNAL"


def test_package_page_lists_all_of_dunder_all() -> None:
    page = (ROOT / "docs" / "api" / "package.md").read_text()
    missing = [
        name
        for name in vpi_marl.__all__
        if f"- {name}\n" not in page and name != "__version__" and name not in _PROTOCOLS
    ]
    assert missing == []


_PROTOCOLS = {
    "GapEstimator",
    "PedestrianDynamics",
    "PedestrianModel",
    "Predictor",
    "ScenarioSampler",
    "VehicleController",
    "VehicleDynamics",
}


@pytest.mark.parametrize("module_name", MODULES)
def test_every_public_object_has_a_docstring(module_name: str) -> None:
    assert _undocumented(module_name) == []


def test_the_walker_finds_missing_docstrings() -> None:
    module = types.ModuleType("fake", "A module.")
    exec(
        "class Documented:\n"
        "    'Doc.'\n"
        "    def method(self): pass\n"
        "    @property\n"
        "    def value(self): return 1\n"
        "    def _private(self): pass\n"
        "def bare(): pass\n"
        "def _hidden(): pass\n",
        module.__dict__,
    )
    for obj in vars(module).values():
        if inspect.isclass(obj) or inspect.isfunction(obj):
            obj.__module__ = "fake"
    assert _undocumented_in(module) == [
        "fake.Documented.method",
        "fake.Documented.value",
        "fake.bare",
    ]
