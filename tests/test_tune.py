"""Tuning studies (``benchmarks.tune``): scored on the validation days, resumed, their params in every trial and the
entry they write."""

import argparse

import pytest
import yaml
from rl_zoo3.hyperparams_opt import HYPERPARAMS_SAMPLER

from sb3_intsac import samplers, zoo


def test_tuning_studies_score_on_validation_days_and_resume(tmp_path, powergym_data_env):
    import optuna

    from benchmarks import tune

    args = tune.parse_args(
        ["--envs", "PowerGym-13Bus-v0", "--trials", "3", "--storage-dir", str(tmp_path / "st"), "--out", str(tmp_path / "out")]
    )
    command = tune.optimize_command(args, "PowerGym-13Bus-v0", "intsac")
    # trials train on the fit days and are scored on the validation days: never on the test days
    assert command[command.index("--env-kwargs") + 1] == "load_profiles:'fit'"
    assert command[command.index("--eval-env-kwargs") + 1] == "load_profiles:'validation'"
    assert command[command.index("--max-total-trials") + 1] == "3" and "-optimize" in command
    assert tune.optimize_command(args, "PowerGym-13Bus-v0", "ppo")[4] == "ppo"  # the same budget for every algorithm
    # several workers share the study (the same journal and trial count) with their own sampler seeds
    second = tune.optimize_command(args, "PowerGym-13Bus-v0", "intsac", worker=1)
    assert second[second.index("--seed") + 1] == "1" and command[command.index("--seed") + 1] == "0"
    assert [a for a in second if a not in ("0", "1")] == [a for a in command if a not in ("0", "1")]

    # A study cut off by a kill: its running trial is marked failed (so it is replaced), the finished ones kept
    path = tmp_path / "st" / "intsac-PowerGym-13Bus-v0.log"
    path.parent.mkdir(parents=True)
    storage = optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(str(path)))
    study = optuna.create_study(
        study_name="intsac-PowerGym-13Bus-v0",
        storage=storage,
        direction="maximize",
        sampler=optuna.samplers.RandomSampler(seed=0),
    )
    study.set_user_attr("policy", "MlpPolicy")  # rl_zoo3 keeps the entry so, without its n_timesteps
    sampled = []
    for value in (-9.0, -6.0, None):  # the last one is left running
        trial = study.ask()
        sampled.append(samplers.sample_intsac_params(trial, 1, 1, {}))  # the launcher's own search space
        trial.suggest_categorical("normalize", samplers.NORMALIZE_CHOICES)
        if value is not None:
            study.tell(trial, value)
    assert tune.fail_stale_trials(path, "intsac-PowerGym-13Bus-v0") == 1
    study = optuna.load_study(study_name="intsac-PowerGym-13Bus-v0", storage=storage)
    states = [t.state for t in study.trials]
    assert states.count(optuna.trial.TrialState.COMPLETE) == 2 and states[-1] == optuna.trial.TrialState.FAIL
    summary = tune.write_study(tmp_path / "out", path, "intsac-PowerGym-13Bus-v0", "PowerGym-13Bus-v0", "intsac")
    assert summary["finished"] == 2 and summary["best"]["value"] == -6.0
    rows = (tmp_path / "out" / "intsac-PowerGym-13Bus-v0.csv").read_text().splitlines()
    assert rows[0].startswith("number,state,value,minutes,one_minus_gamma") and len(rows) == 3

    # The best trial as the launcher's YAML entry: read back through the launcher, it gives the trial's arguments
    config = tmp_path / "out" / "intsac-PowerGym-13Bus-v0.yml"
    assert config.read_text().startswith("# intsac-PowerGym-13Bus-v0: trial 1, validation return -6.000, the best of 2")
    entry = yaml.safe_load(config.read_text())["PowerGym-13Bus-v0"]
    zoo.check_entry(dict(entry), "intsac")
    assert entry["n_timesteps"] == tune.launcher_budget("PowerGym-13Bus-v0", "intsac") == 1e5  # the YAML entry's
    assert entry.get("normalize", False) == study.trials[1].params["normalize"]
    manager = zoo.IntegerExperimentManager(
        argparse.Namespace(n_bins=None), "intsac", "PowerGym-13Bus-v0", str(tmp_path / "logs"), config=str(config)
    )
    hyperparams, _ = manager.read_hyperparameters()
    assert zoo.evaluate_policy_kwargs(hyperparams.pop("policy_kwargs")) == sampled[1].pop("policy_kwargs")
    assert {key: hyperparams[key] for key in sampled[1]} == sampled[1]
    with pytest.raises(TypeError, match="cannot write"):
        tune.python_source(dict(features_extractor_class=object))

    # --top 2: the next best trial's entry too, under its number (to be scored again at a full budget)
    tune.write_study(tmp_path / "top", path, "intsac-PowerGym-13Bus-v0", "PowerGym-13Bus-v0", "intsac", top=2)
    assert sorted(p.name for p in (tmp_path / "top").glob("*.yml")) == [
        "intsac-PowerGym-13Bus-v0-trial0.yml",
        "intsac-PowerGym-13Bus-v0.yml",
    ]
    second = tmp_path / "top" / "intsac-PowerGym-13Bus-v0-trial0.yml"
    assert second.read_text().startswith(
        "# intsac-PowerGym-13Bus-v0: trial 0, validation return -9.000, number 2 by validation return of 2 finished trials"
    )
    manager = zoo.IntegerExperimentManager(
        argparse.Namespace(n_bins=None), "intsac", "PowerGym-13Bus-v0", str(tmp_path / "logs"), config=str(second)
    )
    hyperparams, _ = manager.read_hyperparameters()
    assert zoo.evaluate_policy_kwargs(hyperparams.pop("policy_kwargs")) == sampled[0].pop("policy_kwargs")
    assert {key: hyperparams[key] for key in sampled[0]} == sampled[0]
    with pytest.raises(ValueError, match=r"no complete trial 2 \(complete: 0, 1\)"):  # trial 2 failed
        tune.tuned_entry(path, "intsac-PowerGym-13Bus-v0", "PowerGym-13Bus-v0", "intsac", trial=2)


@pytest.mark.parametrize(
    "recorded, kept",
    [
        (
            "/opt/envs/x/bin/python3.11 -m sb3_intsac.train --algo intsac -params gamma:0.9",
            "python -m sb3_intsac.train --algo intsac -params gamma:0.9",
        ),
        ("C:\\envs\\x\\python.exe -m sb3_intsac.train --algo intsac", "python -m sb3_intsac.train --algo intsac"),
        ("/srv/my envs/bin/python -m sb3_intsac.train --algo intsac", "python -m sb3_intsac.train --algo intsac"),
        ("python -m sb3_intsac.train --algo ppo", "python -m sb3_intsac.train --algo ppo"),
    ],
)
def test_tuning_studies_record_a_command_without_the_interpreters_path(tmp_path, recorded, kept):
    import optuna

    from benchmarks import tune

    path = tmp_path / "intsac-PowerGym-13Bus-v0.log"
    storage = optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(str(path)))
    study = optuna.create_study(study_name="intsac-PowerGym-13Bus-v0", storage=storage, direction="maximize")
    study.set_user_attr("command", recorded)  # as rl_zoo3 records it: sys.orig_argv, the interpreter first
    study.set_user_attr("policy", "MlpPolicy")
    assert tune.path_free_command(path, "intsac-PowerGym-13Bus-v0") == (recorded != kept)
    study = optuna.load_study(study_name="intsac-PowerGym-13Bus-v0", storage=storage)
    assert study.user_attrs == {"command": kept, "policy": "MlpPolicy"}
    assert tune.path_free_command(path, "intsac-PowerGym-13Bus-v0") is False  # once is enough
    if "-params" in kept:  # the --params check reads the same attribute
        tune.check_study_params(study, "intsac-PowerGym-13Bus-v0", [("gamma", 0.9)])


def test_tuning_params_reach_every_trial_and_the_entry(tmp_path, powergym_data_env):
    import optuna

    from benchmarks import tune

    args = tune.parse_args(
        [
            "--envs",
            "PowerGym-13Bus-v0",
            "--params",
            "env_wrapper=sb3_intsac.wrappers.FiniteHorizon",
            "--discount-range",
            "0.8",
            "0.9999",
            "--storage-dir",
            str(tmp_path),
            "--out",
            str(tmp_path),
        ]
    )
    command = tune.optimize_command(args, "PowerGym-13Bus-v0", "ppo")
    assert command[-2:] == ["-params", "env_wrapper:'sb3_intsac.wrappers.FiniteHorizon'"]  # rl_zoo3's syntax, last
    assert command[command.index("--discount-range") + 1 :][:2] == ["0.8", "0.9999"]

    path = tmp_path / "ppo-PowerGym-13Bus-v0.log"
    storage = optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(str(path)))
    study = optuna.create_study(
        study_name="ppo-PowerGym-13Bus-v0",
        storage=storage,
        direction="maximize",
        sampler=optuna.samplers.RandomSampler(seed=0),
    )
    for key, value in dict(policy="MlpPolicy", command=" ".join(command)).items():
        study.set_user_attr(key, value)  # as rl_zoo3 records them
    trial = study.ask()
    HYPERPARAMS_SAMPLER["ppo"](trial, 1, 1, {})
    study.tell(trial, -7.0)
    entry = tune.tuned_entry(path, "ppo-PowerGym-13Bus-v0", "PowerGym-13Bus-v0", "ppo", args.params)
    assert entry["env_wrapper"] == "sb3_intsac.wrappers.FiniteHorizon" and entry["policy"] == "MlpPolicy"
    config = tune.write_entry(tmp_path, path, "ppo-PowerGym-13Bus-v0", "PowerGym-13Bus-v0", "ppo", args.params)
    manager = zoo.IntegerExperimentManager(
        argparse.Namespace(n_bins=None), "ppo", "PowerGym-13Bus-v0", str(tmp_path / "logs"), config=str(config)
    )
    hyperparams, _ = manager.read_hyperparameters()
    assert hyperparams["env_wrapper"] == ["sb3_intsac.wrappers.FiniteHorizon"]  # the launcher's list of wrappers
    # an entry is never written with other --params than its study's trials ran with
    for other in ([], [("env_wrapper", "sb3_intsac.wrappers.Discretize")]):
        with pytest.raises(ValueError, match="was not run with these --params"):
            tune.tuned_entry(path, "ppo-PowerGym-13Bus-v0", "PowerGym-13Bus-v0", "ppo", other)
