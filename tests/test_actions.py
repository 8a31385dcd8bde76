"""An agent's action: its space, the checks, and the hand-over to its learned layers."""

import gymnasium
import numpy as np
import pytest

from vpi_marl.actions import AgentActions
from vpi_marl.layers.learned import LearnedPredictor, LearnedVehicle
from vpi_marl.params import make_params


def test_one_layer_takes_its_box():
    vehicle = LearnedVehicle(make_params())
    actions = AgentActions("vehicle", {"vehicle": vehicle})
    assert actions.space is vehicle.action_space
    actions.apply(np.array([2.0], np.float32))
    assert vehicle.u_cmd == 2.0
    actions.apply(50.0)  # a scalar for a (1,) space, clipped
    assert vehicle.u_cmd == 7.0


def test_several_layers_take_a_dict_checked_whole_before_any_is_applied():
    params = make_params()
    vehicle, predictor = LearnedVehicle(params), LearnedPredictor(params)
    actions = AgentActions("vehicle", {"vehicle": vehicle, "predictor": predictor})
    assert isinstance(actions.space, gymnasium.spaces.Dict)
    assert set(actions.space.spaces) == {"vehicle", "predictor"}
    with pytest.raises(ValueError, match=r"'vehicle\.predictor' has shape \(2,\)"):
        actions.apply({"vehicle": [1.0], "predictor": [0.0, 0.0]})
    assert vehicle.u_cmd == 0.0  # nothing applied: the predictor's part was wrong
    sample = actions.space.sample()
    actions.apply(sample)
    assert vehicle.u_cmd == pytest.approx(float(sample["vehicle"][0]))
    assert np.allclose(predictor.offsets, sample["predictor"])


def test_an_agent_needs_a_layer_that_takes_actions():
    with pytest.raises(ValueError, match="agent 'vehicle' has no layer that takes actions"):
        AgentActions("vehicle", {})


class _WithSpace(LearnedVehicle):
    def __init__(self, params, space):
        super().__init__(params)
        self.action_space = space


@pytest.mark.parametrize(
    ("space", "message"),
    [
        (gymnasium.spaces.Discrete(3), r"vehicle 'mine': action_space = Discrete\(3\): expected"),
        (
            gymnasium.spaces.Box(-np.inf, np.inf, (1,)),
            r"vehicle 'mine': action_space = Box\(-inf, inf, \(1,\), float32\) has infinite",
        ),
    ],
)
def test_a_layers_action_space_must_be_a_box_with_finite_bounds(space, message):
    layer = _WithSpace(make_params(), space)
    with pytest.raises(ValueError, match=message):
        AgentActions("vehicle", {"vehicle": layer}, {"vehicle": "mine"})


def test_a_wrong_action_for_a_large_box_describes_the_space_in_a_few_words():
    predictor = LearnedPredictor(make_params())
    actions = AgentActions("vehicle", {"predictor": predictor})
    with pytest.raises(ValueError) as info:
        actions.apply(np.zeros(3))
    message = str(info.value)
    assert message.startswith("action for 'vehicle' has shape (3,); expected Box of shape (15, 4)")
    assert len(message) < 150
