"""The layer contracts: the fast protocol test agrees with isinstance."""

import pytest

from vpi_marl import registry
from vpi_marl.kinds import KIND_NAMES
from vpi_marl.params import make_params
from vpi_marl.protocols import ActionDriven, EpisodeReporter, Stochastic, implements

OPTIONAL = (ActionDriven, EpisodeReporter, Stochastic)


class ActionSpaceOnly:
    action_space = None


class Everything:
    action_space = None

    def set_action(self, action):
        pass

    def episode_metrics(self):
        return {}

    def reseed(self, rng):
        pass


def _built_in_layers():
    params = make_params()
    for kind in KIND_NAMES:
        for name, entry in registry.layers()[kind].items():
            if not entry.required_settings:
                yield f"{kind}-{name}", entry.build(params)


LAYERS = list(_built_in_layers())


@pytest.mark.parametrize(("name", "layer"), LAYERS, ids=[name for name, _ in LAYERS])
@pytest.mark.parametrize("protocol", OPTIONAL, ids=lambda p: p.__name__)
def test_implements_agrees_with_isinstance_on_every_built_in_layer(name, layer, protocol):
    assert implements(layer, protocol) == isinstance(layer, protocol)


@pytest.mark.parametrize("protocol", OPTIONAL, ids=lambda p: p.__name__)
def test_implements_agrees_with_isinstance_on_partial_layers(protocol):
    for layer in (object(), ActionSpaceOnly(), Everything()):
        assert implements(layer, protocol) == isinstance(layer, protocol)
    assert implements(Everything(), protocol)
