"""The integer grid: the box space that carries ``nvec`` and the maps between integers and [-1, 1].

An integer action dimension ``k`` takes one of ``n_k`` values ``a_k in {0, ..., n_k - 1}``. SAC's actor and critic
see it as one number on the endpoint grid of [-1, 1]::

    x_k = 2 * a_k / (n_k - 1) - 1        (a_k = 0 -> -1, a_k = n_k - 1 -> +1)

evaluated as ``2 * (a_k / (n_k - 1)) - 1``, the order of operations of SB3's ``scale_action``, so that the value
the sampler produces and the value SB3 stores in the replay buffer are the same float, bit for bit.
"""

from collections.abc import Sequence
from typing import Any, TypeVar

import numpy as np
from gymnasium import spaces

ArrayLike = TypeVar("ArrayLike")


def check_nvec(nvec: Sequence[int] | np.ndarray) -> np.ndarray:
    """
    Validate the number of integers of each action dimension.

    :param nvec: ``[n_1, ..., n_K]``, each an integer >= 2.
    :return: ``nvec`` as a 1-D ``int64`` array.
    :raises ValueError: empty, not 1-D, not whole numbers, or some ``n_k < 2``.
    """
    array = np.asarray(nvec)
    if array.ndim != 1 or array.size == 0:
        raise ValueError(f"nvec must be a non-empty 1-D sequence of integers, got {nvec!r}")
    if not np.issubdtype(array.dtype, np.number) or not np.all(np.isfinite(array)) or np.any(array != np.round(array)):
        raise ValueError(f"nvec must hold whole numbers, got {nvec!r}")
    if np.any(array < 2):
        raise ValueError(f"every action dimension needs at least 2 integers (n >= 2), got nvec={array.tolist()}")
    return array.astype(np.int64)


def check_finite_box(space: spaces.Box) -> None:
    """
    :raises ValueError: the Box has an infinite bound, so it has no endpoint grid
    """
    if not (np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))):
        raise ValueError(f"a Box with infinite bounds cannot be discretized: {space}")


def check_finite(values: Any, what: str) -> None:
    """
    :param values: an array, a tensor, or a dict of them (a ``Dict`` observation)
    :param what: what they are, for the message (``"observation"``, ``"reward"``)
    :raises ValueError: some entry is NaN or infinite, naming ``what`` (and the key of a dict)
    """
    items = values.items() if isinstance(values, dict) else [(None, values)]
    for key, value in items:
        finite = value.isfinite().all() if hasattr(value, "isfinite") else np.isfinite(np.asarray(value)).all()
        if not bool(finite):
            name = what if key is None else f"{what}[{key!r}]"
            raise ValueError(f"the {name} has NaN or infinite entries: {value}")


def grid_value(a_int: ArrayLike, nvec: ArrayLike) -> ArrayLike:
    """
    Map integers to the endpoint grid of [-1, 1]: ``x = 2 * a / (n - 1) - 1``.

    Works on numpy arrays and torch tensors alike; pass floats of the dtype you want back.

    :param a_int: integers ``a_k``, shape ``(..., K)``
    :param nvec: ``n_k``, shape ``(K,)``
    :return: grid values, shape ``(..., K)``
    """
    return 2 * (a_int / (nvec - 1)) - 1  # type: ignore[operator]


def as_integers(values: np.ndarray, nvec: np.ndarray, what: str = "action") -> np.ndarray:
    """
    Read integers ``0 <= a_k < n_k`` from floats that must sit on them (up to float32 rounding).

    :param values: floats, shape ``(..., K)``
    :param nvec: ``n_k``, shape ``(K,)``
    :param what: the name used in the error message
    :return: ``int64`` array, same shape
    :raises ValueError: a value off the integer grid, out of range or not finite (never silently rounded)
    """
    values = np.asarray(values, dtype=np.float64)
    if values.shape[-1:] != nvec.shape:
        raise ValueError(f"{what} has shape {values.shape}, expected (..., {len(nvec)}) for nvec={nvec.tolist()}")
    a_int = np.rint(values)
    # float32 grid values x = 2 a / (n - 1) - 1 carry an error of about 6e-8 (n - 1) back on a: allow 4x that,
    # and never a quarter of the step between two integers or more (which would read 2.4 as 2)
    tolerance = np.minimum(0.25, np.maximum(1e-4, 2.5e-7 * (nvec - 1)))
    off_grid = ~np.isfinite(values) | (np.abs(values - a_int) > tolerance) | (a_int < 0) | (a_int > nvec - 1)
    if np.any(off_grid):
        raise ValueError(
            f"{what} {values.tolist()} is not on the integer grid {{0, ..., n_k - 1}} for nvec={nvec.tolist()}"
        )
    return a_int.astype(np.int64)


def grid_index(x: np.ndarray, nvec: np.ndarray) -> np.ndarray:
    """
    Inverse of :func:`grid_value` for numpy arrays, with the checks of :func:`as_integers`.

    :param x: grid values in [-1, 1], shape ``(..., K)``
    :param nvec: ``n_k``, shape ``(K,)``
    :return: integers ``a_k``, ``int64``
    """
    x = np.asarray(x, dtype=np.float64)
    return as_integers((x + 1) / 2 * (nvec - 1), nvec, what="grid action")


class IntegerBox(spaces.Box):
    """
    A ``Box`` over ``[0, n_k - 1]`` per dimension that knows it holds integers.

    SB3's SAC only accepts ``Box`` action spaces; this one carries ``nvec`` so that
    :class:`~sb3_intsac.policies.IntegerSACPolicy` reads the grid from the space, and its
    :meth:`sample` draws uniformly on the integers, so stock SAC's warm-up actions are on the grid too.

    :param nvec: ``[n_1, ..., n_K]``, each >= 2
    :param seed: seed of the space's random generator
    """

    def __init__(self, nvec: Sequence[int] | np.ndarray, seed: int | np.random.Generator | None = None):
        self.nvec = check_nvec(nvec)
        super().__init__(low=0.0, high=(self.nvec - 1).astype(np.float32), dtype=np.float32, seed=seed)

    def sample(self, mask: Any = None, probability: Any = None) -> np.ndarray:
        """
        Draw one action uniformly on the integer grid.

        :return: integers as ``float32``, shape ``(K,)``
        """
        if mask is not None or probability is not None:
            raise NotImplementedError("IntegerBox.sample does not support masks or probabilities")
        return self.np_random.integers(0, self.nvec).astype(np.float32)

    def contains(self, x: Any) -> bool:
        """Whether ``x`` is in the box and every entry is a whole number."""
        return bool(super().contains(x) and np.all(np.asarray(x) == np.round(np.asarray(x))))

    def __repr__(self) -> str:
        return f"IntegerBox({self.nvec.tolist()})"

    def __eq__(self, other: Any) -> bool:
        return isinstance(other, IntegerBox) and np.array_equal(self.nvec, other.nvec)

    __hash__ = None  # type: ignore[assignment]
