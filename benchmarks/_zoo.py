"""The launcher's experiment manager with one benchmark setting more: the update-to-data ratio of SAC."""

from fractions import Fraction
from typing import Any

from sb3_intsac.zoo import IntegerExperimentManager


def scaled_update_schedule(train_freq: Any, gradient_steps: Any, ratio: float) -> tuple[int, int]:
    """
    ``(train_freq, gradient_steps)`` for ``ratio`` gradient steps per env step.

    The entry's ``train_freq`` is kept when ``train_freq * ratio`` is a whole number (8 and 0.25 give 8 and 2);
    otherwise ``ratio`` is written as a fraction ``p / q`` (denominator at most 64) and the result is ``(q, p)``.

    :param train_freq: the entry's ``train_freq`` (an int; SB3's default is 1)
    :param gradient_steps: the entry's ``gradient_steps`` (unused: the ratio replaces it)
    :param ratio: gradient steps per env step, > 0
    :return: the new ``(train_freq, gradient_steps)``
    :raise ValueError: for a ``train_freq`` in episodes (``[n, "episode"]``) or a non-positive ratio
    """
    if ratio <= 0:
        raise ValueError(f"the update-to-data ratio must be positive, got {ratio}")
    if not isinstance(train_freq, int):
        raise ValueError(f"cannot set an update-to-data ratio with train_freq={train_freq!r}: give it in steps")
    if float(train_freq * ratio).is_integer():
        return train_freq, int(train_freq * ratio)
    fraction = Fraction(ratio).limit_denominator(64)
    return fraction.denominator, fraction.numerator


def update_to_data(train_freq: Any, gradient_steps: Any) -> float | None:
    """Gradient steps per env step of SB3's off-policy ``train_freq`` / ``gradient_steps`` (None if in episodes)."""
    if not isinstance(train_freq, int):
        return None
    return (train_freq if gradient_steps == -1 else gradient_steps) / train_freq


class BenchmarkExperimentManager(IntegerExperimentManager):
    """
    :class:`~sb3_intsac.zoo.IntegerExperimentManager` that can lower (or raise) the update-to-data ratio.

    After the YAML entry is read (and checked, and ``n_bins`` applied, exactly as ``python -m
    sb3_intsac.train`` does), ``train_freq`` and ``gradient_steps`` are replaced by
    :func:`scaled_update_schedule`; the old and new ratios are kept in :attr:`update_to_data_record`.

    :param update_to_data: gradient steps per env step, or None to keep the entry's
    :param args: as for :class:`~sb3_intsac.zoo.IntegerExperimentManager`
    :param kwargs: as for :class:`~sb3_intsac.zoo.IntegerExperimentManager`
    """

    def __init__(self, *args, update_to_data: float | None = None, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.update_to_data = update_to_data
        self.update_to_data_record: dict[str, Any] = {}

    def read_hyperparameters(self) -> tuple[dict[str, Any], dict[str, Any]]:
        hyperparams, saved_hyperparams = super().read_hyperparameters()
        if self.algo in ("sac", "intsac"):
            # SB3's defaults: train_freq=1, gradient_steps=1
            train_freq, gradient_steps = hyperparams.get("train_freq", 1), hyperparams.get("gradient_steps", 1)
            self.update_to_data_record["entry_update_to_data"] = update_to_data(train_freq, gradient_steps)
            if self.update_to_data is not None:
                train_freq, gradient_steps = scaled_update_schedule(train_freq, gradient_steps, self.update_to_data)
                for target in (hyperparams, saved_hyperparams):
                    target["train_freq"], target["gradient_steps"] = train_freq, gradient_steps
            self.update_to_data_record["update_to_data"] = update_to_data(train_freq, gradient_steps)
        return hyperparams, saved_hyperparams
