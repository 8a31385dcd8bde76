"""The trained network in numpy: weights in an ``.npz`` file, inference without torch.

The file holds the layers ``w0, b0, w1, b1, ...`` of a tanh MLP (``h = tanh(h @ w + b)``
with ``w`` of shape ``(n_in, n_out)``, for every layer but the last, which is linear)
and the normalisation
``in_mean, in_std, out_mean, out_std`` it was trained with. On loading, the
normalisation is folded into the first and last layers, and the matrices are stored
transposed (``(n_out, n_in)``, as torch does: ``w @ h`` is the faster product for one
input vector), so a forward pass is only the matrix products.
"""

from __future__ import annotations

import functools
import re
from pathlib import Path

import numpy as np

#: Arrays every weights file holds besides the layers.
NORMALISATION = ("in_mean", "in_std", "out_mean", "out_std")
_LAYER = re.compile(r"[wb][0-9]+")


class MLP:
    """A tanh multi-layer perceptron with its input and output normalisation folded in.

    Attributes:
        weights: ``(n_out, n_in)`` matrices, first layer first.
        biases: the matching ``(n_out,)`` vectors.
    """

    def __init__(self, arrays: dict[str, np.ndarray]) -> None:
        """Build the network from the arrays of a weights file (see the module).

        Raises:
            ValueError: if an array is missing, the shapes do not chain, or a value is
                not finite.
        """
        indices = [int(name[1:]) for name in arrays if _LAYER.fullmatch(name)]
        n_layers = max(indices, default=-1) + 1
        missing = [
            name
            for name in (*NORMALISATION, *(f"{p}{i}" for i in range(n_layers) for p in "wb"))
            if name not in arrays
        ]
        if n_layers == 0 or missing:
            raise ValueError(f"missing arrays {missing or ['w0', 'b0']}")
        weights = [np.array(arrays[f"w{i}"], dtype=float) for i in range(n_layers)]
        biases = [np.array(arrays[f"b{i}"], dtype=float) for i in range(n_layers)]
        in_mean, in_std, out_mean, out_std = (
            np.asarray(arrays[name], dtype=float) for name in NORMALISATION
        )
        for i, (w, b) in enumerate(zip(weights, biases, strict=True)):
            previous = in_mean.shape[0] if i == 0 else weights[i - 1].shape[1]
            if w.ndim != 2 or w.shape[0] != previous or b.shape != (w.shape[1],):
                raise ValueError(
                    f"layer {i} has w{i} {w.shape} and b{i} {b.shape}, "
                    f"expected ({previous}, n) and (n,)"
                )
        n_out = biases[-1].shape
        if in_std.shape != in_mean.shape or out_mean.shape != n_out or out_std.shape != n_out:
            raise ValueError("normalisation shapes do not match the layers")
        if not all(np.isfinite(a).all() for a in (*weights, *biases, in_mean, out_mean)) or (
            (in_std <= 0).any() or (out_std <= 0).any()
        ):
            raise ValueError("non-finite values or a standard deviation <= 0")
        # (x - m) / s @ w + b  ==  x @ (w / s[:, None]) + (b - (m / s) @ w)
        weights[0], biases[0] = (
            weights[0] / in_std[:, np.newaxis],
            biases[0] - (in_mean / in_std) @ weights[0],
        )
        # (h @ w + b) * s + m  ==  h @ (w * s) + (b * s + m)
        weights[-1], biases[-1] = weights[-1] * out_std, biases[-1] * out_std + out_mean
        self.weights = [np.ascontiguousarray(w.T) for w in weights]
        self.biases = biases
        self._hidden = list(zip(self.weights[:-1], self.biases[:-1], strict=True))
        self._w_out, self._b_out = self.weights[-1], self.biases[-1]

    @property
    def n_inputs(self) -> int:
        """Length of an input vector."""
        return int(self.weights[0].shape[1])

    @property
    def n_outputs(self) -> int:
        """Length of an output vector."""
        return int(self.weights[-1].shape[0])

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """The outputs for inputs ``x`` (``(n_inputs,)`` or ``(n, n_inputs)``), a new array."""
        if x.ndim == 1:  # the per-step path: matrix-vector products, no transposes
            h = x
            for w, b in self._hidden:
                h = w @ h
                h += b
                np.tanh(h, out=h)
            out: np.ndarray = self._w_out @ h
        else:
            h = x
            for w, b in self._hidden:
                h = h @ w.T
                h += b
                np.tanh(h, out=h)
            out = h @ self._w_out.T
        out += self._b_out
        return out


@functools.lru_cache(maxsize=8)
def load(path: Path) -> MLP:
    """The network in the ``.npz`` file ``path``, read once per process and path.

    Raises:
        OSError: if the file cannot be read (FileNotFoundError if there is none).
        ValueError: if it is not an ``.npz`` file of arrays, or does not hold a valid
            network (see :class:`MLP`).
    """
    with np.load(path, allow_pickle=False) as data:
        return MLP({name: data[name] for name in data.files})


def save(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Write ``arrays`` (layers and normalisation, see the module) to ``path`` as float32.

    Raises:
        ValueError: if they do not form a valid network.
    """
    MLP(arrays)
    as_float32 = {k: np.asarray(v, dtype=np.float32) for k, v in arrays.items()}
    # numpy's stubs read ``**kwds`` as possibly setting ``allow_pickle``.
    np.savez_compressed(path, **as_float32)  # type: ignore[arg-type]
