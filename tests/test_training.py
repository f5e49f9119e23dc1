"""PPO / MaskablePPO training: a short run completes, checkpoints, resumes and evaluates."""

import json

import numpy as np
import pytest

import tunnelgym  # noqa: F401

pytest.importorskip("sb3_contrib")

from agents.evaluation import evaluate_policy_episodes  # noqa: E402
from agents.policy_io import load_policy  # noqa: E402
from agents.training import latest_checkpoint, load_hyperparameters, read_learning_curve, train  # noqa: E402
from tunnelgym.cli import main  # noqa: E402

SMALL = "tunnelgym/TunnelMaintenanceSmall-v1"
KW = {"horizon_months": 12, "max_episode_steps": 12}
HP = {"n_steps": 100, "batch_size": 100, "n_epochs": 2, "learning_rate": "lin_3e-4",
      "policy_kwargs": {"net_arch": [32, 32], "activation_fn": "tanh"},
      "normalize": {"norm_obs": True, "norm_reward": True}}


def _train(tmp_path, steps, resume=False, **kw):
    args = dict(n_envs=2, hyperparams=HP, env_kwargs=KW, eval_freq=600, eval_episodes=2, eval_seed=50,
                checkpoint_freq=600, progress=False, tensorboard=False, torch_threads=1)
    args.update(kw)
    return train("maskable-ppo", SMALL, steps, 0, tmp_path / "run", resume=resume, **args)


def _same_rows(a, b):
    """Rows equal value for value, NaN equal to NaN (a plain run's lagrange_multiplier)."""
    return len(a) == len(b) and all(
        r.keys() == q.keys() and all(r[k] == q[k] or (np.isnan(r[k]) and np.isnan(q[k])) for k in r)
        for r, q in zip(a, b))


def test_run_checkpoints_resumes_and_evaluates(tmp_path):
    r1 = _train(tmp_path, 1000)
    assert r1.timesteps == 1000  # 5 rollouts of 100 x 2
    ck = latest_checkpoint(r1.run_dir)
    assert ck is not None and ck[2] == 1000 and ck[1] is not None
    curve1 = read_learning_curve(r1.run_dir)
    assert [row["timesteps"] for row in curve1] == [600.0, 1000.0]
    r2 = _train(tmp_path, 2000, resume=True)
    assert r2.timesteps == 2000
    curve2 = read_learning_curve(r2.run_dir)
    assert _same_rows(curve2[:2], curve1) and curve2[-1]["timesteps"] == 2000.0 and len(curve2) >= 3
    assert latest_checkpoint(r2.run_dir)[2] == 2000
    # the final policy loads without pickle and evaluates on fixed seeds like any policy
    policy = load_policy(r2.policy_path)
    assert json.loads(r2.policy_path.read_text())["training"]["timesteps"] == 2000
    s1 = evaluate_policy_episodes(policy, SMALL, 2, 50, env_kwargs=KW)
    # the learning curve's last point was measured on the same seeds with the same weights
    assert np.isclose(s1.cost.mean(), curve2[-1]["mean_cost"], rtol=1e-9)
    assert r2.best_path is not None and load_policy(r2.best_path) is not None


def test_interruption_leaves_a_checkpoint_to_resume(tmp_path, monkeypatch):
    from tunnelgym.env import TunnelMaintenanceEnv

    calls = {"n": 0}
    step = TunnelMaintenanceEnv.step

    def interrupted(self, action):
        calls["n"] += 1
        if calls["n"] == 350:
            raise KeyboardInterrupt
        return step(self, action)

    monkeypatch.setattr(TunnelMaintenanceEnv, "step", interrupted)
    with pytest.raises(KeyboardInterrupt):
        _train(tmp_path, 1000, eval_freq=0)
    ck = latest_checkpoint(tmp_path / "run")
    assert ck is not None and 200 <= ck[2] < 1000  # written on the interrupt, at the last whole step count
    monkeypatch.setattr(TunnelMaintenanceEnv, "step", step)
    r = _train(tmp_path, 1000, resume=True, eval_freq=0)
    assert r.timesteps >= 1000


def test_resume_checks_and_refusals(tmp_path):
    with pytest.raises(ValueError, match="no checkpoint"):
        _train(tmp_path, 200, resume=True)
    _train(tmp_path, 200, eval_freq=0)
    with pytest.raises(ValueError, match="already holds checkpoints"):
        _train(tmp_path, 400, eval_freq=0)
    with pytest.raises(ValueError, match="n_envs"):
        _train(tmp_path, 400, resume=True, n_envs=4, eval_freq=0)
    with pytest.raises(ValueError, match="algo='dqn'"):
        train("dqn", SMALL, 100, 0, tmp_path / "x")
    with pytest.raises(ValueError, match="not a registered id"):
        train("ppo", "tunnelgym/Nope-v0", 100, 0, tmp_path / "x")
    with pytest.raises(ValueError, match="learning_rate"):
        _train(tmp_path / "lr", 200, hyperparams=dict(HP, learning_rate="fast"))
    with pytest.raises(ValueError, match="activation_fn"):
        _train(tmp_path / "act", 200, hyperparams=dict(HP, policy_kwargs={"activation_fn": "sigmoidal"}))


def test_shipped_hyperparameters_cover_every_id():
    for algo in ("ppo", "maskable-ppo"):
        for env_id in tunnelgym.ENV_IDS:
            hp = load_hyperparameters(algo, env_id)
            assert hp["policy"] == "MlpPolicy" and hp["n_steps"] * hp["n_envs"] % hp["batch_size"] == 0


def test_cli_train_and_resume(tmp_path, capsys):
    import yaml

    hp = tmp_path / "hp.yml"
    hp.write_text(yaml.safe_dump({SMALL: HP}))
    args = ["train", "--algo", "ppo", "--env", SMALL, "--timesteps", "400", "--n-envs", "2", "--out",
            str(tmp_path / "cli"), "--hyperparams", str(hp), "--horizon-months", "12", "--eval-freq", "0",
            "--eval-episodes", "1", "--no-progress", "--no-tensorboard", "--json"]
    assert main(args) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["timesteps"] == 400 and out["policy"].endswith("policy.json")
    assert main(args) == 2
    assert "already holds checkpoints" in capsys.readouterr().err
    args[args.index("400")] = "600"
    assert main(args + ["--resume"]) == 0
    assert json.loads(capsys.readouterr().out)["timesteps"] == 600


def test_diverged_weights_stop_training_by_name_and_keep_the_last_checkpoint(tmp_path, monkeypatch):
    import torch

    from agents import training

    r1 = _train(tmp_path, 400)
    ck = latest_checkpoint(r1.run_dir)
    before = ck[0].read_bytes()
    real_train = None

    def poison(self, *a, **kw):  # an update that blows the weights up
        real_train(self, *a, **kw)
        with torch.no_grad():
            next(self.policy.parameters()).fill_(float("nan"))

    from sb3_contrib import MaskablePPO

    real_train = MaskablePPO.train
    monkeypatch.setattr(MaskablePPO, "train", poison)
    with pytest.raises(training.TrainingDivergedError, match=r"holds NaN or inf after \d+ env steps"):
        _train(tmp_path, 1200, resume=True)
    # the newest checkpoint is still the last finite one
    assert latest_checkpoint(r1.run_dir)[0].read_bytes() == before
    # the distributions' argument checks are restored after the run
    assert torch.distributions.Distribution._validate_args is True


def test_check_finite_weights_names_the_tensor():
    import torch

    from agents.training import TrainingDivergedError, check_finite_weights

    net = torch.nn.Sequential(torch.nn.Linear(2, 2))
    check_finite_weights(net, 0)
    with torch.no_grad():
        net[0].bias[1] = float("inf")
    with pytest.raises(TrainingDivergedError, match="'0.bias'"):
        check_finite_weights(net, 7)
