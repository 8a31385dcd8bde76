"""Trained policies: the checkpoint format, its loader and the layers a policy drives.

A checkpoint is one file written with ``torch.save`` and read back with
``torch.load(weights_only=True)``: plain dicts, lists, strings, numbers and tensors, no
pickled classes, so evaluating needs torch (the ``rl`` extra) but not TorchRL, and a
file from elsewhere cannot run code when loaded. Its layout (:data:`FORMAT`, version
:data:`VERSION`)::

    {
      "format": "vpi_marl.policy", "version": 2,  # 1 when no policy has features
      "env": {...},        # the crossing_v0.parallel_env keyword arguments of training
      "training": {...},   # free-form: algorithm, frames, seed, command line, ...
      "policies": {
        "vehicle": {       # and/or "pedestrian" (or a crowd's: "crowd_vehicle", ...)
          "observation_size": 11, "action_size": 1,
          "features": ["time_to_obstruction"],   # optional, FEATURES' names
          "obs_loc": tensor(12), "obs_scale": tensor(12),
          "activation": "tanh",
          "layers": [{"weight": tensor(out, in), "bias": tensor(out)}, ...],
          "action_low": tensor(1), "action_high": tensor(1),
        },
      },
    }

The network's input is the observation followed by the derived ``features`` of it
(:data:`FEATURES`, none by default; version 1 files have none and a checkpoint without
them is written as version 1). It maps the normalised
input ``(input - obs_loc) / obs_scale`` through
the linear layers (``activation`` between them) to ``2 * action_size`` outputs, the
location and the pre-softplus scale of a tanh-squashed Gaussian (TorchRL's
``NormalParamExtractor`` + ``TanhNormal``). The deterministic action is the squashed
location, ``mid + half * tanh(loc)`` with ``mid, half`` the centre and half-width of
``[action_low, action_high]``; that is what :class:`Policy` computes, in numpy
(float32), so a worker process needs no torch threads to run it.
"""

from __future__ import annotations

import json
import numbers
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vpi_marl.batched.state import PedestrianPercepts, VehiclePercepts
from vpi_marl.crowd.observations import PEDESTRIAN_OBS as CROWD_PEDESTRIAN_OBS
from vpi_marl.crowd.observations import VEHICLE_OBS as CROWD_VEHICLE_OBS
from vpi_marl.hookspecs import Register, hookimpl
from vpi_marl.layers.learned import BatchedVelocityFollowing, VelocityFollowingPedestrian
from vpi_marl.observations import PEDESTRIAN_SIZE, VEHICLE_SIZE, Observer, as_rows
from vpi_marl.params import Params
from vpi_marl.percepts import PedestrianPercept, VehiclePercept
from vpi_marl.settings import REQUIRED, Settings, setting

FORMAT = "vpi_marl.policy"
VERSION = 2
#: The versions this vpi_marl reads: 1 is version 2 without ``features``, and a
#: checkpoint without features is written as version 1, so older readers take it.
READABLE_VERSIONS = (1, 2)


def _version(policies: Mapping[str, Mapping[str, Any]]) -> int:
    """The version a checkpoint of ``policies`` is written as: 1 unless one has features."""
    return VERSION if any(entry.get("features") for entry in policies.values()) else 1


#: A checkpoint whose name ends so is a numpy archive (read and written without torch).
NUMPY_SUFFIX = ".npz"
#: The observation and action sizes of each role (see :mod:`vpi_marl.crossing_v0`).
ROLE_SIZES: dict[str, tuple[int, int]] = {
    "pedestrian": (PEDESTRIAN_SIZE, 2),
    "vehicle": (VEHICLE_SIZE, 1),
    # policies trained in crowds (examples/train_crowd_torchrl.py; crowd_crossing_v0's
    # observations): each drives its role's layer crowd_policy (vpi_marl.crowd.policy)
    "crowd_pedestrian": (CROWD_PEDESTRIAN_OBS, 2),
    "crowd_vehicle": (CROWD_VEHICLE_OBS, 1),
}
ACTIVATIONS: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "tanh": np.tanh,
    "relu": lambda x: np.maximum(x, 0.0),
}

#: The time to the obstruction of a vehicle that nothing obstructs, and its cap [s].
OBSTRUCTION_TIME_CAP = 20.0
#: The speed below which the time to the obstruction is taken at this speed [m/s].
OBSTRUCTION_TIME_MIN_SPEED = 0.5


def time_to_obstruction(observation: Any) -> Any:
    """The vehicle's time to reach its first predicted obstruction at its speed [s].

    ``(target - front) / max(v, 0.5 m/s)`` from the observation's columns 10 and 1,
    clipped to [0, 20] s; 20 s when nothing obstructs (column 8 is 0). The ratio a
    small tanh network approximates poorly from its two normalised inputs; it tells a
    pedestrian 1 s ahead of the vehicle from one 10 s ahead (docs/training.md). Takes a
    numpy array or a torch tensor ``(..., 11)`` and returns ``(..., 1)`` of the same kind.
    """
    hit = observation[..., 8:9]
    speed = observation[..., 1:2].clip(min=OBSTRUCTION_TIME_MIN_SPEED)
    time = (observation[..., 10:11] / speed).clip(min=0.0, max=OBSTRUCTION_TIME_CAP)
    return hit * time + (1.0 - hit) * OBSTRUCTION_TIME_CAP


#: Derived inputs a policy may append to its role's observation, by role and name: each
#: maps ``(..., observation_size)`` to ``(..., 1)``, numpy or torch alike.
FEATURES: dict[str, dict[str, Callable[[Any], Any]]] = {
    "pedestrian": {},
    "vehicle": {"time_to_obstruction": time_to_obstruction},
    "crowd_pedestrian": {},
    "crowd_vehicle": {},
}


def with_features(observations: Any, role: str, features: Sequence[str]) -> Any:
    """``observations`` ``(..., n)`` followed by the ``features`` of ``role``.

    A numpy array (float32 with features) or a torch tensor alike; unchanged without
    features.
    """
    if not features:
        return observations
    columns = [FEATURES[role][name](observations) for name in features]
    if isinstance(observations, np.ndarray):
        return np.concatenate([observations, *columns], axis=-1, dtype=np.float32)
    return _torch().cat([observations, *columns], dim=-1)


def check_features(names: Sequence[str], role: str) -> tuple[str, ...]:
    """``names`` as a tuple if each is one of ``role``'s :data:`FEATURES`, at most once.

    Raises:
        ValueError: naming the first unknown or repeated name and the allowed ones.
    """
    allowed = list(FEATURES[role])
    for name in names:
        if name not in allowed:
            raise ValueError(f"feature {name!r} is not one of {allowed} for the {role}")
    if len(set(names)) != len(names):
        raise ValueError(f"features = {list(names)}: each name at most once")
    return tuple(names)


def _torch() -> Any:
    try:
        import torch
    except ImportError as error:
        raise ValueError("policy checkpoints need torch: pip install 'vpi-marl[rl]'") from error
    return torch


def _numpy(value: Any) -> np.ndarray:
    """A float32 copy of a tensor or array-like."""
    if hasattr(value, "detach"):
        value = value.detach().cpu().numpy()
    return np.asarray(value, dtype=np.float32)


def _numbers(value: Any, name: str) -> np.ndarray:
    """``value`` as a float32 array (ValueError naming ``name`` if it is not numbers)."""
    try:
        return _numpy(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected numbers, got {value!r:.60}") from None


def _array(value: Any, name: str, shape: tuple[int, ...]) -> np.ndarray:
    """``value`` as a finite float32 array of ``shape`` (ValueError naming ``name``)."""
    array = _numbers(value, name)
    if array.shape != shape:
        raise ValueError(f"{name}: expected finite values of shape {shape}, got {array.shape}")
    if not np.isfinite(array).all():
        raise ValueError(f"{name}: expected finite values of shape {shape}, got NaN or infinity")
    return array


def _size(data: Mapping[str, Any], key: str, where: str) -> int:
    """The integer ``data[key]`` (KeyError if missing, ValueError naming it otherwise).

    A whole number of any numeric type is taken (``11``, ``11.0``, a 0-d tensor).
    """
    value = data[key]
    number = value.item() if hasattr(value, "item") else value
    if isinstance(number, bool) or not isinstance(number, numbers.Real):
        raise ValueError(f"{where}: {key} = {value!r}: expected an integer")
    whole = float(number)
    if not whole.is_integer():
        raise ValueError(f"{where}: {key} = {value!r}: expected an integer")
    return int(whole)


def _features(value: Any, role: str, where: str) -> tuple[str, ...]:
    """A checkpoint entry's ``features``: names of :data:`FEATURES` (ValueError otherwise)."""
    if isinstance(value, str) or not isinstance(value, Sequence):
        raise ValueError(f"{where}: features = {value!r:.60}: expected a list of names")
    try:
        return check_features([str(name) for name in value], role)
    except ValueError as error:
        raise ValueError(f"{where}: {error}") from None


@dataclass(frozen=True, eq=False)
class Policy:
    """A role's deterministic policy: observation -> action, in numpy."""

    role: str
    obs_loc: np.ndarray
    obs_scale: np.ndarray
    layers: tuple[tuple[np.ndarray, np.ndarray], ...]
    activation: str
    action_low: np.ndarray
    action_high: np.ndarray
    features: tuple[str, ...] = ()
    _layers: tuple[tuple[np.ndarray, np.ndarray], ...] = field(init=False, repr=False)
    _mid: np.ndarray = field(init=False, repr=False)
    _half: np.ndarray = field(init=False, repr=False)

    @classmethod
    def from_dict(cls, role: str, data: Mapping[str, Any], source: str = "policy") -> Policy:
        """Validate and convert one entry of a checkpoint's ``policies``.

        Raises:
            ValueError: naming the entry, for an unknown role or activation, missing keys,
                or arrays of the wrong shape.
        """
        if role not in ROLE_SIZES:
            raise ValueError(f"{source}: role {role!r} is not one of {list(ROLE_SIZES)}")
        obs_size, act_size = ROLE_SIZES[role]
        where = f"{source}, {role}"
        try:
            sizes = (_size(data, "observation_size", where), _size(data, "action_size", where))
            if sizes != (obs_size, act_size):
                raise ValueError(
                    f"{where}: observation/action size {sizes[0]}/{sizes[1]}, expected "
                    f"{obs_size}/{act_size}"
                )
            activation = str(data["activation"])
            if not isinstance(data["layers"], Sequence) or isinstance(data["layers"], str):
                raise ValueError(f"{where}: layers = {data['layers']!r:.60}: expected a list")
            raw_layers = list(data["layers"])
            features = _features(data.get("features", ()), role, where)
            width = obs_size + len(features)
            loc = _array(data["obs_loc"], f"{where}: obs_loc", (width,))
            scale = _array(data["obs_scale"], f"{where}: obs_scale", (width,))
            low = _array(data["action_low"], f"{where}: action_low", (act_size,))
            high = _array(data["action_high"], f"{where}: action_high", (act_size,))
        except KeyError as error:
            raise ValueError(f"{where}: missing key {error}") from error
        if activation not in ACTIVATIONS:
            raise ValueError(f"{where}: activation {activation!r} not in {list(ACTIVATIONS)}")
        if not (scale > 0.0).all() or not (high > low).all():
            raise ValueError(f"{where}: obs_scale must be > 0 and action_high > action_low")
        if not raw_layers:
            raise ValueError(f"{where}: no layers")
        layers = []
        for index, layer in enumerate(raw_layers):
            name = f"{where}: layer {index}"
            try:
                out = _numbers(layer["weight"], f"{name} weight").shape[0]
                weight = _array(layer["weight"], f"{name} weight", (out, width))
                bias = _array(layer["bias"], f"{name} bias", (out,))
            except (KeyError, IndexError, TypeError) as error:
                raise ValueError(f"{name}: expected {{'weight', 'bias'}} arrays") from error
            layers.append((weight, bias))
            width = out
        if width != 2 * act_size:
            raise ValueError(f"{where}: {width} outputs in the last layer, expected {2 * act_size}")
        return cls(role, loc, scale, tuple(layers), activation, low, high, features)

    def __post_init__(self) -> None:
        # Per-step work kept small: the normalisation folded into the first layer
        # (W (x - loc) / scale + b = (W / scale) x + (b - W (loc / scale))).
        weight, bias = self.layers[0]
        first = (weight / self.obs_scale, bias - weight @ (self.obs_loc / self.obs_scale))
        object.__setattr__(self, "_layers", (first, *self.layers[1:]))
        object.__setattr__(self, "_mid", 0.5 * (self.action_high + self.action_low))
        object.__setattr__(self, "_half", 0.5 * (self.action_high - self.action_low))

    def act(self, observation: Sequence[float]) -> list[float]:
        """The deterministic action for one observation (as the env expects it)."""
        action: list[float] = self.act_batch(np.asarray(observation, dtype=np.float32)).tolist()
        return action

    def act_batch(self, observations: np.ndarray) -> np.ndarray:
        """The deterministic actions for ``(..., obs_size)`` observations: ``(..., act_size)``.

        The :attr:`features` are appended to each observation first.
        Each row's products are summed in the same order whatever the batch
        (``np.einsum`` without BLAS), so a row's action does not depend on the others.
        """
        x = with_features(np.asarray(observations, dtype=np.float32), self.role, self.features)
        activation = ACTIVATIONS[self.activation]
        for weight, bias in self._layers[:-1]:
            x = activation(np.einsum("...i,oi->...o", x, weight) + bias)
        weight, bias = self._layers[-1]
        loc = (np.einsum("...i,oi->...o", x, weight) + bias)[..., : self._mid.shape[0]]
        action: np.ndarray = self._mid + self._half * np.tanh(loc)
        return action


@dataclass(frozen=True)
class Checkpoint:
    """A loaded checkpoint: the policies by role, the env arguments, the training notes."""

    path: Path
    policies: dict[str, Policy]
    env: dict[str, Any]
    training: dict[str, Any]

    def policy(self, role: str) -> Policy:
        """The policy of ``role``.

        Raises:
            ValueError: if the checkpoint holds no policy for ``role``.
        """
        if role not in self.policies:
            raise ValueError(
                f"{self.path} holds no {role} policy (it holds: {sorted(self.policies)})"
            )
        return self.policies[role]


def save_checkpoint(
    path: str | Path,
    policies: Mapping[str, Mapping[str, Any]],
    env: Mapping[str, Any],
    training: Mapping[str, Any] | None = None,
) -> Path:
    """Write a checkpoint (the layout in the module docstring); returns its path.

    ``policies`` maps a role to its entry (tensors or arrays). Each entry is validated
    first, so a file that is written can be loaded.

    Raises:
        ValueError: for an invalid entry, or if torch is not installed.
    """
    for role, entry in policies.items():
        Policy.from_dict(role, entry, source="save_checkpoint")
    out = Path(path)
    if out.suffix == NUMPY_SUFFIX:
        return _save_numpy(out, policies, env, training)
    torch = _torch()

    def tensor(value: Any) -> Any:
        return torch.from_numpy(_numpy(value))

    data = {
        "format": FORMAT,
        "version": _version(policies),
        "env": dict(env),
        "training": dict(training or {}),
        "policies": {
            role: {
                "observation_size": int(entry["observation_size"]),
                "action_size": int(entry["action_size"]),
                "features": [str(name) for name in entry.get("features", ())],
                "obs_loc": tensor(entry["obs_loc"]),
                "obs_scale": tensor(entry["obs_scale"]),
                "activation": str(entry["activation"]),
                "layers": [
                    {"weight": tensor(layer["weight"]), "bias": tensor(layer["bias"])}
                    for layer in entry["layers"]
                ],
                "action_low": tensor(entry["action_low"]),
                "action_high": tensor(entry["action_high"]),
            }
            for role, entry in policies.items()
        },
    }
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    temporary = out.with_name(out.name + ".tmp")
    torch.save(data, temporary)
    temporary.replace(out)  # a reader never sees half a file
    return out


def _save_numpy(
    out: Path,
    policies: Mapping[str, Mapping[str, Any]],
    env: Mapping[str, Any],
    training: Mapping[str, Any] | None,
) -> Path:
    """The checkpoint as a numpy ``.npz``: the arrays by path, the rest as JSON."""
    arrays: dict[str, np.ndarray] = {}
    layout: dict[str, Any] = {}
    for role, entry in policies.items():
        for key in ("obs_loc", "obs_scale", "action_low", "action_high"):
            arrays[f"{role}/{key}"] = _numpy(entry[key])
        for index, layer in enumerate(entry["layers"]):
            arrays[f"{role}/layers/{index}/weight"] = _numpy(layer["weight"])
            arrays[f"{role}/layers/{index}/bias"] = _numpy(layer["bias"])
        layout[role] = {
            "observation_size": int(entry["observation_size"]),
            "action_size": int(entry["action_size"]),
            "features": [str(name) for name in entry.get("features", ())],
            "activation": str(entry["activation"]),
            "layers": len(entry["layers"]),
        }
    header = {
        "format": FORMAT,
        "version": _version(policies),
        "env": dict(env),
        "training": dict(training or {}),
        "policies": layout,
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    temporary = out.with_name(out.name + ".tmp.npz")
    arrays["header"] = np.array(json.dumps(header))
    np.savez_compressed(temporary, **arrays)  # type: ignore[arg-type]
    temporary.replace(out)  # a reader never sees half a file
    return out


def _load_numpy(source: Path) -> dict[str, Any]:
    """A ``.npz`` checkpoint as the dict :func:`load_checkpoint` validates."""
    try:
        with np.load(source, allow_pickle=False) as archive:
            header = json.loads(str(archive["header"]))
            arrays = {name: archive[name] for name in archive.files if name != "header"}
        policies = {
            role: {
                **{key: layout[key] for key in ("observation_size", "action_size", "activation")},
                "features": layout.get("features", []),
                **{
                    key: arrays[f"{role}/{key}"]
                    for key in ("obs_loc", "obs_scale", "action_low", "action_high")
                },
                "layers": [
                    {
                        "weight": arrays[f"{role}/layers/{index}/weight"],
                        "bias": arrays[f"{role}/layers/{index}/bias"],
                    }
                    for index in range(int(layout["layers"]))
                ],
            }
            for role, layout in dict(header.get("policies", {})).items()
        }
    except (OSError, ValueError, KeyError, TypeError) as error:
        raise ValueError(f"policy checkpoint {str(source)!r}: not readable ({error})") from error
    return {**header, "policies": policies}


def load_checkpoint(path: str | Path) -> Checkpoint:
    """Read and validate a checkpoint written by :func:`save_checkpoint`.

    Raises:
        ValueError: if the file is missing, not a checkpoint, of another version, or
            holds an invalid policy; or if torch is not installed.
    """
    source = Path(path)
    if not source.is_file():
        raise ValueError(f"policy checkpoint {str(source)!r}: no such file")
    if source.suffix == NUMPY_SUFFIX:
        data = _load_numpy(source)
    else:
        torch = _torch()
        try:
            data = torch.load(source, map_location="cpu", weights_only=True)
        except Exception as error:  # torch raises many types for a file it cannot read
            raise ValueError(
                f"policy checkpoint {str(source)!r}: not readable ({error})"
            ) from error
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise ValueError(f"policy checkpoint {str(source)!r}: not a {FORMAT} file")
    if data.get("version") not in READABLE_VERSIONS:
        raise ValueError(
            f"policy checkpoint {str(source)!r}: version {data.get('version')!r}, "
            f"this vpi_marl reads versions {', '.join(map(str, READABLE_VERSIONS))}"
        )
    policies = {
        str(role): Policy.from_dict(str(role), entry, source=str(source))
        for role, entry in dict(data.get("policies", {})).items()
    }
    if data["version"] == 1 and any(policy.features for policy in policies.values()):
        raise ValueError(
            f"policy checkpoint {str(source)!r}: version 1 has no features (version 2 does)"
        )
    if not policies:
        raise ValueError(f"policy checkpoint {str(source)!r}: holds no policy")
    return Checkpoint(source, policies, dict(data.get("env", {})), dict(data.get("training", {})))


#: (path, role) -> ((modification time, size), the policy loaded from that version).
_loaded: dict[tuple[str, str], tuple[tuple[int, int], Policy]] = {}


def load_policy(path: str | Path, role: str) -> Policy:
    """The ``role`` policy of the checkpoint at ``path``, loaded once per process and file.

    A checkpoint written again at the same path (another modification time or size) is
    loaded again.

    Raises:
        ValueError: as :func:`load_checkpoint`, or if it holds no ``role`` policy.
    """
    source = Path(path).resolve()
    try:
        stat = source.stat()
    except OSError:
        return load_checkpoint(path).policy(role)  # raises, naming the missing file
    key, version = (str(source), role), (stat.st_mtime_ns, stat.st_size)
    if key not in _loaded or _loaded[key][0] != version:
        _loaded[key] = (version, load_checkpoint(path).policy(role))
    return _loaded[key][1]


@dataclass(frozen=True)
class PolicySettings(Settings):
    """Which trained policy drives the layer."""

    checkpoint: str = setting(
        REQUIRED, "-", "path of the policy checkpoint (vpi_marl's format, written by training)"
    )


#: The trained policies shipped with the package (numpy archives, docs/training.md):
#: each role's is the default checkpoint of its ``ppo`` layer.
TRAINED = Path(__file__).parent / "trained"
SHIPPED_CHECKPOINTS: dict[str, Path] = {
    "vehicle": TRAINED / "ppo_vehicle.npz",
    "pedestrian": TRAINED / "ppo_pedestrian.npz",
}


@dataclass(frozen=True)
class ShippedVehicleSettings(PolicySettings):
    """The vehicle's ``ppo`` layer: the shipped policy unless ``checkpoint`` names another."""

    checkpoint: str = setting(
        str(SHIPPED_CHECKPOINTS["vehicle"]), "-", "path of the policy checkpoint"
    )


@dataclass(frozen=True)
class ShippedPedestrianSettings(PolicySettings):
    """The pedestrian's ``ppo`` layer: the shipped policy unless ``checkpoint`` names another."""

    checkpoint: str = setting(
        str(SHIPPED_CHECKPOINTS["pedestrian"]), "-", "path of the policy checkpoint"
    )


def _policy(settings: PolicySettings, role: str) -> Policy:
    return load_policy(settings.checkpoint, role)


class PolicyVehicle:
    """A vehicle controller driven by a trained policy (its deterministic action)."""

    def __init__(self, params: Params, settings: PolicySettings) -> None:
        self.policy = _policy(settings, "vehicle")
        self.observer = Observer(params)

    def reset(self, percept: VehiclePercept) -> None:
        """Nothing to reset: the policy is memoryless."""

    def command(self, percept: VehiclePercept) -> float:
        """The policy's command u [m/s^2] for the vehicle's observation now."""
        return self.policy.act(self.observer.vehicle(percept))[0]

    def batched(self, num_envs: int) -> BatchedPolicyVehicle:
        """The batched form: the same policy on every episode's observation."""
        return BatchedPolicyVehicle(self, num_envs)


class BatchedPolicyVehicle:
    """:class:`PolicyVehicle` for B episodes."""

    def __init__(self, layer: PolicyVehicle, num_envs: int) -> None:
        self.layer, self.num_envs = layer, num_envs

    def reset(self, rows: np.ndarray, percept: VehiclePercepts) -> None:
        """Nothing to reset: the policy is memoryless."""

    def command(self, percept: VehiclePercepts) -> np.ndarray:
        """Each episode's command u [m/s^2], ``(B, 1)``."""
        observations = as_rows(self.layer.observer.vehicles(percept), self.num_envs)
        return self.layer.policy.act_batch(observations)[:, :1].astype(float)


class PolicyPedestrian(VelocityFollowingPedestrian):
    """A pedestrian driven by a trained policy: its desired velocity, as in training."""

    def __init__(self, params: Params, settings: PolicySettings) -> None:
        super().__init__(params)
        self.policy = _policy(settings, "pedestrian")
        self.observer = Observer(params)

    def force(self, percept: PedestrianPercept) -> tuple[float, float]:
        """Take the policy's desired velocity for the observation now, then follow it."""
        self.vx_cmd, self.vy_cmd = self.policy.act(self.observer.pedestrian(percept))
        return super().force(percept)

    def batched(self, num_envs: int) -> BatchedPolicyPedestrian:
        """The batched form: the same policy on every episode's observation."""
        return BatchedPolicyPedestrian(self, num_envs)


class BatchedPolicyPedestrian(BatchedVelocityFollowing):
    """:class:`PolicyPedestrian` for B episodes."""

    def __init__(self, layer: PolicyPedestrian, num_envs: int) -> None:
        super().__init__(layer, num_envs)
        self.policy_layer, self.num_envs = layer, num_envs

    def force(self, percept: PedestrianPercepts) -> tuple[np.ndarray, np.ndarray]:
        """Take each episode's desired velocity from the policy, then follow it."""
        observations = as_rows(self.policy_layer.observer.pedestrian(percept), self.num_envs)
        commands = self.policy_layer.policy.act_batch(observations).astype(float)
        self.vx_cmd, self.vy_cmd = commands[:, :1], commands[:, 1:2]
        return super().force(percept)


def policy_spec(checkpoint: str | Path) -> dict[str, str]:
    """The layer spec of the trained policy at ``checkpoint``: ``{"type": "policy", ...}``."""
    return {"type": "policy", "checkpoint": str(checkpoint)}


@hookimpl
def register_pedestrian_models(register: Register) -> None:
    """Register ``policy`` and ``ppo``: a pedestrian driven by a trained policy.

    ``policy`` needs its ``checkpoint``; ``ppo``'s is the shipped one by default.
    """
    register("policy", PolicyPedestrian, settings=PolicySettings)
    register("ppo", PolicyPedestrian, settings=ShippedPedestrianSettings)


@hookimpl
def register_vehicle_controllers(register: Register) -> None:
    """Register ``policy`` and ``ppo``: a vehicle driven by a trained policy.

    ``policy`` needs its ``checkpoint``; ``ppo``'s is the shipped one by default.
    """
    register("policy", PolicyVehicle, settings=PolicySettings)
    register("ppo", PolicyVehicle, settings=ShippedVehicleSettings)
