"""PPO and MaskablePPO training on tunnelgym envs, with checkpoints that survive interruption.

::

    result = train("maskable-ppo", "tunnelgym/TunnelMaintenanceSmall-v1", timesteps=200_000,
                   seed=0, out_dir="runs/small-s0")
    result = train(..., resume=True)        # continues from the newest checkpoint in out_dir

A run directory holds::

    run.json                     the resolved configuration (checked on --resume)
    checkpoints/ckpt_<T>.zip     model at T timesteps, and ckpt_<T>_vecnormalize.pkl, written
                                 atomically every checkpoint_freq steps, on Ctrl-C and at the end
                                 (the newest keep_checkpoints are kept); these are SB3's own
                                 pickled files, for resuming runs you made yourself
    eval.csv                     learning curve: mean cost over fixed evaluation seeds
    best.{json,safetensors}      the policy with the lowest evaluation cost so far
    policy.{json,safetensors}    the final policy (agents.policy_io: no pickle)
    tb/                          tensorboard logs;  monitor/  SB3 Monitor CSVs of training episodes

Hyperparameters come from ``agents/hyperparams/<algo>.yml`` keyed by env id (rl-baselines3-zoo
style; see the file's header for the keys) or from a file of the same form. The evaluation runs
``eval_episodes`` episodes with reset seeds ``eval_seed, eval_seed + 1, ...`` every
``eval_freq`` steps through :func:`agents.evaluation.evaluate_policy_episodes`, so every point
of the learning curve is measured on the same episodes.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os
import re
import sys
import time
from dataclasses import dataclass
from functools import partial
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import yaml

if TYPE_CHECKING:
    from stable_baselines3.common.vec_env import VecEnv

from .architectures import POLICY_NAMES
from .evaluation import _check_int
from .policy_io import ALGOS, _atomic_write_bytes, save_policy

#: ``policy:`` value of a hyperparameter file selecting :mod:`agents.section_policy`
SECTION_POLICY = "SectionPolicy"
#: ``policy:`` value selecting :mod:`agents.residual_policy` (needs ``policy_kwargs.teacher``)
RESIDUAL_POLICY = "ResidualPolicy"
_ARCHITECTURES = POLICY_NAMES              # ``policy:`` name -> architecture

VEC_ENVS = ("dummy", "subproc")
_EXTRA_KEYS = ("policy", "n_envs", "n_timesteps", "normalize", "policy_kwargs", "learning_rate",
               "critic_warmup_steps", "executed_actions", "lagrangian")
_CKPT = re.compile(r"^ckpt_(\d+)\.zip$")
_EVAL_COLUMNS = ("timesteps", "mean_cost", "se_cost", "n_episodes", "mean_safety_incidents",
                 "incident_fraction", "mean_months", "mean_comfort_exceedances", "lagrange_multiplier",
                 "wall_time_s")


def _check_algo(algo: str) -> str:
    if algo not in ALGOS:
        raise ValueError(f"algo={algo!r} is invalid: must be one of {list(ALGOS)}")
    return algo


def load_hyperparameters(algo: str, env_id: str, path: str | os.PathLike | None = None) -> dict[str, Any]:
    """The hyperparameters for ``env_id`` from ``path`` or the shipped ``<algo>.yml``.

    An id absent from the file takes its ``default`` entry; a file with neither fails."""
    _check_algo(algo)
    if path is None:
        text = resources.files("agents").joinpath("hyperparams", f"{algo}.yml").read_text()
        where = f"agents/hyperparams/{algo}.yml"
    else:
        text = Path(path).read_text()
        where = str(path)
    try:
        table = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ValueError(f"hyperparameter file {where!r} is not valid YAML: {exc}") from None
    if not isinstance(table, dict):
        raise ValueError(f"hyperparameter file {where!r} must map env ids to mappings")
    entry = table.get(env_id, table.get("default"))
    if not isinstance(entry, dict):
        raise ValueError(f"hyperparameter file {where!r} has no entry for {env_id!r} and no 'default' "
                         f"(entries: {sorted(table)})")
    return dict(entry)


def _learning_rate(value: Any) -> Any:
    """A number, or ``"lin_<x>"``: x decaying linearly to 0 over the run (SB3 progress_remaining)."""
    if isinstance(value, str) and value.startswith("lin_"):
        try:
            x = float(value[4:])
        except ValueError:
            raise ValueError(f"learning_rate={value!r} is invalid: must be a number or 'lin_<number>'") from None
        if not (math.isfinite(x) and x > 0):
            raise ValueError(f"learning_rate={value!r} is invalid: the rate must be > 0")
        return partial(_linear, x)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (0 < float(value) < 1):
        raise ValueError(f"learning_rate={value!r} is invalid: must be in (0, 1) or 'lin_<number>'")
    return float(value)


def _linear(initial: float, progress_remaining: float) -> float:
    return progress_remaining * initial


def _policy_kwargs(value: Any) -> dict[str, Any]:
    import torch

    from .policy_io import ACTIVATIONS

    kw = dict(value or {})
    act = kw.get("activation_fn", "tanh")
    if act not in ACTIVATIONS:
        raise ValueError(f"policy_kwargs.activation_fn={act!r} is invalid: must be one of {sorted(ACTIVATIONS)}")
    kw["activation_fn"] = getattr(torch.nn, ACTIVATIONS[act])
    return kw


def _normalize_kwargs(value: Any) -> dict[str, Any] | None:
    if value is None or value is False:
        return None
    if value is True:
        return {}
    if isinstance(value, dict):
        return dict(value)
    raise ValueError(f"normalize={value!r} is invalid: must be true, false or a mapping of VecNormalize kwargs")


def _make_env(env_id: str, **kwargs: Any):
    import gymnasium as gym

    import tunnelgym  # noqa: F401  (registers the ids in a worker process)

    return gym.make(env_id, **kwargs)


def make_training_env(env_id: str, n_envs: int, seed: int, env_kwargs: dict | None = None,
                      vec: str = "dummy", monitor_dir: str | None = None,
                      append_monitor: bool = False, wrapper_class: Any = None) -> VecEnv:
    """``n_envs`` monitored envs in a DummyVecEnv (one process) or SubprocVecEnv, seeded
    ``seed, seed + 1, ...`` at their first reset; ``wrapper_class`` wraps each env over its
    Monitor (the Monitor records the env's own rewards)."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    if vec not in VEC_ENVS:
        raise ValueError(f"vec={vec!r} is invalid: must be one of {list(VEC_ENVS)}")
    cls = DummyVecEnv if vec == "dummy" else SubprocVecEnv
    return make_vec_env(partial(_make_env, env_id), n_envs=n_envs, seed=seed, env_kwargs=env_kwargs or {},
                        vec_env_cls=cls, monitor_dir=monitor_dir, wrapper_class=wrapper_class,
                        monitor_kwargs={"override_existing": not append_monitor})


class _LivePolicy:
    """The model being trained, seen through a frozen copy of its normalisation statistics."""

    def __init__(self, model: Any, vec_normalize: Any, name: str) -> None:
        self.model, self.name = model, name
        self.masked = type(model).__name__ == "MaskablePPO"
        if vec_normalize is not None and vec_normalize.norm_obs:
            rms = vec_normalize.obs_rms
            self._mean, self._std = rms.mean.copy(), np.sqrt(rms.var + vec_normalize.epsilon)
            self._clip = vec_normalize.clip_obs
        else:
            self._mean = None

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = True, action_masks: np.ndarray | None = None) -> tuple[np.ndarray, Any]:
        obs = np.asarray(observation, float)
        if self._mean is not None:
            obs = np.clip((obs - self._mean) / self._std, -self._clip, self._clip)
        obs = obs.astype(np.float32)
        if self.masked:
            return self.model.policy.predict(obs, state, episode_start, deterministic, action_masks=action_masks)
        return self.model.policy.predict(obs, state, episode_start, deterministic)


def _write_csv_atomic(path: Path, rows: list[dict[str, Any]], columns: tuple[str, ...]) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(columns), extrasaction="ignore")
    w.writeheader()
    w.writerows(rows)
    _atomic_write_bytes(path, buf.getvalue().encode())


def read_learning_curve(run_dir: str | os.PathLike) -> list[dict[str, float]]:
    """The rows of ``<run_dir>/eval.csv`` as floats (empty when there is none yet)."""
    p = Path(run_dir) / "eval.csv"
    if not p.is_file():
        return []
    with open(p, newline="") as f:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]


def latest_checkpoint(run_dir: str | os.PathLike) -> tuple[Path, Path | None, int] | None:
    """``(model_zip, vecnormalize_pkl or None, timesteps)`` of the newest checkpoint, or None."""
    d = Path(run_dir) / "checkpoints"
    if not d.is_dir():
        return None
    found = sorted((int(m.group(1)), p) for p in d.iterdir() if (m := _CKPT.match(p.name)))
    if not found:
        return None
    steps, zp = found[-1]
    vn = d / f"ckpt_{steps}_vecnormalize.pkl"
    return zp, (vn if vn.is_file() else None), steps


@dataclass(frozen=True)
class TrainResult:
    """Where a run's files are and what it reached."""

    run_dir: Path
    policy_path: Path
    best_path: Path | None
    timesteps: int
    wall_time_s: float
    env_steps_per_s: float
    learning_curve: list[dict[str, float]]


def _callbacks(model_ref: dict[str, Any], cfg: dict[str, Any], run_dir: Path, progress: bool):
    """Progress bar, atomic checkpoints and the fixed-seed evaluation, as one SB3 callback."""
    from stable_baselines3.common.callbacks import BaseCallback

    from .evaluation import evaluate_policy_episodes

    class TrainingCallback(BaseCallback):
        def __init__(self) -> None:
            super().__init__(verbose=0)
            self.bar = None
            self.curve = read_learning_curve(run_dir)
            self.best = min((r["mean_cost"] for r in self.curve), default=math.inf)
            self.last_ckpt = self.last_eval = 0

        def _on_training_start(self) -> None:
            from tqdm.auto import tqdm

            self.last_ckpt = self.last_eval = self.num_timesteps
            if cfg.get("pretrain") and self.num_timesteps == 0 and cfg["eval_freq"]:
                self.evaluate()  # the cloned policy, before PPO changes it
            self.bar = tqdm(total=cfg["timesteps"], initial=min(self.num_timesteps, cfg["timesteps"]),
                            unit="step", desc=f"{cfg['algo']} {cfg['env_id'].split('/')[-1]} seed {cfg['seed']}",
                            disable=not progress, file=sys.stderr, dynamic_ncols=True)

        def _on_step(self) -> bool:
            n = self.training_env.num_envs
            if self.bar is not None:
                self.bar.update(min(n, max(0, cfg["timesteps"] - self.bar.n)))
            if self.num_timesteps - self.last_ckpt >= cfg["checkpoint_freq"]:
                self.checkpoint()
            if cfg["eval_freq"] and self.num_timesteps - self.last_eval >= cfg["eval_freq"]:
                self.evaluate()
            return True

        def checkpoint(self) -> Path:
            self.last_ckpt = self.num_timesteps
            return save_checkpoint(self.model, run_dir, cfg["keep_checkpoints"])

        def evaluate(self) -> dict[str, Any]:
            self.last_eval = self.num_timesteps
            venv = self.model.get_vec_normalize_env()
            t0 = time.perf_counter()
            stats = evaluate_policy_episodes(_LivePolicy(self.model, venv, cfg["algo"]), cfg["env_id"],
                                             cfg["eval_episodes"], cfg["eval_seed"],
                                             env_kwargs=cfg["env_kwargs"])
            cost = np.asarray(stats.cost, float)
            s = {"mean_cost": float(cost.mean()), "n_episodes": cost.size,
                 "se_cost": float(cost.std(ddof=1) / math.sqrt(cost.size)) if cost.size > 1 else math.nan,
                 "mean_safety_incidents": float(np.mean(stats.safety_incidents)),
                 "incident_fraction": float(np.mean(np.asarray(stats.safety_incidents) > 0)),
                 "mean_months": float(np.mean(stats.steps)),
                 "mean_comfort_exceedances": float(np.mean(stats.comfort_exceedances))}
            row = {"timesteps": float(self.num_timesteps), "mean_cost": s["mean_cost"],
                   "se_cost": s["se_cost"], "n_episodes": float(s["n_episodes"]),
                   "mean_safety_incidents": s["mean_safety_incidents"],
                   "incident_fraction": s["incident_fraction"], "mean_months": s["mean_months"],
                   "mean_comfort_exceedances": s["mean_comfort_exceedances"],
                   "lagrange_multiplier": (model_ref["lagrangian"].multiplier if "lagrangian" in model_ref
                                           else math.nan),
                   "wall_time_s": time.perf_counter() - t0}
            for old in self.curve:          # rows of a resumed run's eval.csv without a column: nan
                for c in _EVAL_COLUMNS:
                    old.setdefault(c, math.nan)
            self.curve.append(row)
            _write_csv_atomic(run_dir / "eval.csv", self.curve, _EVAL_COLUMNS)
            self.logger.record("eval/mean_cost", s["mean_cost"])
            self.logger.record("eval/safety_incidents", s["mean_safety_incidents"])
            self.logger.record("eval/incident_fraction", s["incident_fraction"])
            if s["mean_cost"] < self.best:
                self.best = s["mean_cost"]
                save_policy(self.model, run_dir / "best", cfg["env_id"], cfg["env_kwargs"], venv,
                            hyperparameters=cfg["hyperparameters"],
                            training={"timesteps": int(self.num_timesteps), "seed": cfg["seed"],
                                      "eval_mean_cost": s["mean_cost"], "eval_seed": cfg["eval_seed"],
                                      "eval_episodes": cfg["eval_episodes"],
                                      **({"init_from": cfg["init_from_lineage"]}
                                         if "init_from_lineage" in cfg else {})})
            if self.bar is not None:
                self.bar.set_postfix(eval_cost=f"{s['mean_cost']:.4g}")
            return row

        def _on_rollout_start(self) -> None:
            # the distributions' argument checks are off during training (:func:`_fast_distributions`):
            # a diverged update is caught here, by name, before its weights act
            check_finite_weights(self.model.policy, self.num_timesteps)
            # the update after this rollout moves only the critic while in the warm-up
            freeze_actor(self.model.policy, self.num_timesteps < cfg["critic_warmup_steps"])

        def _on_training_end(self) -> None:
            if self.bar is not None:
                self.bar.close()

    cb = TrainingCallback()
    model_ref["callback"] = cb
    return cb


def lineage_of(path: str | os.PathLike) -> dict[str, Any]:
    """What a policy trained ``--init-from`` the saved policy ``path`` records of its start
    (``training.init_from`` in its JSON): that policy's name, weights' SHA-256, env id and its
    own ``training`` block (so a chain of runs can be followed back)."""
    from .policy_io import load_policy

    meta = load_policy(path).meta
    return {"name": meta.get("name", Path(path).stem), "weights_sha256": meta.get("weights_sha256"),
            "env_id": meta.get("env_id"), "training": meta.get("training", {})}


def init_weights_from(model: Any, path: str | os.PathLike) -> dict[str, Any]:
    """Load the weights of the saved policy ``path`` into ``model.policy`` (and its observation
    statistics into the model's VecNormalize, when both normalise observations).

    The algorithm and architecture must be the model's and every tensor must have the model's
    shape; a per-section policy (:mod:`agents.section_policy`) has the same tensors for any number
    of sections, so a policy trained on the Small env can start one for the standard env.
    Returns what was loaded (path, its env id, tensor count) for ``run.json``."""
    from .policy_io import _architecture_of, load_policy

    saved = load_policy(path)
    meta, where = saved.meta, f"init_from={str(path)!r}"
    algo = "maskable-ppo" if type(model).__name__ == "MaskablePPO" else "ppo"
    arch = _architecture_of(model.policy)
    if meta["algo"] != algo or meta.get("architecture", "mlp") != arch:
        raise ValueError(f"{where}: the saved policy is {meta['algo']} / {meta.get('architecture', 'mlp')}, "
                         f"the run trains {algo} / {arch}")
    want = {k: tuple(v.shape) for k, v in model.policy.state_dict().items()}
    got = {k: tuple(v.shape) for k, v in saved.policy.state_dict().items()}
    bad = sorted(k for k in set(want) | set(got) if want.get(k) != got.get(k))
    if bad:
        k = bad[0]
        raise ValueError(f"{where}: tensor {k!r} is {got.get(k)} in the saved policy and {want.get(k)} in "
                         f"the run's ({len(bad)} differ): train with the saved policy's net_arch (only a "
                         f"SectionPolicy carries over to an env with another number of sections)")
    vn = model.get_vec_normalize_env()
    norm = meta.get("normalization")
    if (vn is not None and vn.norm_obs) != (norm is not None):
        raise ValueError(f"{where}: the saved policy was trained {'with' if norm else 'without'} observation "
                         f"normalisation, the run {'uses' if vn is not None and vn.norm_obs else 'does not use'} it")
    mean = None if norm is None else np.asarray(norm["mean"], float)
    if mean is not None and mean.shape != vn.obs_rms.mean.shape:
        raise ValueError(f"{where}: its observation statistics have shape {mean.shape}, the env's "
                         f"{vn.obs_rms.mean.shape}")
    # checked everything: only now change the model
    model.policy.load_state_dict(saved.policy.state_dict(), strict=True)
    if mean is not None:
        vn.obs_rms.mean, vn.obs_rms.var = mean.copy(), np.asarray(norm["var"], float).copy()
        vn.obs_rms.count = float(norm["count"])
    return {"path": str(path), "env_id": meta["env_id"], "tensors": len(got)}


def actor_parameters(policy: Any) -> list[Any]:
    """The parameters that shape the action distribution: the actor trunk
    (``mlp_extractor.policy_net``), the action net and, for a residual policy, its prior scale."""
    params = list(policy.mlp_extractor.policy_net.parameters()) + list(policy.action_net.parameters())
    prior = getattr(policy, "prior_logit", None)
    return params + ([prior] if prior is not None else [])


def freeze_actor(policy: Any, frozen: bool) -> None:
    """Stop (``frozen``) or resume gradient updates of :func:`actor_parameters`: a frozen
    parameter gets no gradient, so Adam leaves it (and its moments) as they are."""
    for p in actor_parameters(policy):
        p.requires_grad_(not frozen)


class TrainingDivergedError(ArithmeticError):
    """The policy's weights stopped being finite (an update blew up)."""


def check_finite_weights(policy: Any, timesteps: int) -> None:
    """Raise :class:`TrainingDivergedError` naming the first non-finite tensor of ``policy``."""
    import torch

    for name, value in policy.state_dict().items():
        if value.is_floating_point() and not bool(torch.isfinite(value).all()):
            raise TrainingDivergedError(f"training diverged: the policy's {name!r} holds NaN or inf after "
                                        f"{timesteps} env steps (lower the learning rate or clip_range; the "
                                        f"last checkpoint is kept)")


@contextlib.contextmanager
def _fast_distributions():
    """torch's distribution argument checks off for the run (restored after): SB3 builds one
    Categorical per action component at every forward pass, and the checks cost ~15-20 % of a
    MaskablePPO step on the standard env (benchmarks/bench_agents.py); the weights are checked
    for finiteness once per rollout instead (:func:`check_finite_weights`)."""
    from torch.distributions import Distribution

    old = Distribution._validate_args
    Distribution.set_default_validate_args(False)
    try:
        yield
    finally:
        Distribution.set_default_validate_args(old)


def save_checkpoint(model: Any, run_dir: str | os.PathLike, keep: int = 3) -> Path:
    """Write ``ckpt_<T>.zip`` (+ ``_vecnormalize.pkl``) atomically; prune to the newest ``keep``."""
    d = Path(run_dir) / "checkpoints"
    d.mkdir(parents=True, exist_ok=True)
    steps = int(model.num_timesteps)
    target = d / f"ckpt_{steps}.zip"
    tmp = d / f".ckpt_{steps}.tmp.zip"
    venv = model.get_vec_normalize_env()
    if venv is not None:  # statistics first: a model zip never exists without its statistics
        vtmp = d / f".ckpt_{steps}_vecnormalize.tmp.pkl"
        venv.save(str(vtmp))
        os.replace(vtmp, d / f"ckpt_{steps}_vecnormalize.pkl")
    model.save(str(tmp))
    os.replace(tmp, target)
    found = sorted((int(m.group(1)), p) for p in d.iterdir() if (m := _CKPT.match(p.name)))
    for s, p in found[:-keep] if keep > 0 else []:
        p.unlink(missing_ok=True)
        (d / f"ckpt_{s}_vecnormalize.pkl").unlink(missing_ok=True)
    return target


_CONFIG_MUST_MATCH = ("algo", "env_id", "env_kwargs", "seed", "n_envs", "hyperparameters", "eval_seed",
                      "eval_episodes", "pretrain")


def train(algo: str, env_id: str, timesteps: int | None, seed: int, out_dir: str | os.PathLike,
          n_envs: int | None = None, resume: bool = False, hyperparams: str | os.PathLike | dict | None = None,
          env_kwargs: dict | None = None, eval_freq: int = 20_000, eval_episodes: int = 10,
          eval_seed: int = 100_000, checkpoint_freq: int = 20_000, keep_checkpoints: int = 3,
          vec: str = "dummy", progress: bool = True, tensorboard: bool = True,
          torch_threads: int | None = None, pretrain: str | None = None, pretrain_episodes: int = 200,
          pretrain_epochs: int = 20, pretrain_seed: int = 200_000, pretrain_dagger: int = 0,
          init_from: str | os.PathLike | None = None, cost_limit: float | None = None) -> TrainResult:
    """Train ``algo`` on ``env_id`` for ``timesteps`` env steps in total (None: the file's
    ``n_timesteps``); see the module docstring for the files written to ``out_dir``.

    ``resume=True`` continues from the newest checkpoint (the configuration must match
    ``run.json``); without it, a directory that already holds checkpoints is refused.
    ``eval_freq=0`` turns the periodic evaluation off (the final one still runs).
    The policy's MultiDiscrete distribution is computed padded (:mod:`agents.distributions`: the
    same values as SB3's, one tensor instead of one Categorical per action component).
    On KeyboardInterrupt a checkpoint is written before the exception propagates.
    ``pretrain``: a policy (``--policy`` form: heuristic name or file) whose ``pretrain_episodes``
    episodes from reset seed ``pretrain_seed`` the network is cloned from before PPO starts
    (:mod:`agents.pretrain`), followed by ``pretrain_dagger`` DAgger rounds of as many episodes
    each (the clone plays, the policy labels); the cloned policy is evaluated at step 0.
    ``init_from``: a saved policy (:mod:`agents.policy_io` JSON) whose weights the new policy starts
    from (:func:`init_weights_from`: same algorithm and architecture; a per-section policy may come
    from an env with another number of sections, a curriculum); not with ``pretrain``.
    The rollouts store the action the env carried out (``info["action_executed"]``) with its
    log-probability in place of a sampled one the env overrode (:mod:`agents.executed_actions`);
    ``executed_actions: false`` in the hyperparameters keeps the sampled ones.
    ``cost_limit`` (or a ``lagrangian: {cost_limit, multiplier_lr, initial_multiplier}`` block in
    the hyperparameters) trains PPO-Lagrangian (:mod:`agents.lagrangian`): a budget of incidents
    per episode, the multiplier learnt after every rollout, logged in ``eval.csv`` and
    ``lagrangian.json``.
    """
    import gymnasium as gym
    import torch
    from stable_baselines3.common.vec_env import VecNormalize

    import tunnelgym  # noqa: F401

    from .distributions import use_padded_distribution

    _check_algo(algo)
    if env_id not in gym.registry:
        ids = sorted(i for i in gym.registry if i.startswith("tunnelgym/"))
        raise ValueError(f"env_id={env_id!r} is not a registered id: must be one of {ids}")
    hp = dict(hyperparams) if isinstance(hyperparams, dict) else load_hyperparameters(algo, env_id, hyperparams)
    n_envs = _check_int("n_envs", n_envs if n_envs is not None else hp.get("n_envs", 8), 1)
    timesteps = _check_int("timesteps", timesteps if timesteps is not None else hp.get("n_timesteps", 100_000), 1)
    seed = _check_int("seed", seed, 0)
    eval_freq = _check_int("eval_freq", eval_freq, 0)
    eval_episodes = _check_int("eval_episodes", eval_episodes, 1)
    eval_seed = _check_int("eval_seed", eval_seed, 0)
    checkpoint_freq = _check_int("checkpoint_freq", checkpoint_freq, 1)
    keep_checkpoints = _check_int("keep_checkpoints", keep_checkpoints, 1)
    if vec not in VEC_ENVS:
        raise ValueError(f"vec={vec!r} is invalid: must be one of {list(VEC_ENVS)}")
    if torch_threads is not None:
        torch.set_num_threads(_check_int("torch_threads", torch_threads, 1))
    unknown = [k for k in hp if k in ("env", "env_wrapper", "frame_stack", "callback")]
    if unknown:
        raise ValueError(f"hyperparameters {unknown} are not supported by tunnelgym train")
    policy_name = hp.get("policy", "MlpPolicy")
    if policy_name not in ("MlpPolicy", SECTION_POLICY, RESIDUAL_POLICY):
        raise ValueError(f"policy={policy_name!r} is invalid: must be 'MlpPolicy' (one MLP over the flat "
                         f"observation), {SECTION_POLICY!r} (one network shared by the sections) or "
                         f"{RESIDUAL_POLICY!r} (an MLP correcting a teacher heuristic)")
    algo_kwargs = {k: v for k, v in hp.items() if k not in _EXTRA_KEYS}
    algo_kwargs["learning_rate"] = _learning_rate(hp.get("learning_rate", 3e-4))
    policy_kwargs = _policy_kwargs(hp.get("policy_kwargs"))
    norm_kw = _normalize_kwargs(hp.get("normalize", True))
    if policy_name == RESIDUAL_POLICY:
        from .policy_spec import teacher_spec
        from .residual_policy import check_raw_observations

        check_raw_observations(norm_kw)
        policy_kwargs["teacher"] = teacher_spec(policy_kwargs.get("teacher"))  # a bad name fails here
    elif "teacher" in policy_kwargs or "prior_logit" in policy_kwargs:
        raise ValueError(f"policy_kwargs.teacher / prior_logit are for policy: {RESIDUAL_POLICY}, not {policy_name}")

    warmup = hp.get("critic_warmup_steps", 0)
    if isinstance(warmup, bool) or not isinstance(warmup, int) or warmup < 0:
        raise ValueError(f"critic_warmup_steps={warmup!r} is invalid: must be an integer >= 0 (env steps)")
    if cost_limit is not None:
        hp["lagrangian"] = {**(hp.get("lagrangian") or {}), "cost_limit": cost_limit}
    from .lagrangian import LagrangianCallback, LagrangianReward, lagrangian_config

    lag = lagrangian_config(hp.get("lagrangian"))
    executed = hp.get("executed_actions", True)
    if not isinstance(executed, bool):
        raise ValueError(f"executed_actions={executed!r} is invalid: must be true (learn from the action the env "
                         "carried out, info['action_executed']) or false (from the sampled one)")
    run_dir = Path(out_dir)
    cfg = {"algo": algo, "env_id": env_id, "env_kwargs": dict(env_kwargs or {}), "seed": seed, "n_envs": n_envs,
           "timesteps": timesteps, "hyperparameters": hp, "eval_freq": eval_freq, "eval_episodes": eval_episodes,
           "eval_seed": eval_seed, "checkpoint_freq": checkpoint_freq, "keep_checkpoints": keep_checkpoints,
           "vec": vec, "critic_warmup_steps": warmup, "executed_actions": executed, "lagrangian": lag}
    if init_from is not None:
        if pretrain is not None:
            raise ValueError("init_from and pretrain are exclusive: start from a saved policy or clone one")
        if not Path(init_from).with_suffix(".json").is_file():
            raise ValueError(f"init_from={str(init_from)!r} is not a saved policy file (policy.json)")
        cfg["init_from"] = str(init_from)
    if pretrain is not None:
        cfg["pretrain"] = {"policy": str(pretrain),
                           "episodes": _check_int("pretrain_episodes", pretrain_episodes, 1),
                           "epochs": _check_int("pretrain_epochs", pretrain_epochs, 1),
                           "seed": _check_int("pretrain_seed", pretrain_seed, 0),
                           "dagger_rounds": _check_int("pretrain_dagger", pretrain_dagger, 0)}
        from .policy_spec import policy_spec

        pretrain_spec = policy_spec(pretrain)  # a bad name fails before anything is written
    ckpt = latest_checkpoint(run_dir)
    if resume:
        if ckpt is None:
            raise ValueError(f"--resume: {str(run_dir)!r} holds no checkpoint to resume from")
        old = json.loads((run_dir / "run.json").read_text()) if (run_dir / "run.json").is_file() else {}
        diff = [k for k in _CONFIG_MUST_MATCH if k in old and json.dumps(old[k], sort_keys=True) != json.dumps(
            cfg[k], sort_keys=True, default=str)]
        if diff:
            raise ValueError(f"--resume: {diff} differ from the run in {str(run_dir)!r} "
                             f"({', '.join(f'{k}={old[k]!r}' for k in diff)})")
        for k in ("init_from_result", "init_from_lineage"):   # the start of a resumed run
            if k in old:
                cfg[k] = old[k]
    elif ckpt is not None:
        raise ValueError(f"out_dir={str(run_dir)!r} already holds checkpoints: pass --resume to continue "
                         f"the run or choose another directory")
    run_dir.mkdir(parents=True, exist_ok=True)
    _atomic_write_bytes(run_dir / "run.json", (json.dumps(cfg, indent=1, default=str) + "\n").encode())

    if algo == "maskable-ppo":
        from sb3_contrib import MaskablePPO as Algo
    else:
        from stable_baselines3 import PPO as Algo
    (run_dir / "monitor").mkdir(exist_ok=True)
    venv = make_training_env(env_id, n_envs, seed, cfg["env_kwargs"], vec, str(run_dir / "monitor"),
                             append_monitor=resume, wrapper_class=LagrangianReward if lag else None)
    tb = str(run_dir / "tb") if tensorboard else None
    if tb is not None:
        try:
            import tensorboard as _tb  # noqa: F401
        except ImportError:
            tb = None
            print("tunnelgym: warning: tensorboard is not installed: no tensorboard logs", file=sys.stderr)
    try:
        if resume:
            zp, vn, _ = ckpt
            if norm_kw is not None:
                if vn is None:
                    raise ValueError(f"--resume: the checkpoint {str(zp)!r} has no VecNormalize statistics")
                venv = VecNormalize.load(str(vn), venv)
                venv.training = True
            model = Algo.load(str(zp), env=venv, tensorboard_log=tb,
                              custom_objects={"learning_rate": algo_kwargs["learning_rate"]})
            use_padded_distribution(model.policy)
        else:
            if norm_kw is not None:
                venv = VecNormalize(venv, **norm_kw)
            if policy_name == "MlpPolicy":
                policy: Any = "MlpPolicy"
            else:
                from .architectures import policy_class

                policy = policy_class(algo, _ARCHITECTURES[policy_name])
            model = Algo(policy, venv, seed=seed, tensorboard_log=tb, policy_kwargs=policy_kwargs,
                         verbose=0, **algo_kwargs)
            use_padded_distribution(model.policy)
            if init_from is not None:
                cfg["init_from_result"] = init_weights_from(model, init_from)
                cfg["init_from_lineage"] = lineage_of(init_from)
                _atomic_write_bytes(run_dir / "run.json", (json.dumps(cfg, indent=1, default=str) + "\n").encode())
            if pretrain is not None:
                from .pretrain import dagger

                demo_env = _make_env(env_id, **cfg["env_kwargs"])
                try:
                    def make_actor():
                        return _LivePolicy(model, model.get_vec_normalize_env(), "clone")

                    cfg["pretrain_result"] = dagger(model, pretrain_spec.build(demo_env), demo_env,
                                                    pretrain_episodes, pretrain_seed, pretrain_dagger,
                                                    epochs=pretrain_epochs, make_actor=make_actor)
                finally:
                    demo_env.close()
                _atomic_write_bytes(run_dir / "run.json", (json.dumps(cfg, indent=1, default=str) + "\n").encode())
        ref: dict[str, Any] = {}
        cb = _callbacks(ref, cfg, run_dir, progress)
        extra: list[Any] = []
        if executed:
            from .executed_actions import ExecutedActionCallback

            extra.append(ExecutedActionCallback())
        if lag:
            ref["lagrangian"] = LagrangianCallback(run_dir=run_dir, **lag)
            extra.append(ref["lagrangian"])
        learn_cb: Any = cb
        if extra:
            from stable_baselines3.common.callbacks import CallbackList

            learn_cb = CallbackList([*extra, cb])
        remaining = timesteps - int(model.num_timesteps)
        t0 = time.perf_counter()
        start_steps = int(model.num_timesteps)
        try:
            if remaining > 0:
                with _fast_distributions():
                    model.learn(total_timesteps=remaining, callback=learn_cb, reset_num_timesteps=not resume,
                                tb_log_name="run")
        except TrainingDivergedError:
            raise  # the newest checkpoint holds the last finite weights: do not overwrite it
        except BaseException:
            save_checkpoint(model, run_dir, keep_checkpoints)
            raise
        wall = time.perf_counter() - t0
        save_checkpoint(model, run_dir, keep_checkpoints)
        training = {"timesteps": int(model.num_timesteps), "seed": seed, "n_envs": n_envs}
        if lag:
            training["lagrangian"] = {**lag, "multiplier": ref["lagrangian"].multiplier}
        if "init_from_lineage" in cfg:
            training["init_from"] = cfg["init_from_lineage"]
        if not cb.curve or cb.curve[-1]["timesteps"] != model.num_timesteps:
            cb.evaluate()
        vnorm = model.get_vec_normalize_env()
        policy_path = save_policy(model, run_dir / "policy", env_id, cfg["env_kwargs"], vnorm,
                                  hyperparameters=hp, training=training)
    finally:
        venv.close()
    steps = int(model.num_timesteps) - start_steps
    best = run_dir / "best.json"
    return TrainResult(run_dir=run_dir, policy_path=policy_path, best_path=best if best.is_file() else None,
                       timesteps=int(model.num_timesteps), wall_time_s=wall,
                       env_steps_per_s=steps / wall if wall > 0 else math.nan,
                       learning_curve=read_learning_curve(run_dir))


__all__ = ["train", "TrainResult", "TrainingDivergedError", "check_finite_weights", "init_weights_from",
           "freeze_actor", "actor_parameters",
           "load_hyperparameters", "make_training_env", "latest_checkpoint", "save_checkpoint", "read_learning_curve",
           "VEC_ENVS"]
