"""Export the deterministic integer policy as an ONNX graph, checked against PyTorch with onnxruntime.

::

    python -m sb3_intsac.export logs/intsac/Pendulum-v1_1 --onnx policy.onnx      # a run folder of the launcher
    python -m sb3_intsac.export model.zip --onnx policy.onnx                      # a saved model

The graph maps a batch of raw observations to the actions of ``model.predict(obs, deterministic=True)``:

    observation  (batch, *obs_shape) float32, the env's raw observation
    -> (obs - mean) / sqrt(var + epsilon), clipped to +-clip_obs      (only when the run used VecNormalize,
                                                                        in float64 like SB3)
    -> features -> MLP -> logits -> argmax per dimension              (the mode of the categorical policy)
    index        (batch, K) int64, the integers a_k in 0..n_k - 1
    action       the env's own units: integers with the space's ``start`` for a Discrete ((batch,)) or
                 MultiDiscrete env (int64), the endpoint-grid value low + a (high - low) / (n - 1) for a Box env
                 with ``n_bins`` (float32)
    valid        (batch,) bool: False for an observation with a NaN or an infinity, whose index is then -1 (every
                 integer action outside the action space) and whose float actions are NaN

For a mixed integer and continuous policy (:mod:`sb3_intsac.mixed`) the graph has three outputs instead:
``index`` (the integer part, as above), ``integer_action`` (the integer part in the env's units) and
``continuous_action`` (the squashed Gaussian's mode ``tanh(mean)`` rescaled to the Box's bounds), and ``valid``.

After writing the file, :func:`check_onnx` runs it with onnxruntime on observations drawn from the observation
space and compares it with the PyTorch policy (identical integers required).
"""

from __future__ import annotations

import argparse
import io
import pickle
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.preprocessing import preprocess_obs
from stable_baselines3.common.vec_env import VecNormalize
from torch import nn

from sb3_intsac.distributions import PAD_LOGIT, IntegerDistribution
from sb3_intsac.masks import MASK_KEY, OBSERVATION_KEY, is_masked_space, masked_observation
from sb3_intsac.spaces import IntegerBox, IntegerSpace, MixedLayout, as_integers, integer_space_nvec, mask_bounds

DEFAULT_OPSET = 17
VECNORMALIZE_FILE = "vecnormalize.pkl"


@dataclass
class ObservationNormalization:
    """
    The observation statistics of a ``VecNormalize`` (what the policy saw during training).

    :param mean: running mean of the observations
    :param var: running variance of the observations
    :param epsilon: added to the variance before the square root
    :param clip_obs: normalized observations are clipped to ``[-clip_obs, clip_obs]``
    """

    mean: np.ndarray
    var: np.ndarray
    epsilon: float
    clip_obs: float

    @classmethod
    def from_vec_normalize(cls, vec_normalize: VecNormalize) -> ObservationNormalization | None:
        """
        :return: the statistics, or ``None`` when the ``VecNormalize`` leaves observations alone (``norm_obs=False``)
        :raises TypeError: Dict observations (only flat Box observations can be exported)
        """
        if not vec_normalize.norm_obs:
            return None
        rms: Any = vec_normalize.obs_rms
        if isinstance(rms, dict):  # a masked model's: only its observation may be normalized, never the mask
            if set(rms) != {OBSERVATION_KEY}:
                raise TypeError(
                    f"export supports Box observations (and masked ones); this VecNormalize normalizes "
                    f"the Dict keys {sorted(rms)}"
                )
            rms = rms[OBSERVATION_KEY]
        return cls(
            np.asarray(rms.mean, np.float64),
            np.asarray(rms.var, np.float64),
            float(vec_normalize.epsilon),
            float(vec_normalize.clip_obs),
        )

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """SB3's ``VecNormalize.normalize_obs``: float64 arithmetic, float32 result."""
        normalized = np.clip((obs - self.mean) / np.sqrt(self.var + self.epsilon), -self.clip_obs, self.clip_obs)
        return normalized.astype(np.float32)


def load_vec_normalize(path: str | Path) -> ObservationNormalization | None:
    """
    Read the observation statistics from a ``vecnormalize.pkl`` (saved by ``VecNormalize.save`` or rl_zoo3).

    :param path: the pickle file
    :return: the statistics, or ``None`` when that ``VecNormalize`` does not normalize observations
    """
    with open(path, "rb") as file:
        vec_normalize = pickle.load(file)
    if not isinstance(vec_normalize, VecNormalize):
        raise TypeError(f"{path} holds a {type(vec_normalize).__name__}, not a VecNormalize")
    return ObservationNormalization.from_vec_normalize(vec_normalize)


def find_run_files(path: str | Path, best: bool = False) -> tuple[Path, Path | None]:
    """
    The model file and the ``vecnormalize.pkl`` (if any) of a run folder or a model file.

    A run folder of ``python -m sb3_intsac.train`` (``logs/<algo>/<env>_<N>/``) holds ``<env>.zip`` (the final
    model), ``best_model.zip`` (with evaluations) and ``<env>/vecnormalize.pkl`` (when the entry normalizes).
    For a model file, a ``vecnormalize.pkl`` next to it, or in the ``<env>/`` folder of its run, is used.

    :param path: a run folder or a ``.zip`` model
    :param best: take the run's ``best_model.zip`` instead of the final model
    :return: the model file and the statistics file (``None`` when there is none)
    :raises FileNotFoundError: no model where one should be
    """
    path = Path(path)
    if path.is_dir():
        config_dirs = sorted(p.parent for p in path.glob("*/config.yml"))
        if len(config_dirs) != 1:
            raise FileNotFoundError(f"{path} is not a run folder of sb3_intsac.train (expected one <env>/config.yml)")
        stats_dir = config_dirs[0]
        model_path = path / ("best_model.zip" if best else f"{stats_dir.name}.zip")
        if not model_path.is_file():
            raise FileNotFoundError(f"the run folder {path} holds no {model_path.name}")
        stats = stats_dir / VECNORMALIZE_FILE
        return model_path, stats if stats.is_file() else None
    if not path.is_file() and path.with_suffix(".zip").is_file():
        path = path.with_suffix(".zip")
    if not path.is_file():
        raise FileNotFoundError(f"no run folder or model file at {path}")
    candidates = [path.parent / VECNORMALIZE_FILE] + [
        d / VECNORMALIZE_FILE for d in sorted(path.parent.glob("*/")) if (d / "config.yml").is_file()
    ]
    return path, next((c for c in candidates if c.is_file()), None)


def load_model(path: str | Path, device: str = "cpu") -> BaseAlgorithm:
    """
    Load a model saved by an integer algorithm (:class:`~sb3_intsac.IntegerSAC`, :class:`~sb3_intsac.IntegerTQC`,
    :class:`~sb3_intsac.IntegerCrossQ`) or by its stock parent with an integer policy.

    :raises TypeError: the model is not an integer model (a PPO or Gaussian SAC model, say)
    :raises ValueError: the file is not a readable SB3 model (corrupt or of another kind)
    """
    import zipfile

    from stable_baselines3.common.save_util import load_from_zip_file

    from sb3_intsac.family import algorithm_for_policy

    try:
        data, _, _ = load_from_zip_file(path, device=device, load_data=True)
    except (zipfile.BadZipFile, ValueError, KeyError, EOFError) as error:
        raise ValueError(f"{path} is not a readable SB3 model file ({error})") from error
    policy_class = (data or {}).get("policy_class")
    algorithm = algorithm_for_policy(policy_class)
    if algorithm is None:
        name = getattr(policy_class, "__name__", policy_class)
        raise TypeError(
            f"export supports integer models (IntegerSAC, IntegerTQC, IntegerCrossQ, or SAC/TQC/CrossQ "
            f"with an integer policy); {path} holds a model with the policy {name}"
        )
    model = algorithm.load(path, device=device)
    actor = getattr(model.policy, "actor", None)
    if not isinstance(getattr(actor, "action_dist", None), IntegerDistribution):
        raise TypeError(f"{path} is not an integer model (its actor is {type(actor).__name__})")
    return model


def _env_action_space(model: BaseAlgorithm) -> spaces.Space:
    """The action space whose units ``model.predict`` answers in."""
    return getattr(model, "env_action_space", None) or model.action_space


class DeterministicPolicy(nn.Module):
    """
    The exported computation: raw observation -> (index, action) of the deterministic policy.

    :param model: an integer SAC model (IntegerSAC, or SAC with an integer policy, or a mixed policy)
    :param normalization: observation statistics of the run's ``VecNormalize``, or ``None``
    """

    actor: Any  # the policy's IntegerActor or MixedActor (typed loosely: nn.Module's attributes are not)
    # buffers, registered in __init__
    obs_mean: th.Tensor
    obs_std: th.Tensor
    n: th.Tensor
    start: th.Tensor
    low: th.Tensor
    high: th.Tensor

    def __init__(self, model: BaseAlgorithm, normalization: ObservationNormalization | None = None):
        super().__init__()
        policy = model.policy
        # A model trained with action masks takes the mask as a second input, "action_mask"
        self.masked = is_masked_space(policy.observation_space)
        self.full_space = policy.observation_space
        space = policy.observation_space
        if self.masked:
            assert isinstance(space, spaces.Dict)
            if set(space.spaces) != {OBSERVATION_KEY, MASK_KEY}:
                raise TypeError(f"export supports masked models of Box observations only, got {space}")
            space = space.spaces[OBSERVATION_KEY]
        if not isinstance(space, spaces.Box):
            raise TypeError(f"export supports Box observation spaces only, got {policy.observation_space}")
        self.observation_space = space
        self.normalize_images = policy.normalize_images
        self.actor = policy.actor
        self.mixed = self.actor.n_continuous > 0
        self.normalization = normalization
        if normalization is not None:
            self.register_buffer("obs_mean", th.as_tensor(normalization.mean, dtype=th.float64))
            obs_std = np.sqrt(normalization.var + normalization.epsilon)  # in float64, as VecNormalize computes it
            self.register_buffer("obs_std", th.as_tensor(obs_std, dtype=th.float64))
        dist: IntegerDistribution = self.actor.action_dist
        self.register_buffer("n", th.as_tensor(dist.nvec, dtype=th.float32))
        env_space = _env_action_space(model)
        box = model.action_space
        assert isinstance(box, spaces.Box)
        n_int = len(dist.nvec)
        # Where the integers go: the env's integer space (start offset), else the grid of the Box (low..high).
        self.integer_output = "start"
        start = np.zeros(n_int, np.int64)
        if self.mixed:
            if isinstance(env_space, (spaces.Tuple, spaces.Dict)):
                start = MixedLayout(env_space).start
        elif isinstance(env_space, IntegerSpace):
            _, start = integer_space_nvec(env_space)
        elif isinstance(box, IntegerBox):  # the integers are the env's actions
            pass
        else:
            self.integer_output = "grid"
        self.discrete = isinstance(env_space, spaces.Discrete)
        self.register_buffer("start", th.as_tensor(start, dtype=th.int64))
        self.register_buffer("low", th.as_tensor(box.low, dtype=th.float32))
        self.register_buffer("high", th.as_tensor(box.high, dtype=th.float32))
        self.n_int = n_int

    def forward(self, observation: th.Tensor, action_mask: th.Tensor | None = None) -> tuple[th.Tensor, ...]:
        # An observation with a NaN or an infinity has no action: valid is False, index -1 (so every integer
        # output is outside the action space) and float outputs NaN, never a plausible action. So has a mask
        # that leaves some dimension without a feasible integer.
        valid = th.isfinite(observation.reshape(observation.shape[0], -1)).all(dim=1)
        obs = observation
        if self.normalization is not None:  # VecNormalize.normalize_obs, in float64 as SB3 does it
            clip = self.normalization.clip_obs
            obs = th.clamp((obs.double() - self.obs_mean) / self.obs_std, -clip, clip).float()
        dist: IntegerDistribution = self.actor.action_dist
        if self.masked:
            assert action_mask is not None, "a masked model's graph takes the mask"
            inputs = {OBSERVATION_KEY: obs, MASK_KEY: action_mask.float()}
            features = preprocess_obs(inputs, self.full_space, normalize_images=self.normalize_images)
        else:
            features = preprocess_obs(obs, self.observation_space, normalize_images=self.normalize_images)
        latent = self.actor.latent_pi(self.actor.features_extractor(features))
        logits = dist.block_logits(self.actor.logits(latent))
        if self.masked:  # as IntegerDistribution.proba_distribution: infeasible integers never win the argmax
            feasible = dist.block_logits(action_mask.float()) > 0.5  # type: ignore[union-attr]
            logits = th.where(feasible, logits, PAD_LOGIT)
            valid = valid & (feasible & dist.valid).any(dim=-1).all(dim=-1)
        index = logits.argmax(dim=-1)  # (batch, K): the mode
        index = th.where(valid[:, None], index, th.full_like(index, -1))
        nan = th.tensor(float("nan"))
        if self.mixed:  # the squashed Gaussian's mode tanh(mean), rescaled like SB3's unscale_action
            x = th.tanh(self.actor.mu(latent))
            low, high = self.low[self.n_int :], self.high[self.n_int :]
            continuous = th.where(valid[:, None], low + (0.5 * (x + 1.0) * (high - low)), nan)
            return index, index + self.start, continuous, valid
        if self.integer_output == "start":
            action = index + self.start
            return index, action[:, 0] if self.discrete else action, valid
        x = 2 * (index.float() / (self.n - 1)) - 1  # grid_value, as IntegerDistribution.mode computes it
        action = th.where(valid[:, None], self.low + (0.5 * (x + 1.0) * (self.high - self.low)), nan)
        return index, action, valid  # SB3's unscale_action

    def output_names(self) -> list[str]:
        """Names of the graph's outputs, in order."""
        names = ["index", "integer_action", "continuous_action"] if self.mixed else ["index", "action"]
        return [*names, "valid"]


def export_onnx(
    model: BaseAlgorithm,
    onnx_path: str | Path,
    normalization: ObservationNormalization | None = None,
    opset: int = DEFAULT_OPSET,
) -> Path:
    """
    Write the deterministic policy of ``model`` as an ONNX graph (input ``observation``, dynamic batch size).

    :param model: an integer SAC model on the CPU
    :param onnx_path: the file to write
    :param normalization: observation statistics to build into the graph (from the run's ``VecNormalize``)
    :param opset: ONNX opset version
    :return: ``onnx_path``
    """
    graph = DeterministicPolicy(model, normalization).cpu().eval()
    example: tuple[th.Tensor, ...] = (th.as_tensor(np.stack([graph.observation_space.sample()]), dtype=th.float32),)
    input_names = ["observation"]
    if graph.masked:
        example += (th.ones(1, int(graph.actor.action_dist.nvec.sum()), dtype=th.bool),)
        input_names.append(MASK_KEY)
    names = graph.output_names()
    buffer = io.BytesIO()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the TorchScript exporter announces its deprecation; it is exact here
        th.onnx.export(
            graph,
            example,
            buffer,  # type: ignore[arg-type]  # torch takes a file-like object too
            input_names=input_names,
            output_names=names,
            dynamic_axes={**{name: {0: "batch"} for name in input_names}, **{name: {0: "batch"} for name in names}},
            opset_version=opset,
            dynamo=False,
        )
    onnx_path = Path(onnx_path)
    onnx_path.parent.mkdir(parents=True, exist_ok=True)
    onnx_path.write_bytes(buffer.getvalue())
    return onnx_path


def reference_actions(
    model: BaseAlgorithm,
    observations: np.ndarray,
    normalization: ObservationNormalization | None = None,
    masks: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """
    What the PyTorch policy does, named like the graph's outputs.

    :param observations: raw observations, shape ``(batch, *obs_shape)``
    :param masks: a masked model's feasible integers, shape ``(batch, sum(n_k))``
    :return: ``index`` and ``action`` (or ``integer_action`` and ``continuous_action`` for a mixed policy)
    """
    obs: Any = normalization(observations) if normalization is not None else observations.astype(np.float32)
    if masks is not None:
        obs = masked_observation(obs, masks)
    obs_tensor, _ = model.policy.obs_to_tensor(obs)
    actor: Any = model.policy.actor  # an IntegerActor or a MixedActor
    dist: IntegerDistribution = actor.action_dist
    with th.no_grad():
        dist.proba_distribution(actor.get_logits(obs_tensor), actor.action_mask(obs_tensor))
        index = dist.logits.argmax(-1)
    if actor.n_continuous:  # the flat box action, split (predict gives tuples or dicts)
        box_actions, _ = model.policy.predict(obs, deterministic=True)
        env_space = _env_action_space(model)
        start = MixedLayout(env_space).start if isinstance(env_space, (spaces.Tuple, spaces.Dict)) else 0
        n_int = len(dist.nvec)
        return {
            "index": index.numpy(),
            "integer_action": as_integers(box_actions[:, :n_int], dist.nvec) + start,
            "continuous_action": box_actions[:, n_int:],
            "valid": np.ones(len(observations), dtype=bool),
        }
    actions, _ = model.predict(obs, deterministic=True)
    actions = np.asarray(actions)
    if isinstance(model.action_space, IntegerBox) and not np.issubdtype(actions.dtype, np.integer):
        actions = as_integers(actions, dist.nvec)  # stock SAC on an IntegerBox: the integers its wrapper hands on
    return {"index": index.numpy(), "action": actions, "valid": np.ones(len(observations), dtype=bool)}


def check_onnx(
    onnx_path: str | Path,
    model: BaseAlgorithm,
    normalization: ObservationNormalization | None = None,
    n_observations: int = 1000,
    seed: int = 0,
) -> dict[str, Any]:
    """
    Run the graph with onnxruntime and compare it with the PyTorch policy.

    Observations are drawn from the observation space (a Box with infinite bounds is sampled as SB3 does,
    from a normal law), then fed raw to the graph and, normalized, to ``model.predict``. Observations with a
    NaN or an infinity must come out flagged: ``valid`` False, ``index`` -1, float actions NaN.

    :param onnx_path: the exported graph
    :param model: the model it was exported from
    :param normalization: the statistics it was exported with
    :param n_observations: how many observations to compare
    :param seed: seed of the observation space's sampler
    :return: ``n_observations``, ``integer_mismatches`` (observations with some integer output different: must
        be 0) and ``max_float_error`` (largest difference of a float output: a Box env's grid value, the
        continuous part of a mixed policy)
    :raises AssertionError: some integer differs, or a non-finite observation is not flagged
    """
    import onnxruntime

    space = model.observation_space
    masks = None
    if is_masked_space(space):  # random masks, each dimension with at least one feasible integer
        assert isinstance(space, spaces.Dict)
        space = space.spaces[OBSERVATION_KEY]
        actor: Any = model.policy.actor
        nvec: np.ndarray = actor.action_dist.nvec
        rng = np.random.default_rng(seed)
        masks = rng.random((n_observations, int(nvec.sum()))) < 0.5
        bounds = mask_bounds(nvec)
        for k in range(len(nvec)):
            masks[np.arange(n_observations), bounds[k] + rng.integers(0, nvec[k], n_observations)] = True
    space.seed(seed)
    observations = np.stack([space.sample() for _ in range(n_observations)]).astype(np.float32)
    session = onnxruntime.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    names = [output.name for output in session.get_outputs()]

    def feed(obs: np.ndarray, mask: np.ndarray | None) -> dict[str, np.ndarray]:
        return {"observation": obs} if mask is None else {"observation": obs, MASK_KEY: mask}

    outputs = dict(zip(names, session.run(None, feed(observations, masks))))
    expected = reference_actions(model, observations, normalization, masks)
    mismatches = np.zeros(n_observations, dtype=bool)  # some integer differs for this observation
    error = 0.0  # largest difference of a float output
    for name in names:
        got, want = outputs[name], expected[name].reshape(outputs[name].shape)
        if np.issubdtype(want.dtype, np.integer) or want.dtype == bool:
            mismatches |= (got != want).reshape(n_observations, -1).any(axis=1)
        else:
            error = max(error, float(np.abs(got.astype(np.float64) - want).max()))
    report = {"n_observations": n_observations, "integer_mismatches": int(mismatches.sum()), "max_float_error": error}
    broken = np.repeat(observations[:1], 3, axis=0)  # one NaN, one +inf, one -inf entry
    for row, value in enumerate((np.nan, np.inf, -np.inf)):
        broken[row].reshape(-1)[row % broken[row].size] = value
    flagged = dict(zip(names, session.run(None, feed(broken, None if masks is None else masks[:3]))))
    unflagged = (
        flagged["valid"].any()
        or (flagged["index"] != -1).any()
        or any(
            np.isfinite(flagged[name]).any()
            for name in ("action", "continuous_action")
            if name in flagged and np.issubdtype(flagged[name].dtype, np.floating)
        )
    )
    if unflagged:
        raise AssertionError(f"the graph does not flag non-finite observations: {flagged}")
    if report["integer_mismatches"]:
        raise AssertionError(
            f"onnxruntime and PyTorch disagree on {report['integer_mismatches']} of {n_observations} observations: {report}"
        )
    return report


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m sb3_intsac.export",
        description="Export the deterministic integer policy of a run or a model to ONNX, checked with onnxruntime.",
    )
    parser.add_argument("run_or_model", help="a run folder of sb3_intsac.train (logs/<algo>/<env>_<N>) or a .zip model")
    parser.add_argument("--onnx", required=True, help="the .onnx file to write")
    parser.add_argument("--best", action="store_true", help="export the run's best_model.zip, not its final model")
    parser.add_argument("--vecnormalize", help="a vecnormalize.pkl to use instead of the run's own")
    parser.add_argument("--no-vecnormalize", action="store_true", help="ignore the run's observation statistics")
    parser.add_argument("--opset", type=int, default=DEFAULT_OPSET, help=f"ONNX opset (default {DEFAULT_OPSET})")
    parser.add_argument("--n-check", type=int, default=1000, help="observations compared with onnxruntime (0: skip)")
    args = parser.parse_args(argv)
    try:
        model_path, stats_path = find_run_files(args.run_or_model, best=args.best)
        if args.vecnormalize:
            stats_path = Path(args.vecnormalize)
        if args.no_vecnormalize:
            stats_path = None
        model = load_model(model_path)
        normalization = load_vec_normalize(stats_path) if stats_path is not None else None
    except (FileNotFoundError, TypeError, ValueError) as error:  # the input is not what export takes
        print(f"error: {error}", file=sys.stderr)
        return 2
    onnx_path = export_onnx(model, args.onnx, normalization, opset=args.opset)
    statistics = f" with the observation statistics of {stats_path}" if normalization else ""
    print(f"wrote {onnx_path} from {model_path}{statistics}")
    if args.n_check > 0:
        try:
            report = check_onnx(onnx_path, model, normalization, n_observations=args.n_check)
        except AssertionError as error:  # the graph does not do what the policy does
            print(f"error: {error}", file=sys.stderr)
            return 1
        print(
            f"onnxruntime matches PyTorch on {report['n_observations']} observations "
            f"(integer mismatches: {report['integer_mismatches']}, "
            f"largest float difference: {report['max_float_error']:.3g})"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
