"""The integer grid: the action spaces that carry ``nvec`` and the maps between integers and [-1, 1].

The spaces: :class:`IntegerBox` (integers only), :class:`MixedBox` (integers, then continuous dimensions) and
:class:`MixedLayout` (where each entry of a ``Tuple``/``Dict`` action space goes in the box). Whether an action
space mixes in continuous dimensions has one answer: ``isinstance(space, IntegerBox | MixedBox)`` and
``space.n_continuous > 0``.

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


def check_finite_box(space: spaces.Box, continuous: bool = False) -> None:
    """
    :param space: the Box
    :param continuous: whether it is the continuous part of a mixed action (mapped onto [-1, 1], not discretized),
        for the message
    :raises ValueError: the Box has an infinite bound, so it has no endpoint grid (nor an affine map onto
        [-1, 1]), or bounds so far apart that ``high - low`` overflows float32 (``Box(-3e38, 3e38)``): the actions
        mapped back would be infinite
    """
    use = "a continuous part of a mixed action cannot be mapped onto [-1, 1]" if continuous else "cannot be discretized"
    if not (np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))):
        raise ValueError(f"a Box with infinite bounds {use}: {space}")
    with np.errstate(over="ignore"):
        width = space.high.astype(np.float32) - space.low.astype(np.float32)
    if not np.all(np.isfinite(width)):
        raise ValueError(
            f"a Box whose bounds are so far apart that high - low overflows float32 {use}: {space}; "
            "give it the range its actions really take"
        )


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
    return 2 * (a_int / (nvec - 1)) - 1  # type: ignore[operator,return-value]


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
        raise ValueError(f"{what} {values.tolist()} is not on the integer grid {{0, ..., n_k - 1}} for nvec={nvec.tolist()}")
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
    :param categorical: the dimensions whose integers are unordered choices, as the env's own space says
        (a ``Discrete`` space's one dimension): the default of the policies' ``categorical`` (see
        :func:`resolve_categorical`); it does not change which actions the space holds, nor its equality
    """

    n_continuous = 0  # the one answer to "does this action space mix in continuous dimensions?" (MixedBox: > 0)

    def __init__(
        self,
        nvec: Sequence[int] | np.ndarray,
        seed: int | np.random.Generator | None = None,
        categorical: Sequence[int] = (),
    ):
        self.nvec = check_nvec(nvec)
        self.categorical = resolve_categorical(list(categorical), len(self.nvec))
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


class MixedBox(spaces.Box):
    """
    A ``Box`` whose first ``K_int`` dimensions hold integers ``0..n_k - 1`` and whose other ``K_cont`` are continuous.

    :param nvec: ``[n_1, ..., n_K_int]``, the number of integers of each integer dimension (each >= 2)
    :param low: lower bounds of the continuous dimensions, shape ``(K_cont,)``, finite
    :param high: upper bounds of the continuous dimensions, shape ``(K_cont,)``, finite
    :param seed: seed of the space's random generator
    """

    def __init__(
        self,
        nvec: Sequence[int] | np.ndarray,
        low: Sequence[float] | np.ndarray,
        high: Sequence[float] | np.ndarray,
        seed: int | np.random.Generator | None = None,
    ):
        self.nvec = check_nvec(nvec)
        continuous_low = np.asarray(low, dtype=np.float32).reshape(-1)
        continuous_high = np.asarray(high, dtype=np.float32).reshape(-1)
        if continuous_low.size == 0 or continuous_low.shape != continuous_high.shape:
            raise ValueError(f"MixedBox needs one low and one high per continuous dimension, got {low!r} and {high!r}")
        check_finite_box(spaces.Box(continuous_low, continuous_high, dtype=np.float32), continuous=True)
        if np.any(continuous_low >= continuous_high):
            raise ValueError(f"MixedBox needs low < high for every continuous dimension, got {low!r} and {high!r}")
        self.n_integer = len(self.nvec)
        self.n_continuous = continuous_low.size
        super().__init__(
            low=np.concatenate([np.zeros(self.n_integer, np.float32), continuous_low]),
            high=np.concatenate([(self.nvec - 1).astype(np.float32), continuous_high]),
            dtype=np.float32,
            seed=seed,
        )

    def sample(self, mask: Any = None, probability: Any = None) -> np.ndarray:
        """
        Integers uniform on their grid, continuous values uniform in ``[low, high]``.

        :return: shape ``(K_int + K_cont,)``, ``float32``
        """
        if mask is not None or probability is not None:
            raise NotImplementedError("MixedBox.sample does not support masks or probabilities")
        integers = self.np_random.integers(0, self.nvec)
        continuous = self.np_random.uniform(self.low[self.n_integer :], self.high[self.n_integer :])
        return np.concatenate([integers, continuous]).astype(np.float32)

    def contains(self, x: Any) -> bool:
        """Whether ``x`` is in the box and its integer dimensions hold whole numbers."""
        if not super().contains(x):
            return False
        integers = np.asarray(x)[: self.n_integer]
        return bool(np.all(integers == np.round(integers)))

    def __repr__(self) -> str:
        low, high = self.low[self.n_integer :].tolist(), self.high[self.n_integer :].tolist()
        return f"MixedBox(nvec={self.nvec.tolist()}, low={low}, high={high})"

    def __eq__(self, other: Any) -> bool:
        return (
            isinstance(other, MixedBox)
            and np.array_equal(self.nvec, other.nvec)
            and np.array_equal(self.low, other.low)
            and np.array_equal(self.high, other.high)
        )

    __hash__ = None  # type: ignore[assignment]


IntegerSpace = spaces.Discrete | spaces.MultiDiscrete | spaces.MultiBinary
MixedSpace = spaces.Tuple | spaces.Dict


def resolve_categorical(
    categorical: bool | Sequence[int] | None, n_integer: int, n_continuous: int = 0, default: Sequence[int] = ()
) -> tuple[int, ...]:
    """
    Which integer dimensions are categorical (unordered choices) rather than ordinal (ordered integers).

    An ordinal dimension gives the critic one number, its grid value (the paper's inner product); a categorical
    one gives it the one-hot of its integer (``n_k`` numbers).

    :param categorical: ``True`` (every integer dimension), ``False`` (none), the indices of the categorical
        dimensions, or ``None`` for ``default``
    :param n_integer: number of integer dimensions (they come first in the box)
    :param n_continuous: number of continuous dimensions after them (a mixed action space)
    :param default: the dimensions ``None`` means (what the env's own space says, :attr:`IntegerBox.categorical`)
    :return: the sorted indices, without repeats
    :raises ValueError: an index that is not a whole number, out of range, or that of a continuous dimension
    """
    if categorical is None:
        categorical = list(default)
    if isinstance(categorical, (bool, np.bool_)):
        return tuple(range(n_integer)) if categorical else ()
    if isinstance(categorical, (str, bytes)) or not isinstance(categorical, (Sequence, np.ndarray)):
        raise ValueError(f"categorical must be True, False or a list of integer dimensions, got {categorical!r}")
    indices = []
    for index in categorical:
        if isinstance(index, (bool, np.bool_)) or not isinstance(index, (int, np.integer)):
            raise ValueError(f"categorical dimension {index!r} is not a whole number (give dimension indices)")
        if n_integer <= index < n_integer + n_continuous:
            raise ValueError(
                f"categorical dimension {index} is a continuous dimension of the mixed action (the "
                f"integer dimensions are 0..{n_integer - 1})"
            )
        if not 0 <= index < n_integer:
            raise ValueError(
                f"categorical dimension {index} is out of range: the action has {n_integer} integer "
                f"dimensions (0..{n_integer - 1})"
            )
        indices.append(int(index))
    return tuple(sorted(set(indices)))


def mask_bounds(nvec: ArrayLike) -> np.ndarray:
    """
    Where each dimension's entries lie in a flat action mask (sb3-contrib's convention: one entry per integer of
    each dimension, dimension after dimension): dimension ``k`` is ``mask[..., bounds[k]:bounds[k + 1]]``, and
    integer ``a_k`` of it is entry ``bounds[k] + a_k``.

    :param nvec: integers per dimension, shape ``(K,)``
    :return: ``bounds``, shape ``(K + 1,)``, int64, from 0 to ``sum(nvec)``
    """
    return np.concatenate([[0], np.cumsum(np.asarray(nvec, dtype=np.int64))]).astype(np.int64)


def mask_blocks(mask: np.ndarray, nvec: ArrayLike) -> list[np.ndarray]:
    """
    A flat action mask split into its dimensions (views): ``mask_blocks(mask, nvec)[k]`` has shape
    ``(..., nvec[k])``, one entry per integer of dimension ``k`` (:func:`mask_bounds`).

    :param mask: shape ``(..., sum(nvec))``
    :param nvec: integers per dimension, shape ``(K,)``
    """
    bounds = mask_bounds(nvec)
    return [mask[..., bounds[k] : bounds[k + 1]] for k in range(len(bounds) - 1)]


def integer_box(space: spaces.Space) -> "IntegerBox":
    """
    The :class:`IntegerBox` SAC sees for a ``Discrete``, flat ``MultiDiscrete`` or flat ``MultiBinary`` space.

    A ``Discrete`` space is one unordered choice: its dimension is marked categorical
    (:attr:`IntegerBox.categorical`); ``MultiDiscrete`` dimensions (taps, grids, counts) and ``MultiBinary``
    switches (two values: ordinal and categorical are the same function class) stay ordinal.

    :raises TypeError: any other space
    """
    nvec, _ = integer_space_nvec(space)
    return IntegerBox(nvec, categorical=(0,) if isinstance(space, spaces.Discrete) else ())


def integer_space_nvec(space: spaces.Space) -> tuple[np.ndarray, np.ndarray]:
    """
    The grid of a ``Discrete``, flat ``MultiDiscrete`` or flat ``MultiBinary`` space (switches: ``n_k = 2``).

    :return: ``nvec`` and ``start`` (the space's value for integer 0), both 1-D ``int64``
    :raises TypeError: any other space
    """
    if isinstance(space, spaces.Discrete):
        return check_nvec([space.n]), np.array([space.start], dtype=np.int64)
    if isinstance(space, spaces.MultiBinary):
        if len(space.shape) != 1:
            raise TypeError(f"only flat (1-D) MultiBinary action spaces are supported, got shape {space.shape}")
        return np.full(space.shape, 2, dtype=np.int64), np.zeros(space.shape, dtype=np.int64)
    if isinstance(space, spaces.MultiDiscrete):
        if space.nvec.ndim != 1:
            raise TypeError(f"only flat (1-D) MultiDiscrete action spaces are supported, got nvec shape {space.nvec.shape}")
        return check_nvec(space.nvec), np.asarray(space.start, dtype=np.int64)
    raise TypeError(f"expected a Discrete, MultiDiscrete or MultiBinary action space, got {space}")


class MixedLayout:
    """
    Where each entry of a flat ``Tuple`` or ``Dict`` action space goes in the box SAC sees.

    Integer entries (``Discrete``, flat ``MultiDiscrete``) come first, in the order of the space, then the
    continuous ones (flat, bounded ``Box``), in the order of the space.

    :param space: a ``Tuple`` or flat ``Dict`` of ``Discrete``, ``MultiDiscrete`` and ``Box`` spaces
    :raises TypeError: another space, a nested one, or one without any integer entry
    :raises ValueError: a ``Box`` entry with infinite bounds
    """

    def __init__(self, space: MixedSpace):
        if not isinstance(space, (spaces.Tuple, spaces.Dict)):
            raise TypeError(f"expected a Tuple or Dict action space, got {space}")
        self.space: Any = space  # indexed by its keys: ints (Tuple) or strings (Dict)
        self.keys: list[Any] = list(space.spaces) if isinstance(space, spaces.Dict) else list(range(len(space.spaces)))
        self.integer_keys: list[Any] = []
        self.continuous_keys: list[Any] = []
        nvec, start, low, high = [], [], [], []
        for key in self.keys:
            entry = space[key]
            if isinstance(entry, IntegerSpace):
                entry_nvec, entry_start = integer_space_nvec(entry)
                self.integer_keys.append(key)
                nvec.append(entry_nvec)
                start.append(entry_start)
            elif isinstance(entry, spaces.Box) and len(entry.shape) == 1:
                check_finite_box(entry, continuous=True)
                self.continuous_keys.append(key)
                low.append(entry.low.astype(np.float32))
                high.append(entry.high.astype(np.float32))
            else:
                raise TypeError(
                    f"entry {key!r} of {space} is {entry}: a mixed action space may only hold Discrete, flat "
                    "MultiDiscrete and flat Box entries"
                )
        if not nvec:
            raise TypeError(f"{space} has no integer entry: use SB3's SAC for continuous actions")
        self.nvec, self.start = np.concatenate(nvec), np.concatenate(start)
        self.low = np.concatenate(low) if low else np.zeros(0, np.float32)
        self.high = np.concatenate(high) if high else np.zeros(0, np.float32)
        self.n_integer, self.n_continuous = len(self.nvec), len(self.low)
        # Slices of the flat box, entry by entry
        self.slices: dict[Any, slice] = {}
        position = 0
        for key in self.integer_keys + self.continuous_keys:
            entry = space[key]
            size = 1 if isinstance(entry, spaces.Discrete) else int(np.prod(entry.shape or ()))
            self.slices[key] = slice(position, position + size)
            position += size

    def box(self) -> spaces.Box:
        """:class:`~sb3_intsac.spaces.MixedBox` (an :class:`IntegerBox` when there is no continuous entry)."""
        if self.n_continuous == 0:
            return IntegerBox(self.nvec)
        return MixedBox(self.nvec, self.low, self.high)

    def to_space(self, action: np.ndarray) -> tuple | dict:
        """
        Map one box action (integers ``0..n_k - 1`` then continuous values, as floats) to an action of the space.

        :param action: shape ``(K_int + K_cont,)``
        :return: a tuple or dict, entry by entry, of the space's own types (``np.int64``, int arrays, float arrays)
        :raises ValueError: an integer off the grid, a continuous value outside its bounds, a wrong shape
        """
        action = np.asarray(action)
        if action.shape != (self.n_integer + self.n_continuous,):
            size = self.n_integer + self.n_continuous
            raise ValueError(f"action has shape {action.shape}, expected ({size},) for {self.space}")
        integers = as_integers(action[: self.n_integer], self.nvec) + self.start
        continuous = np.asarray(action[self.n_integer :], dtype=np.float64)
        scale = np.maximum(1.0, np.abs(self.high.astype(np.float64)) + np.abs(self.low.astype(np.float64)))
        outside = ~np.isfinite(continuous) | (continuous < self.low - 1e-6 * scale)
        outside |= continuous > self.high + 1e-6 * scale
        if np.any(outside):
            bounds = f"[{self.low.tolist()}, {self.high.tolist()}]"
            raise ValueError(f"continuous action {continuous.tolist()} is outside {bounds}")
        entries = {}
        for key in self.integer_keys:
            entry, values = self.space[key], integers[self.slices[key]]
            # a Discrete entry as the space's own scalar (np.int64, as Discrete.sample() gives it)
            discrete = isinstance(entry, spaces.Discrete)
            entries[key] = entry.dtype.type(values[0]) if discrete else values.astype(entry.dtype)
        for key in self.continuous_keys:
            entry, values = self.space[key], action[self.slices[key]]
            entries[key] = np.clip(values, entry.low, entry.high).astype(entry.dtype)  # float32 rounding only
        if isinstance(self.space, spaces.Dict):
            return {key: entries[key] for key in self.keys}
        return tuple(entries[key] for key in self.keys)

    def to_box(self, action: Any) -> np.ndarray:
        """
        The inverse of :meth:`to_space`: the box action of an action of the space.

        :param action: a tuple or dict with one entry per entry of the space
        :return: shape ``(K_int + K_cont,)``, ``float32``
        """
        flat = np.zeros(self.n_integer + self.n_continuous, np.float32)
        for key in self.integer_keys:
            part = self.slices[key]
            flat[part] = np.atleast_1d(action[key]) - self.start[part]
        for key in self.continuous_keys:
            flat[self.slices[key]] = np.asarray(action[key], np.float32)
        return flat
