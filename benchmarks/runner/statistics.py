"""
The numbers of a results folder's tables: a run's final return and the area under its curve, the standard
deviation over seeds (``ddof=1``), the interquartile mean, the mean curve with its confidence band, and the 95%
percentile bootstrap intervals of a ratio, a difference and a normalized score (seeds resampled independently).
"""

from typing import Any

import numpy as np

BOOTSTRAP_SAMPLES = 10_000


def final_returns(group: list[dict[str, Any]]) -> np.ndarray:
    """The return of the last evaluation of each run of ``group``."""
    return np.array([result["curve"][-1]["mean"] for result in group], dtype=float)


def seed_std(values: np.ndarray) -> float:
    """The standard deviation over seeds, ``ddof=1`` (the sample's, not the population's); 0 for one seed."""
    values = np.asarray(values, dtype=float)
    return float(values.std(ddof=1)) if values.size > 1 else 0.0


def extended_with_schedules(result: dict[str, Any]) -> bool:
    """Whether a run was extended to a larger budget with schedules, so is not one run of its budget
    (:func:`benchmarks.runner.spec.extension`)."""
    return bool((result.get("extension") or {}).get("schedules"))


def curve_area(result: dict[str, Any]) -> float:
    """
    The area under a run's learning curve, per env step: the trapezoid integral of the evaluation returns from
    the first evaluation to the last, divided by the steps between them (the mean return over training, which a
    slow start lowers even when the final return catches up). A run evaluated once has its one return.
    """
    steps = np.array([point["timesteps"] for point in result["curve"]], dtype=float)
    means = np.array([point["mean"] for point in result["curve"]], dtype=float)
    if len(steps) < 2 or steps[-1] == steps[0]:
        return float(means[-1])
    return float(np.sum((means[1:] + means[:-1]) / 2 * np.diff(steps)) / (steps[-1] - steps[0]))


def interquartile_mean(values: np.ndarray) -> float:
    """
    Mean of the middle half: ``floor(n / 4)`` values cut from each end (``scipy.stats.trim_mean(values, 0.25)``).

    With fewer than 4 values nothing is cut: it is the mean.
    """
    values = np.sort(np.asarray(values, dtype=float))
    cut = len(values) // 4
    return float(values[cut : len(values) - cut].mean())


def ratio_or_difference(a: np.ndarray, b: np.ndarray) -> str:
    """
    How ``a`` is compared with its baseline ``b``: ``"ratio"`` where both means are positive (a fraction of the
    baseline's return then reads as one), else ``"difference"`` (returns that are costs, or a sign that differs).

    :param a: one value per seed of the algorithm (final returns, areas under the curve)
    :param b: one value per seed of its baseline
    :return: ``"ratio"`` or ``"difference"``, the ``statistic`` of :func:`bootstrap_ci`
    """
    return "ratio" if np.mean(a) > 0 and np.mean(b) > 0 else "difference"


def bootstrap_ci(
    a: np.ndarray, b: np.ndarray, statistic: str, n_samples: int = BOOTSTRAP_SAMPLES, seed: int = 0
) -> tuple[float, float, float]:
    """
    ``mean(a) / mean(b)`` or ``mean(a) - mean(b)`` with a 95% percentile bootstrap interval.

    The seeds of ``a`` and of ``b`` are resampled with replacement, independently.

    :param a: final returns of integer SAC, one per seed
    :param b: final returns of the baseline, one per seed
    :param statistic: ``"ratio"`` or ``"difference"``
    :param n_samples: bootstrap resamples
    :param seed: seed of the resampling (the report is reproducible)
    :return: ``(estimate, low, high)``
    """
    rng = np.random.default_rng(seed)
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    a_means = rng.choice(a, size=(n_samples, len(a))).mean(axis=1)
    b_means = rng.choice(b, size=(n_samples, len(b))).mean(axis=1)
    if statistic == "ratio":
        estimate, samples = a.mean() / b.mean(), a_means / b_means
    elif statistic == "difference":
        estimate, samples = a.mean() - b.mean(), a_means - b_means
    else:
        raise ValueError(f"statistic must be 'ratio' or 'difference', got {statistic!r}")
    low, high = np.percentile(samples, [2.5, 97.5])
    return float(estimate), float(low), float(high)


def normalized_ci(
    values: np.ndarray, floor: np.ndarray, ceiling: np.ndarray, n_samples: int = BOOTSTRAP_SAMPLES, seed: int = 0
) -> tuple[float, float, float]:
    """
    The normalized score ``(mean(values) - mean(floor)) / (mean(ceiling) - mean(floor))`` with a 95% percentile
    bootstrap interval, the three groups' seeds resampled independently.

    :param values: final returns of the algorithm, one per seed
    :param floor: final returns of the score-0 reference (uniform random), one per seed
    :param ceiling: final returns of the score-1 reference (the oracle), one per seed
    :return: ``(estimate, low, high)``
    """
    rng = np.random.default_rng(seed)
    groups = [np.asarray(group, dtype=float) for group in (values, floor, ceiling)]
    means = [rng.choice(group, size=(n_samples, len(group))).mean(axis=1) for group in groups]
    estimate = (groups[0].mean() - groups[1].mean()) / (groups[2].mean() - groups[1].mean())
    low, high = np.percentile((means[0] - means[1]) / (means[2] - means[1]), [2.5, 97.5])
    return float(estimate), float(low), float(high)


def mean_curve(group: list[dict[str, Any]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    Mean over seeds of the evaluation return, and the half-width of its 95% confidence interval.

    Runs evaluated at the same steps are averaged point by point; otherwise each curve is interpolated onto the
    steps of the first run, up to the shortest run's last step. The interval is Student's t over seeds,
    ``t(0.975, n - 1) * std(ddof=1) / sqrt(n)`` (wider than a bootstrap's over a few seeds, as it should be); one
    seed has none (0).

    :return: ``(timesteps, mean, half-width)``
    """
    curves = [
        (np.array([p["timesteps"] for p in r["curve"]], float), np.array([p["mean"] for p in r["curve"]])) for r in group
    ]
    steps = curves[0][0]
    if not all(len(x) == len(steps) and np.array_equal(x, steps) for x, _ in curves):
        steps = steps[steps <= min(x[-1] for x, _ in curves)]
        values = np.array([np.interp(steps, x, y) for x, y in curves])
    else:
        values = np.array([y for _, y in curves])
    if len(values) < 2:
        return steps, values.mean(axis=0), np.zeros(len(steps))
    from scipy import stats  # lazy: scipy comes with the extra (figures) and test extras only

    half_width = stats.t.ppf(0.975, len(values) - 1) * values.std(axis=0, ddof=1) / np.sqrt(len(values))
    return steps, values.mean(axis=0), half_width
