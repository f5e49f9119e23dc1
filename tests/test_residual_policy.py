"""Residual policies: the untrained policy is its teacher; save/load, training, refusals."""

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import tunnelgym  # noqa: F401

pytest.importorskip("sb3_contrib")
pytest.importorskip("safetensors")

import torch  # noqa: E402

from agents.policy_io import PolicyFileError, load_policy  # noqa: E402
from agents.policy_spec import policy_spec, teacher_spec  # noqa: E402
from agents.residual_policy import (  # noqa: E402
    DEFAULT_PRIOR_LOGIT,
    MaskableResidualActorCriticPolicy,
    ResidualActorCriticPolicy,
)
from agents.training import load_hyperparameters, make_training_env, train  # noqa: E402

SMALL = "tunnelgym/TunnelMaintenanceSmall-v1"
KW = {"horizon_months": 12, "max_episode_steps": 12}


@pytest.fixture(scope="module")
def tuned_teacher(tmp_path_factory):
    """A tuned-heuristic file for the small env (practice-rules with other thresholds): a teacher
    given by file, as the hyperparameter files name one."""
    from agents.heuristics import PracticeRules
    from agents.optimise import OptimisationResult

    defaults = {k: v[0] for k, v in PracticeRules.param_specs().items()}
    best = dict(defaults, shim_chord_mm=1.0, level1_chord_mm=9.0, grout_reserve_mm=12.0)   # works early on
    res = OptimisationResult(heuristic="practice-rules", env_id=SMALL, env_kwargs={}, seed=0, n_episodes=1,
                             n_trials=1, sampler="tpe", searched=["shim_chord_mm"], best_params=best,
                             best_value=1.0, default_params=defaults, default_value=2.0)
    path = tmp_path_factory.mktemp("teacher") / "tuned-practice-rules-small.json"
    res.to_json(path)
    return str(path)


def _episode(env, actor, seed, maskable):
    """(observations, masks, actor's actions) along the episode the actor plays."""
    obs, masks, acts = [], [], []
    o, _ = env.reset(seed=seed)
    done = False
    while not done:
        m = env.unwrapped.action_masks()
        a = actor(o, m if maskable else None)
        obs.append(o), masks.append(m), acts.append(a)
        o, _, term, trunc, _ = env.step(a)
        done = term or trunc
    return np.array(obs), np.array(masks), np.array(acts)


@pytest.mark.parametrize("cls,maskable", [(MaskableResidualActorCriticPolicy, True),
                                          (ResidualActorCriticPolicy, False)])
def test_untrained_policy_acts_as_its_teacher(cls, maskable, tuned_teacher):
    TEACHER = tuned_teacher
    env = gym.make(SMALL, **KW)
    pol = cls(env.observation_space, env.action_space, lambda _: 1e-3, net_arch=[32],
              teacher=teacher_spec(TEACHER))
    teacher = policy_spec(TEACHER).build(env)
    assert pol.teacher.params == teacher.params
    assert float(pol.prior_logit.detach()) == DEFAULT_PRIOR_LOGIT
    assert any(p is pol.prior_logit for p in pol.optimizer.param_groups[0]["params"])  # c is learnt

    def mine(o, m):
        kw = {"action_masks": m} if maskable else {}
        return pol.predict(o, deterministic=True, **kw)[0]

    for seed in (3, 4):
        obs, masks, acts = _episode(env, mine, seed, maskable)
        want = teacher.predict(obs, action_masks=masks if maskable else None)[0]
        np.testing.assert_array_equal(acts, want)
        assert acts[:, 1::2].any()  # the teacher does works in these episodes: the check has teeth


def test_logits_are_the_network_plus_the_prior():
    env = gym.make(SMALL, **KW)
    pol = ResidualActorCriticPolicy(env.observation_space, env.action_space, lambda _: 1e-3, net_arch=[8],
                                    teacher=teacher_spec("practice-rules"), prior_logit=2.5)
    obs = np.stack([env.reset(seed=s)[0] for s in range(4)])
    x = torch.as_tensor(obs)
    with torch.no_grad():
        dist = pol.get_distribution(x)
        latent = pol.mlp_extractor.forward_actor(pol.extract_features(x))
        net = pol.action_net(latent).numpy()
    a_t = pol.teacher.predict(obs)[0]
    onehot = np.zeros_like(net)
    offsets = np.concatenate([[0], np.cumsum(env.action_space.nvec)[:-1]])
    for b in range(4):
        onehot[b, offsets + a_t[b]] = 1.0
    want = torch.log_softmax(torch.as_tensor(net + 2.5 * onehot).split(list(env.action_space.nvec), 1)[0], 1)
    got = dist._log_p[:, 0, :4] if hasattr(dist, "_log_p") else dist.distribution[0].logits
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-5)


def test_bad_teachers_and_prior_are_refused(tmp_path):
    env = gym.make(SMALL, **KW)
    args = (env.observation_space, env.action_space, lambda _: 1e-3)
    with pytest.raises(ValueError, match="needs policy_kwargs.teacher"):
        ResidualActorCriticPolicy(*args)
    with pytest.raises(ValueError, match="prior_logit=-1"):
        ResidualActorCriticPolicy(*args, teacher=teacher_spec("practice-rules"), prior_logit=-1.0)
    with pytest.raises(ValueError, match="is neither a heuristic"):
        teacher_spec("no-such-policy")
    # the class takes the teacher as data: a name is resolved first (agents.policy_spec.teacher_spec)
    with pytest.raises(TypeError, match="agents.policy_spec.teacher_spec"):
        ResidualActorCriticPolicy(*args, teacher="practice-rules")
    with pytest.raises(ValueError, match="teacher heuristic 'oracle' is unknown"):
        ResidualActorCriticPolicy(*args, teacher={"heuristic": "oracle", "params": {}})
    hp = {"policy": "ResidualPolicy", "n_steps": 12, "batch_size": 12, "n_epochs": 1,
          "policy_kwargs": {"net_arch": [8], "teacher": "practice-rules"}, "normalize": True}
    with pytest.raises(ValueError, match="norm_obs must be false"):
        train("maskable-ppo", SMALL, 24, 0, tmp_path / "r1", n_envs=2, hyperparams=hp, progress=False)
    with pytest.raises(ValueError, match="are for policy: ResidualPolicy"):
        train("maskable-ppo", SMALL, 24, 0, tmp_path / "r2", n_envs=2, progress=False,
              hyperparams={"policy": "MlpPolicy", "policy_kwargs": {"teacher": "practice-rules"}})


def test_training_checkpoint_resume_save_and_reload(tmp_path, tuned_teacher):
    TEACHER = tuned_teacher
    hp = {"policy": "ResidualPolicy", "n_steps": 24, "batch_size": 24, "n_epochs": 2,
          "policy_kwargs": {"net_arch": [16], "activation_fn": "tanh", "teacher": TEACHER},
          "normalize": {"norm_obs": False, "norm_reward": True}}
    kw = dict(n_envs=2, hyperparams=hp, env_kwargs=KW, eval_freq=0, eval_episodes=1, checkpoint_freq=48,
              progress=False, tensorboard=False, torch_threads=1)
    r = train("maskable-ppo", SMALL, 96, 0, tmp_path / "run", **kw)
    r2 = train("maskable-ppo", SMALL, 144, 0, tmp_path / "run", resume=True, **kw)
    assert (r.timesteps, r2.timesteps) == (96, 144)
    meta = json.loads(Path(r2.policy_path).read_text())
    assert meta["architecture"] == "residual" and meta["teacher"] == teacher_spec(TEACHER)
    with pytest.raises(ValueError, match="is a learnt policy"):
        teacher_spec(r2.policy_path)
    loaded = load_policy(r2.policy_path, env=gym.make(SMALL, **KW))
    assert isinstance(loaded.policy, MaskableResidualActorCriticPolicy)
    from sb3_contrib import MaskablePPO

    from agents.training import latest_checkpoint

    model = MaskablePPO.load(str(latest_checkpoint(tmp_path / "run")[0]))
    env = gym.make(SMALL, **KW)
    obs, masks, _ = _episode(env, lambda o, m: env.action_space.sample(), 7, True)
    np.testing.assert_array_equal(loaded.predict(obs, action_masks=masks)[0],
                                  model.predict(obs, deterministic=True, action_masks=masks)[0])
    # a teacher the loader does not know is refused
    meta["teacher"] = {"heuristic": "oracle", "params": {}}
    Path(r2.policy_path).write_text(json.dumps(meta))
    with pytest.raises(PolicyFileError, match="teacher="):
        load_policy(r2.policy_path)


def test_shipped_residual_hyperparameters_build_a_policy_for_every_id():
    path = Path(__file__).resolve().parents[1] / "agents" / "hyperparams" / "maskable-ppo-residual.yml"
    for env_id in tunnelgym.ENV_IDS:
        hp = load_hyperparameters("maskable-ppo", env_id, path)
        assert hp["policy"] == "ResidualPolicy" and hp["normalize"]["norm_obs"] is False
        assert hp["n_steps"] * hp["n_envs"] % hp["batch_size"] == 0
        env = gym.make(env_id, horizon_months=2, max_episode_steps=2)
        pk = dict(hp["policy_kwargs"])
        pk.pop("activation_fn")
        pk["teacher"] = teacher_spec(pk["teacher"])  # the file names it; training resolves it so
        pol = MaskableResidualActorCriticPolicy(env.observation_space, env.action_space, lambda _: 1e-4, **pk)
        assert pol.teacher.n_sections == env.unwrapped.n_sections


def test_make_training_env_keeps_raw_observations_for_the_teacher():
    from stable_baselines3.common.vec_env import VecNormalize

    venv = VecNormalize(make_training_env(SMALL, 1, 0, KW), norm_obs=False)
    o = venv.reset()
    env = gym.make(SMALL, **KW)
    np.testing.assert_array_equal(o[0], env.reset(seed=0)[0])


def test_critic_warmup_freezes_the_actor_only(tmp_path, monkeypatch, tuned_teacher):
    TEACHER = tuned_teacher
    import agents.training as training

    snapshots = []
    original = training.freeze_actor

    def spy(policy, frozen):
        original(policy, frozen)
        snapshots.append((frozen, {k: v.detach().clone() for k, v in policy.state_dict().items()}))

    monkeypatch.setattr(training, "freeze_actor", spy)
    hp = {"policy": "ResidualPolicy", "n_steps": 12, "batch_size": 12, "n_epochs": 2, "critic_warmup_steps": 48,
          "policy_kwargs": {"net_arch": [16], "activation_fn": "tanh", "teacher": TEACHER},
          "normalize": {"norm_obs": False, "norm_reward": True}}
    train("maskable-ppo", SMALL, 96, 0, tmp_path / "run", n_envs=2, hyperparams=hp, env_kwargs=KW, eval_freq=0,
          eval_episodes=1, progress=False, tensorboard=False, torch_threads=1)
    assert [f for f, _ in snapshots] == [True, True, False, False]  # rollouts of 24 steps: 0, 24 | 48, 72
    actor = [k for k in snapshots[0][1] if k.startswith(("action_net", "mlp_extractor.policy_net", "prior_logit"))]
    critic = [k for k in snapshots[0][1] if k.startswith(("value_net", "mlp_extractor.value_net"))]
    assert actor and critic
    a, b, c = snapshots[0][1], snapshots[2][1], snapshots[3][1]   # before training, after warm-up, after more
    assert all(torch.equal(a[k], b[k]) for k in actor)            # the warm-up moved no actor weight
    assert any(not torch.equal(a[k], b[k]) for k in critic)       # but the critic
    assert any(not torch.equal(b[k], c[k]) for k in actor)        # and the actor moves after it
    with pytest.raises(ValueError, match="critic_warmup_steps=-1 is invalid"):
        train("maskable-ppo", SMALL, 24, 0, tmp_path / "bad", n_envs=2, hyperparams=dict(hp, critic_warmup_steps=-1),
              progress=False)
