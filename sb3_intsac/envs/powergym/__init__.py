"""PowerGym-compatible Volt-Var control environments (OpenDSS) for gymnasium and SB3.

Importing this module registers the gymnasium ids ``PowerGym-13Bus-v0``, ``PowerGym-34Bus-v0``,
``PowerGym-123Bus-v0`` and ``PowerGym-8500Node-v0``; upstream's variants are keyword arguments::

    import gymnasium as gym
    import sb3_intsac.envs.powergym  # noqa: F401  (registers the ids)

    env = gym.make("PowerGym-123Bus-v0", soc_penalty=True, scale=1.5)
    env = sb3_intsac.envs.powergym.make("123Bus_soc_s1.5")  # the same, from upstream's name

See ``docs/powergym.md``.
"""

from __future__ import annotations

import gymnasium as gym

from .data import DATA_ENV_VAR, PowerGymDataError, PowerGymDownloadError, fetch, find_data_dir
from .env import SYSTEMS, PowerGymEnv, make_upstream, parse_upstream_name, reward_weights

__all__ = [
    "DATA_ENV_VAR",
    "ENV_IDS",
    "SYSTEMS",
    "PowerGymDataError",
    "PowerGymDownloadError",
    "PowerGymEnv",
    "env_id",
    "fetch",
    "find_data_dir",
    "make",
    "make_upstream",
    "parse_upstream_name",
    "reward_weights",
]

ENV_IDS = {system: f"PowerGym-{system}-v0" for system in SYSTEMS}


def env_id(system: str) -> str:
    """The gymnasium id of a system (``"13Bus"`` -> ``"PowerGym-13Bus-v0"``)."""
    return ENV_IDS[system]


def make(name: str, **kwargs) -> gym.Env:
    """``gym.make`` from an upstream env name (``"34Bus_cbat_soc"``, ``"123Bus_soc_s1.5"``) or a gymnasium id."""
    if name in ENV_IDS.values():
        return gym.make(name, **kwargs)
    spec = parse_upstream_name(name)
    system = spec.pop("system")
    spec.update(kwargs)
    return gym.make(ENV_IDS[system], **spec)


for _system, _id in ENV_IDS.items():
    if _id not in gym.registry:
        gym.register(
            id=_id,
            entry_point="sb3_intsac.envs.powergym.env:PowerGymEnv",
            kwargs={"system": _system},
            max_episode_steps=24,
        )
