"""
The benchmark's vocabulary, shared by the runner (``benchmarks.compare``) and the report (``benchmarks.report``):
the algorithm names and their grammar, the presets, and the env settings of a run.

Algorithm names: ``sac``, ``intsac``, ``intsac-d<N>``, ``intsac-gr<R>``, ``intsac-d<N>-gr<R>``, the same for TQC
(``tqc``, ``inttqc``, ``inttqc-d<N>``, ...) and CrossQ (``crossq``, ``intcrossq``, ...), ``ppo``, ``ppo-d<N>``, ``dqn``
(SB3's DQN with rl_zoo3's own entries, Discrete actions only), and the baselines that do not learn, ``random``,
``dss`` and ``oracle`` (PowerGym's upper reference, :mod:`sb3_intsac.envs.powergym.oracle`). An integer algorithm's
name may end in ``-cat`` or ``-ord``: every integer dimension categorical (the critic sees its one-hot) or ordinal
(the critic sees the integer), the launcher's ``--categorical all`` / ``none``; without it, the action space's
default (categorical for ``Discrete``, ordinal otherwise). ``-catx`` is ``-cat`` with the actor's step on each
categorical dimension the exact expectation over its integers (``categorical_expectation``, :mod:`sb3_intsac.critics`).
"""

import dataclasses
import re
from typing import Any, NamedTuple

from sb3_intsac.family import CONTINUOUS_PARENT, INTEGER_ALGORITHMS

BASELINES = ("random", "dss", "oracle")
POWERGYM_BASELINES = ("dss", "oracle")  # the baselines that exist for PowerGym only
# the SAC family, integer and continuous: the algorithms whose update-to-data ratio --update-to-data sets
SAC_ALGOS = (*INTEGER_ALGORITHMS, *CONTINUOUS_PARENT.values())
_ALGO_PATTERN = re.compile(
    rf"^(?P<zoo>{'|'.join(SAC_ALGOS)}|ppo|dqn)(?:-d(?P<n_bins>\d+))?(?:-gr(?P<rao>\d+))?"
    r"(?:-(?P<input>catx|cat|ord))?$"
)
_GUMBEL_RAO_SUFFIX = re.compile(r"-gr(?P<rao>\d+)(?=(?:-cat|-ord)?$)")
_INPUT_SUFFIX = re.compile(r"-(?P<input>catx|cat|ord)$")


@dataclasses.dataclass(frozen=True)
class Group:
    """Some envs, the algorithms run on each, and the default budget of one run."""

    envs: tuple[str, ...]
    algos: tuple[str, ...]
    timesteps: int
    eval_freq: int
    eval_episodes: int


@dataclasses.dataclass(frozen=True)
class Preset:
    """A named grid of runs."""

    description: str
    groups: tuple[Group, ...]
    seeds: int


@dataclasses.dataclass
class Run:
    """
    One run of a sweep: what ``benchmarks.compare`` plans and runs. :meth:`as_dict` is the ``run`` entry of its
    result file (``benchmarks/runner/results.py``) and what its checkpoints are keyed by.
    """

    preset: str | None  # the preset it belongs to (not part of what a finished result must match)
    env: str
    algo: str  # a benchmark algorithm name (:func:`parse_algo`)
    seed: int
    timesteps: int
    eval_freq: int
    eval_episodes: int
    env_kwargs: dict[str, Any]
    eval_env_kwargs: dict[str, Any]
    update_to_data: float | None  # gradient steps per env step of the SAC family, None to keep the entry's
    checkpoint: dict[str, Any] | None = None  # ``every`` and ``run_dir``, or None (not part of what must match)
    params: dict[str, Any] = dataclasses.field(default_factory=dict)  # overrides of the YAML entry (``--params``)
    entry: dict[str, Any] | None = None  # the YAML entry instead of ``hyperparams/<algo>.yml``'s (``--entry``)

    @property
    def label(self) -> str:
        """How progress lines name the run."""
        return f"{self.env} {self.algo} seed {self.seed}"

    def as_dict(self) -> dict[str, Any]:
        """The run as the result file records it."""
        return dataclasses.asdict(self)


BULLET_ENVS = ("ReacherBulletEnv-v0", "HopperBulletEnv-v0", "HalfCheetahBulletEnv-v0", "Walker2DBulletEnv-v0")
POWERGYM_ENVS = ("PowerGym-13Bus-v0", "PowerGym-34Bus-v0", "PowerGym-123Bus-v0", "PowerGym-8500Node-v0")
CLASSIC_ALGOS = ("intsac-cat", "intsac-ord", "ppo", "dqn", "random")
PRESETS = {
    "bullet": Preset(
        "PyBullet locomotion: continuous SAC against integer SAC on 9- and 17-point grids (reference budget 1e6 steps)",
        (Group(BULLET_ENVS, ("sac", "intsac-d9", "intsac-d17"), 1_000_000, 10_000, 10),),
        seeds=3,
    ),
    "powergym": Preset(
        "PowerGym Volt-Var control: integer SAC against PPO, uniform random actions and OpenDSS's own controllers",
        (Group(POWERGYM_ENVS, ("intsac", "ppo", "random", "dss"), 100_000, 5_000, 20),),
        seeds=3,
    ),
    "quick": Preset(
        "A small grid that runs in minutes: Pendulum-v1 (SAC, integer SAC d9/d17) and PowerGym 13Bus",
        (
            Group(("Pendulum-v1",), ("sac", "intsac-d9", "intsac-d17", "random"), 5_000, 1_000, 5),
            Group(("PowerGym-13Bus-v0",), ("intsac", "ppo", "random", "dss"), 5_000, 1_000, 10),
        ),
        seeds=5,
    ),
    "classic": Preset(
        "Classic control with Discrete actions (unordered choices): integer SAC with a categorical and an ordinal "
        "critic input against SB3's PPO and DQN (rl_zoo3's entries) at rl_zoo3's DQN budgets",
        (
            Group(("CartPole-v1",), CLASSIC_ALGOS, 50_000, 2_500, 10),
            Group(("Acrobot-v1", "LunarLander-v3"), CLASSIC_ALGOS, 100_000, 5_000, 10),
        ),
        seeds=5,
    ),
    "gumbel-rao": Preset(
        "Gumbel-Rao (R=8 Gumbel draws per straight-through gradient) against plain STGS (R=1): Pendulum-v1 on a "
        "17-point grid and PowerGym 13Bus",
        (
            Group(("Pendulum-v1",), ("intsac-d17", "intsac-d17-gr8"), 5_000, 1_000, 5),
            Group(("PowerGym-13Bus-v0",), ("intsac", "intsac-gr8"), 5_000, 1_000, 10),
        ),
        seeds=8,
    ),
}


def is_powergym(env_id: str) -> bool:
    """Whether ``env_id`` is one of the PowerGym feeders (``PowerGym-<feeder>-v0``, :mod:`sb3_intsac.envs.powergym`)."""
    return env_id.startswith("PowerGym-")


EVAL_DAYS = ("test", "validation")  # what ``--eval-days`` takes: the days PowerGym runs are evaluated on


def env_settings(env_id: str, eval_days: str = "test") -> tuple[dict[str, Any], dict[str, Any]]:
    """
    The env keyword arguments of training and evaluation for an env id.

    PowerGym envs are trained on the training split of their load profiles and evaluated on the test split
    (``load_profiles="test"``), the days of the final numbers. With ``eval_days="validation"`` they are trained
    on the ``fit`` split (the training days without the validation days) and evaluated on the ``validation``
    split, the splits ``benchmarks.tune`` scores its trials on: for choosing between entries at a run's full
    budget without looking at the test days. 8500Node uses the substitute load shape (its daily shape is not in
    every data copy, see docs/powergym.md).

    :param env_id: gymnasium id
    :param eval_days: ``"test"`` or ``"validation"`` (:data:`EVAL_DAYS`)
    :return: ``(env_kwargs, eval_env_kwargs)``
    :raise ValueError: another ``eval_days``, or ``"validation"`` for an env without load-profile splits (not
        PowerGym)
    """
    if eval_days not in EVAL_DAYS:
        raise ValueError(f"eval_days must be one of {', '.join(EVAL_DAYS)}, not {eval_days!r}")
    if not is_powergym(env_id):
        if eval_days != "test":
            raise ValueError(
                f"--eval-days {eval_days} needs the load-profile splits of a PowerGym env; {env_id} "
                "has none (its runs are evaluated on the env itself)"
            )
        return {}, {}
    env_kwargs = {"substitute_load_shape": True} if env_id == "PowerGym-8500Node-v0" else {}
    if eval_days == "validation":
        return {**env_kwargs, "load_profiles": "fit"}, {**env_kwargs, "load_profiles": "validation"}
    return env_kwargs, {**env_kwargs, "load_profiles": "test"}


class Algo(NamedTuple):
    """A benchmark algorithm name, split into the launcher's settings."""

    zoo: str | None  # the launcher's --algo; None for the baselines that do not learn
    n_bins: int | None  # the launcher's --n-bins, None for the entry's
    gumbel_rao_samples: int | None  # an integer algorithm's Gumbel-Rao samples, None for the entry's
    categorical: bool | None  # the launcher's --categorical all (True) / none (False), None for the space's default
    categorical_expectation: bool = False  # -catx: the actor's step on a categorical dimension is the expectation


def parse_algo(name: str) -> Algo:
    """
    Split a benchmark algorithm name into the launcher's ``--algo``, ``--n-bins``, the Gumbel-Rao samples and
    ``--categorical``.

    :param name: ``sac``, ``intsac``, ``intsac-d<N>``, ``intsac-gr<R>``, ``intsac-d<N>-gr<R>``, any of these ending
        in ``-cat``, ``-catx`` or ``-ord`` (and the same with ``tqc``/``inttqc`` and ``crossq``/``intcrossq``), ``ppo``,
        ``ppo-d<N>``, ``dqn``, ``random``, ``dss`` or ``oracle``
    :return: the :class:`Algo`; all None for the baselines that do not learn
    :raise ValueError: for any other name, ``sac-d<N>`` or ``dqn-d<N>`` (no grid), ``-gr<R>``, ``-cat`` or ``-ord``
        on anything but an integer algorithm, ``N < 2`` or ``R < 1``
    """
    if name in BASELINES:
        return Algo(None, None, None, None)
    match = _ALGO_PATTERN.match(name)
    if match is None or (match["zoo"] in (*CONTINUOUS_PARENT.values(), "dqn") and match["n_bins"]):
        raise ValueError(
            f"unknown algorithm {name!r}: expected sac, intsac, intsac-d<N>, intsac[-d<N>]-gr<R>, any "
            "of these with -cat, -catx or -ord (or the same with tqc/inttqc, crossq/intcrossq), ppo, ppo-d<N>, "
            "dqn, random, dss or oracle"
        )
    if match["rao"] is not None and match["zoo"] not in INTEGER_ALGORITHMS:
        raise ValueError(f"algorithm {name!r}: -gr<R> (Gumbel-Rao) is a setting of the integer algorithms only")
    if match["input"] is not None and match["zoo"] not in INTEGER_ALGORITHMS:
        raise ValueError(
            f"algorithm {name!r}: -{match['input']} (the critic's input) is a setting of the integer algorithms only"
        )
    n_bins = None if match["n_bins"] is None else int(match["n_bins"])
    if n_bins is not None and n_bins < 2:
        raise ValueError(f"algorithm {name!r}: a grid needs at least 2 points")
    rao = None if match["rao"] is None else int(match["rao"])
    if rao is not None and rao < 1:
        raise ValueError(f"algorithm {name!r}: Gumbel-Rao needs at least 1 sample")
    categorical = None if match["input"] is None else match["input"] in ("cat", "catx")
    return Algo(match["zoo"], n_bins, rao, categorical, match["input"] == "catx")


def gumbel_rao_twin(name: str) -> tuple[str, int] | None:
    """
    The plain STGS algorithm a Gumbel-Rao variant is compared with.

    :param name: a benchmark algorithm name
    :return: ``(name without "-gr<R>", R)`` for ``...-gr<R>``, else None
    """
    match = _GUMBEL_RAO_SUFFIX.search(name)
    return None if match is None else (name[: match.start()] + name[match.end() :], int(match["rao"]))


def critic_input_twin(name: str) -> tuple[str, ...] | None:
    """
    The run a critic-input variant is compared with: the ordinal run for a categorical one, the straight-through
    categorical run for one with the expectation step.

    :param name: a benchmark algorithm name
    :return: ``(name with -ord, name without the suffix)`` for ``...-cat`` (the explicit ordinal run, and the one of
        the space's default, in the order they are looked for), ``(name with -cat,)`` for ``...-catx``, else None
    """
    match = _INPUT_SUFFIX.search(name)
    if match is None or match["input"] == "ord":
        return None
    if match["input"] == "catx":
        return (name[: match.start()] + "-cat",)
    return name[: match.start()] + "-ord", name[: match.start()]
