"""The one table of layer kinds, and everything it drives."""

import argparse

import pytest

from vpi_marl import hookspecs, plugins, protocols, registry, testing
from vpi_marl.cli.common import add_layer_flags
from vpi_marl.kinds import (
    DEFAULT_LAYERS,
    KIND,
    KIND_NAMES,
    KINDS,
    ROLES,
    SETUP,
    STAGES,
    STEP_KINDS,
    WORLD,
)


def test_every_role_has_one_layer_per_stage():
    assert {(k.role, k.stage) for k in STEP_KINDS} == {(r, s) for r in ROLES for s in STAGES}
    assert len(STEP_KINDS) == len(ROLES) * len(STAGES)
    for role in ROLES:  # each role's stack in the table, perception first
        assert [k.stage for k in KINDS if k.role == role] == list(STAGES)


def test_the_world_set_up_is_the_one_kind_outside_the_stacks():
    assert [k.name for k in KINDS if k not in STEP_KINDS] == ["scenario"]
    assert (KIND["scenario"].role, KIND["scenario"].stage) == (WORLD, SETUP)
    assert KIND_NAMES[: len(STEP_KINDS)] == tuple(k.name for k in STEP_KINDS)


def test_the_table_names_real_protocols_defaults_and_checks():
    for kind in KINDS:
        assert getattr(protocols, kind.protocol.__name__) is kind.protocol
        assert registry.resolve(kind.name, kind.default).distribution == "vpi-marl"
        assert callable(getattr(testing, kind.check)), kind.check
        assert testing.CHECKS[kind.name] is getattr(testing, kind.check)
        assert kind.flag == "--" + kind.name.replace("_", "-")
    assert DEFAULT_LAYERS == {k.name: k.default for k in KINDS}
    assert list(KIND) == list(KIND_NAMES) == list(registry.LAYER_KINDS)


def test_the_hook_specifications_come_from_the_table():
    manager = plugins.get_plugin_manager()
    for kind in KINDS:
        spec = getattr(hookspecs.HookSpecs, kind.hook)
        assert spec.__name__ == kind.hook and kind.name in spec.__doc__
        assert getattr(manager.hook, kind.hook).spec is not None
    assert hookspecs.HOOK_OF_KIND == {k.name: k.hook for k in KINDS}


def test_the_command_line_flags_come_from_the_table():
    parser = argparse.ArgumentParser()
    add_layer_flags(parser)
    flags = {action.option_strings[0] for action in parser._actions if action.option_strings}
    assert flags >= {kind.flag for kind in KINDS} | {"--layer"}


@pytest.mark.parametrize("kind", KINDS, ids=lambda k: k.name)
def test_every_kind_is_a_keyword_of_the_runner_and_the_env(kind):
    from vpi_marl import crossing_v0, run_episode

    with pytest.raises(ValueError, match=rf"{kind.name} = 'no_such_layer' is not registered"):
        run_episode(**{kind.name: "no_such_layer"})
    with pytest.raises(ValueError, match=rf"{kind.name} = 'no_such_layer' is not registered"):
        crossing_v0.parallel_env(**{kind.name: "no_such_layer"})
