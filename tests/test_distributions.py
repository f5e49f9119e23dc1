"""The padded MultiDiscrete distribution gives SB3's / sb3-contrib's values (agents.distributions)."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from sb3_contrib.common.maskable.distributions import MaskableMultiCategoricalDistribution
from stable_baselines3.common.distributions import MultiCategoricalDistribution

from agents.distributions import (
    PaddedMaskableMultiCategoricalDistribution,
    PaddedMultiCategoricalDistribution,
    padding_index,
    use_padded_distribution,
)

DIMS = [4, 3] * 12  # the standard env's MultiDiscrete
ODD_DIMS = [2, 5, 1, 3]  # uneven sizes and a single-choice component


def _logits(dims: list[int], batch: int, seed: int, scale: float = 3.0) -> th.Tensor:
    g = th.Generator().manual_seed(seed)
    return (scale * th.randn(batch, sum(dims), generator=g)).requires_grad_(True)


def _actions(dims: list[int], batch: int, seed: int, masks: np.ndarray | None = None) -> th.Tensor:
    rng = np.random.default_rng(seed)
    out = np.zeros((batch, len(dims)), np.int64)
    off = np.concatenate([[0], np.cumsum(dims)[:-1]])
    for k, n in enumerate(dims):
        for b in range(batch):
            allowed = np.arange(n) if masks is None else np.flatnonzero(masks[b, off[k]:off[k] + n])
            out[b, k] = rng.choice(allowed)
    return th.as_tensor(out)


def _masks(dims: list[int], batch: int, seed: int) -> np.ndarray:
    """Random masks with at least one allowed choice per component (as the env's)."""
    rng = np.random.default_rng(seed)
    m = rng.random((batch, sum(dims))) < 0.6
    off = np.concatenate([[0], np.cumsum(dims)[:-1]])
    for k, n in enumerate(dims):
        for b in range(batch):
            if not m[b, off[k]:off[k] + n].any():
                m[b, off[k] + rng.integers(n)] = True
    return m


def test_padding_index_lays_out_the_flat_logits():
    index, valid = padding_index(ODD_DIMS)
    assert index.shape == valid.shape == (4, 5)
    assert valid.sum(dim=1).tolist() == ODD_DIMS
    assert index[valid].tolist() == list(range(sum(ODD_DIMS)))
    with pytest.raises(ValueError, match="action_dims"):
        padding_index([3, 0])


@pytest.mark.parametrize("dims", [DIMS, ODD_DIMS])
def test_log_prob_entropy_mode_and_gradients_equal_sb3(dims):
    logits = _logits(dims, 64, 1)
    actions = _actions(dims, 64, 2)
    ref = MultiCategoricalDistribution(dims).proba_distribution(logits)
    new = PaddedMultiCategoricalDistribution(dims).proba_distribution(logits)
    lp_ref, lp_new = ref.log_prob(actions), new.log_prob(actions)
    h_ref, h_new = ref.entropy(), new.entropy()
    th.testing.assert_close(lp_new, lp_ref, rtol=1e-5, atol=1e-5)
    th.testing.assert_close(h_new, h_ref, rtol=1e-5, atol=1e-5)
    assert th.equal(new.mode(), ref.mode())
    g_ref, = th.autograd.grad((lp_ref.sum() + 0.3 * h_ref.sum()), logits)
    g_new, = th.autograd.grad((lp_new.sum() + 0.3 * h_new.sum()), logits)
    th.testing.assert_close(g_new, g_ref, rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("dims", [DIMS, ODD_DIMS])
def test_masked_values_equal_sb3_contrib(dims):
    logits = _logits(dims, 64, 3)
    masks = _masks(dims, 64, 4)
    actions = _actions(dims, 64, 5, masks)
    ref = MaskableMultiCategoricalDistribution(dims).proba_distribution(logits)
    new = PaddedMaskableMultiCategoricalDistribution(dims).proba_distribution(logits)
    ref.apply_masking(masks)
    new.apply_masking(masks)
    lp_ref, lp_new = ref.log_prob(actions), new.log_prob(actions)
    h_ref, h_new = ref.entropy(), new.entropy()
    th.testing.assert_close(lp_new, lp_ref, rtol=1e-5, atol=1e-4)
    th.testing.assert_close(h_new, h_ref, rtol=1e-5, atol=1e-5)
    assert th.equal(new.mode(), ref.mode())
    g_ref, = th.autograd.grad((lp_ref.sum() + 0.3 * h_ref.sum()), logits)
    g_new, = th.autograd.grad((lp_new.sum() + 0.3 * h_new.sum()), logits)
    th.testing.assert_close(g_new, g_ref, rtol=1e-4, atol=1e-5)
    # masks removed: the unmasked values come back
    new.apply_masking(None)
    plain = MultiCategoricalDistribution(dims).proba_distribution(logits)
    th.testing.assert_close(new.entropy(), plain.entropy(), rtol=1e-5, atol=1e-5)


def test_samples_follow_the_probabilities_and_respect_masks():
    dims = ODD_DIMS
    logits = th.tensor([[0.0, 1.0, -1.0, 0.5, 2.0, 0.0, 0.0, 3.0, 1.0, 1.0, 0.0]]).repeat(40000, 1)
    masks = np.ones((40000, sum(dims)), bool)
    masks[:, 4] = False   # component 1, choice 2 (the likeliest) masked
    masks[:, 7:10] = [False, False, False]  # component 3: every choice masked -> uniform, as sb3-contrib
    th.manual_seed(0)
    dist = PaddedMaskableMultiCategoricalDistribution(dims).proba_distribution(logits)
    dist.apply_masking(masks)
    a = dist.sample().numpy()
    assert a.shape == (40000, 4)
    for k, n in enumerate(dims):
        assert a[:, k].min() >= 0 and a[:, k].max() < n  # never a padding slot
    assert not (a[:, 1] == 2).any()
    ref = MaskableMultiCategoricalDistribution(dims).proba_distribution(logits[:1])
    ref.apply_masking(masks[:1])
    for k, (d, n) in enumerate(zip(ref.distributions, dims)):
        freq = np.bincount(a[:, k], minlength=n) / len(a)
        p = d.probs[0].detach().numpy()
        # 40,000 draws: the standard error of a frequency is <= 0.0025
        np.testing.assert_allclose(freq, p, atol=0.012)


def test_use_padded_distribution_swaps_policies_of_both_algorithms():
    from gymnasium import spaces
    from sb3_contrib.common.maskable.policies import MaskableActorCriticPolicy
    from stable_baselines3.common.policies import ActorCriticPolicy

    obs = spaces.Box(-1, 1, (6,), np.float32)
    for cls, padded in ((ActorCriticPolicy, PaddedMultiCategoricalDistribution),
                        (MaskableActorCriticPolicy, PaddedMaskableMultiCategoricalDistribution)):
        pol = cls(obs, spaces.MultiDiscrete(ODD_DIMS), lambda _: 1e-3)
        x = th.as_tensor(np.random.default_rng(0).normal(size=(16, 6)), dtype=th.float32)
        a_ref = pol.get_distribution(x).mode()
        assert use_padded_distribution(pol)
        assert isinstance(pol.action_dist, padded)
        assert th.equal(pol.get_distribution(x).mode(), a_ref)
        _, lp, ent = pol.evaluate_actions(x, a_ref)
        assert lp.shape == ent.shape == (16,)
        assert use_padded_distribution(pol)  # idempotent
    box = ActorCriticPolicy(obs, spaces.Box(-1, 1, (2,), np.float32), lambda _: 1e-3)
    assert not use_padded_distribution(box)


def test_no_parameters_is_a_clear_error():
    with pytest.raises(RuntimeError, match="proba_distribution"):
        PaddedMultiCategoricalDistribution(DIMS).entropy()
    with pytest.raises(RuntimeError, match="proba_distribution"):
        PaddedMaskableMultiCategoricalDistribution(DIMS).apply_masking(None)


def test_training_uses_the_padded_distribution_and_stays_reproducible(tmp_path, monkeypatch):
    from safetensors.torch import load_file

    from agents.training import train

    calls = []
    original = PaddedMaskableMultiCategoricalDistribution.proba_distribution

    def counted(self, action_logits):
        calls.append(action_logits.shape[0])
        return original(self, action_logits)

    monkeypatch.setattr(PaddedMaskableMultiCategoricalDistribution, "proba_distribution", counted)
    hp = {"n_steps": 16, "batch_size": 16, "n_epochs": 2, "policy_kwargs": {"net_arch": [16]}}
    kw = dict(n_envs=2, hyperparams=hp, env_kwargs={"horizon_months": 8, "max_episode_steps": 8}, eval_freq=0,
              eval_episodes=1, progress=False, tensorboard=False, torch_threads=1)
    env = "tunnelgym/TunnelMaintenanceSmall-v1"
    runs = [train("maskable-ppo", env, 64, 3, tmp_path / f"r{i}", **kw) for i in range(2)]
    assert 16 in calls and 2 in calls  # updates (batches of 16) and rollouts (2 envs) went through it
    a, b = (load_file(str(r.policy_path.with_suffix(".safetensors"))) for r in runs)
    assert a.keys() == b.keys() and all(th.equal(a[k], b[k]) for k in a)  # same seed, same weights
    calls.clear()
    train("maskable-ppo", env, 96, 3, tmp_path / "r0", resume=True, **kw)
    assert 16 in calls  # a resumed run is swapped again
