"""Saved learnt policies: weights in safetensors, everything else in JSON; nothing unpickled.

A saved policy is two files side by side::

    policy.safetensors   the actor-critic state dict (torch tensors, safetensors format)
    policy.json          format and version, algorithm, env id and kwargs, observation shape,
                         action nvec, network architecture (``architecture``: ``mlp``, SB3's
                         own, ``sections``, :mod:`agents.section_policy`, or ``residual``,
                         :mod:`agents.residual_policy`, with its ``teacher`` heuristic and
                         parameters; net_arch, activation), the training
                         hyperparameters, the VecNormalize observation statistics (mean, var,
                         count, clip, epsilon) and the SHA-256 of the weights file

::

    save_policy(model, "out/policy", env_id=..., vec_normalize=venv)   # writes both, atomically
    policy = load_policy("out/policy.json", env=env)                    # checks, then rebuilds
    action, _ = policy.predict(obs, action_masks=env.unwrapped.action_masks())

Loading never imports a class named in the file: the algorithm and architecture pick one of six
known policy classes (SB3's ``ActorCriticPolicy`` for ``ppo``, sb3-contrib's
``MaskableActorCriticPolicy`` for ``maskable-ppo``, or their per-section or residual versions in
:mod:`agents.section_policy` and :mod:`agents.residual_policy`; a file without ``architecture``
is ``mlp``) and the activation one
of :data:`ACTIVATIONS`. A weights file whose hash
differs from the JSON's, a missing or extra tensor, a tensor of another shape, or a JSON that
lacks a field or names another format fails with :class:`PolicyFileError` naming what is wrong.
The observation is normalised as VecNormalize does,
``clip((obs - mean) / sqrt(var + epsilon), -clip_obs, clip_obs)`` cast to float32.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tunnelgym import retired_id_message

from .architectures import architecture_of, policy_class
from .heuristics import heuristic_data

FORMAT = "tunnelgym-policy"
FORMAT_VERSION = 1
ALGOS = ("ppo", "maskable-ppo")
#: activation name in the JSON -> torch.nn class name
ACTIVATIONS = {"tanh": "Tanh", "relu": "ReLU", "elu": "ELU", "leaky_relu": "LeakyReLU",
               "gelu": "GELU", "silu": "SiLU"}
MAX_JSON_BYTES = 5_000_000
_REQUIRED = ("format", "format_version", "algo", "env_id", "env_kwargs", "observation_shape",
             "action_nvec", "net_arch", "activation", "weights_file", "weights_sha256", "tensors",
             "normalization")


class PolicyFileError(ValueError):
    """A saved policy that cannot be loaded: missing, tampered, mismatched or malformed."""


def _activation_name(cls: type) -> str:
    for name, torch_name in ACTIVATIONS.items():
        if cls.__name__ == torch_name:
            return name
    raise ValueError(f"activation_fn={cls.__name__} is not supported: must be one of "
                     f"{sorted(ACTIVATIONS.values())}")


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _atomic_write_bytes(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.fchmod(fd, 0o666 & ~umask)  # an ordinary file's permissions, not mkstemp's 0600
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def policy_paths(path: str | os.PathLike) -> tuple[Path, Path]:
    """``(json_path, weights_path)`` for ``path`` given with or without ``.json``/``.safetensors``."""
    p = Path(path)
    if p.suffix in (".json", ".safetensors"):
        p = p.with_suffix("")
    return p.with_name(p.name + ".json"), p.with_name(p.name + ".safetensors")


def _algo_of(model: Any) -> str:
    name = type(model).__name__
    if name == "MaskablePPO":
        return "maskable-ppo"
    if name == "PPO":
        return "ppo"
    raise ValueError(f"model={name} is not supported: must be a PPO or a MaskablePPO")


def _architecture_of(pol: Any) -> str:
    return architecture_of(pol)


def _normalization(vec_normalize: Any) -> dict[str, Any] | None:
    if vec_normalize is None or not getattr(vec_normalize, "norm_obs", False):
        return None
    rms = vec_normalize.obs_rms
    return {"mean": np.asarray(rms.mean, float).tolist(), "var": np.asarray(rms.var, float).tolist(),
            "count": float(rms.count), "clip_obs": float(vec_normalize.clip_obs),
            "epsilon": float(vec_normalize.epsilon)}


def save_policy(model: Any, path: str | os.PathLike, env_id: str, env_kwargs: dict | None = None,
                vec_normalize: Any = None, hyperparameters: dict | None = None,
                training: dict | None = None) -> Path:
    """Write ``model``'s policy to ``<path>.safetensors`` and ``<path>.json``; returns the JSON path.

    ``model``: a stable-baselines3 PPO or sb3-contrib MaskablePPO with an MLP policy;
    ``vec_normalize``: the VecNormalize it was trained under (its observation statistics are
    saved; None when observations were not normalised); ``hyperparameters`` and ``training``
    (e.g. timesteps, seed) are stored as given (JSON-serialisable values).
    """
    from safetensors.torch import save as st_save

    algo = _algo_of(model)
    if not isinstance(env_id, str) or not env_id:
        raise ValueError(f"env_id={env_id!r} is invalid: must be a registered env id")
    pol = model.policy
    json_path, weights_path = policy_paths(path)
    state = {k: v.detach().cpu().contiguous() for k, v in pol.state_dict().items()}
    blob = st_save(state, metadata={"format": FORMAT, "env_id": env_id, "algo": algo})
    _atomic_write_bytes(weights_path, blob)
    meta = {
        "format": FORMAT, "format_version": FORMAT_VERSION, "algo": algo, "env_id": env_id,
        "env_kwargs": dict(env_kwargs or {}),
        "observation_shape": list(pol.observation_space.shape),
        "action_nvec": np.asarray(pol.action_space.nvec).astype(int).tolist(),
        "net_arch": pol.net_arch if isinstance(pol.net_arch, (list, dict)) else list(pol.net_arch),
        "activation": _activation_name(pol.activation_fn),
        "share_features_extractor": bool(pol.share_features_extractor),
        "architecture": _architecture_of(pol),
        **({"teacher": pol.teacher_spec} if _architecture_of(pol) == "residual" else {}),
        "weights_file": weights_path.name, "weights_sha256": hashlib.sha256(blob).hexdigest(),
        "tensors": {k: list(v.shape) for k, v in state.items()},
        "normalization": _normalization(vec_normalize),
        "hyperparameters": hyperparameters or {}, "training": training or {},
    }
    _atomic_write_bytes(json_path, (json.dumps(meta, indent=1) + "\n").encode())
    return json_path


def copy_policy(src: str | os.PathLike, dst: str | os.PathLike, name: str | None = None) -> Path:
    """Copy a saved policy to ``<dst>.json`` + ``<dst>.safetensors`` (e.g. to ship a run's
    ``policy.json`` under a name), after checking it loads; returns the new JSON path."""
    src_json, _ = policy_paths(src)
    load_policy(src_json)  # refuse to copy a tampered or broken policy
    meta = _read_meta(src_json)
    blob = src_json.with_name(meta["weights_file"]).read_bytes()
    json_path, weights_path = policy_paths(dst)
    _atomic_write_bytes(weights_path, blob)
    meta["weights_file"] = weights_path.name
    if name is not None:
        meta["name"] = str(name)
    _atomic_write_bytes(json_path, (json.dumps(meta, indent=1) + "\n").encode())
    return json_path


def _read_meta(json_path: Path) -> dict[str, Any]:
    if not json_path.is_file():
        raise PolicyFileError(f"policy file {str(json_path)!r} does not exist")
    if json_path.stat().st_size > MAX_JSON_BYTES:
        raise PolicyFileError(f"policy file {str(json_path)!r} is larger than {MAX_JSON_BYTES} bytes")
    try:
        meta = json.loads(json_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise PolicyFileError(f"policy file {str(json_path)!r} is not valid JSON: {exc}") from None
    if not isinstance(meta, dict):
        raise PolicyFileError(f"policy file {str(json_path)!r} must hold a JSON object")
    missing = [k for k in _REQUIRED if k not in meta]
    if missing:
        raise PolicyFileError(f"policy file {str(json_path)!r} lacks the fields {missing}")
    if meta["format"] != FORMAT or meta["format_version"] != FORMAT_VERSION:
        raise PolicyFileError(f"policy file {str(json_path)!r} has format {meta['format']!r} version "
                              f"{meta['format_version']!r}: must be {FORMAT!r} version {FORMAT_VERSION}")
    if meta["algo"] not in ALGOS:
        raise PolicyFileError(f"policy file {str(json_path)!r}: algo={meta['algo']!r} must be one of {list(ALGOS)}")
    if meta["activation"] not in ACTIVATIONS:
        raise PolicyFileError(f"policy file {str(json_path)!r}: activation={meta['activation']!r} must be "
                              f"one of {sorted(ACTIVATIONS)}")
    retired = retired_id_message(meta["env_id"])
    if retired is not None:
        raise PolicyFileError(f"policy file {str(json_path)!r} is refused: {retired}")
    wf = meta["weights_file"]
    if not isinstance(wf, str) or Path(wf).name != wf:
        raise PolicyFileError(f"policy file {str(json_path)!r}: weights_file={wf!r} must be a file name "
                              f"beside the JSON")
    return meta


def _check_normalization(norm: Any, shape: tuple[int, ...], where: str) -> dict[str, Any] | None:
    if norm is None:
        return None
    try:
        mean = np.asarray(norm["mean"], float)
        var = np.asarray(norm["var"], float)
        clip_obs, eps = float(norm["clip_obs"]), float(norm["epsilon"])
    except (KeyError, TypeError, ValueError) as exc:
        raise PolicyFileError(f"{where}: normalization is malformed ({exc!r})") from None
    if mean.shape != shape or var.shape != shape:
        raise PolicyFileError(f"{where}: normalization mean/var shapes {mean.shape}/{var.shape} differ "
                              f"from the observation shape {shape}")
    if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(var)) and np.all(var >= 0)
            and math.isfinite(clip_obs) and clip_obs > 0 and math.isfinite(eps) and eps > 0):
        raise PolicyFileError(f"{where}: normalization must have finite mean, var >= 0, clip_obs > 0, "
                              f"epsilon > 0")
    return {"mean": mean, "std": np.sqrt(var + eps), "clip_obs": clip_obs}


@dataclass
class SavedPolicy:
    """A learnt policy rebuilt from its files, with SB3's ``predict`` interface.

    ``action_masks`` is applied by a ``maskable-ppo`` policy and ignored by a ``ppo`` one (the
    env overrides masked choices either way).
    """

    policy: Any
    meta: dict[str, Any]
    path: Path
    _norm: dict[str, Any] | None

    @property
    def name(self) -> str:
        return str(self.meta.get("name") or self.path.stem)

    @property
    def env_id(self) -> str:
        return str(self.meta["env_id"])

    @property
    def env_kwargs(self) -> dict[str, Any]:
        return dict(self.meta["env_kwargs"])

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        """The observation as the network saw it in training (VecNormalize's transform)."""
        obs = np.asarray(obs, float)
        if self._norm is None:
            return obs.astype(np.float32)
        n = self._norm
        return np.clip((obs - n["mean"]) / n["std"], -n["clip_obs"], n["clip_obs"]).astype(np.float32)

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = True, action_masks: np.ndarray | None = None) -> tuple[np.ndarray, Any]:
        obs = self.normalize(observation)
        if self.meta["algo"] == "maskable-ppo":
            return self.policy.predict(obs, state, episode_start, deterministic, action_masks=action_masks)
        return self.policy.predict(obs, state, episode_start, deterministic)


def load_policy(path: str | os.PathLike, env: Any = None) -> SavedPolicy:
    """Rebuild a policy saved by :func:`save_policy` (``path`` with or without extension).

    With ``env`` (a tunnelgym env, wrapped or not), its observation shape and action nvec must
    match the file's. Raises :class:`PolicyFileError` for a missing, tampered or mismatched file.
    """
    import torch
    from gymnasium import spaces
    from safetensors import SafetensorError
    from safetensors.torch import load as st_load

    json_path, _ = policy_paths(path)
    meta = _read_meta(json_path)
    where = f"policy file {str(json_path)!r}"
    weights_path = json_path.with_name(meta["weights_file"])
    if not weights_path.is_file():
        raise PolicyFileError(f"{where}: weights file {str(weights_path)!r} does not exist")
    blob = weights_path.read_bytes()
    digest = hashlib.sha256(blob).hexdigest()
    if digest != meta["weights_sha256"]:
        raise PolicyFileError(f"{where}: weights file {str(weights_path)!r} has SHA-256 {digest}, the JSON "
                              f"records {meta['weights_sha256']}: the files were changed or do not belong together")
    try:
        state = st_load(blob)
    except (SafetensorError, ValueError) as exc:
        raise PolicyFileError(f"{where}: weights file is not a valid safetensors file ({exc})") from None
    try:
        shape = tuple(int(s) for s in meta["observation_shape"])
        nvec = np.asarray(meta["action_nvec"], np.int64)
    except (TypeError, ValueError):
        raise PolicyFileError(f"{where}: observation_shape and action_nvec must be lists of integers") from None
    if env is not None:
        base_obs, base_act = env.observation_space, env.action_space
        if tuple(base_obs.shape or ()) != shape or not np.array_equal(np.asarray(base_act.nvec), nvec):
            raise PolicyFileError(f"{where}: the policy was trained for observation shape {shape} and action "
                                  f"nvec {nvec.tolist()} ({meta['env_id']}), the env has "
                                  f"{tuple(base_obs.shape or ())} and {np.asarray(base_act.nvec).tolist()}")
    obs_space = spaces.Box(-np.inf, np.inf, shape, np.float32)
    act_space = spaces.MultiDiscrete(nvec)
    kwargs = dict(net_arch=meta["net_arch"], activation_fn=getattr(torch.nn, ACTIVATIONS[meta["activation"]]),
                  share_features_extractor=bool(meta.get("share_features_extractor", True)))
    try:
        cls = policy_class(meta["algo"], meta.get("architecture", "mlp"))
    except ValueError as exc:
        raise PolicyFileError(f"{where}: {exc}") from None
    if meta.get("architecture") == "residual":
        try:
            kwargs["teacher"] = heuristic_data(meta.get("teacher"))
        except (TypeError, ValueError, AttributeError) as exc:
            raise PolicyFileError(f"{where}: teacher={meta.get('teacher')!r} is invalid ({exc})") from None
    try:
        pol = cls(obs_space, act_space, lambda _: 0.0, **kwargs)
    except (TypeError, ValueError, KeyError) as exc:
        raise PolicyFileError(f"{where}: net_arch={meta['net_arch']!r} cannot build a policy ({exc})") from None
    expected = {k: tuple(v.shape) for k, v in pol.state_dict().items()}
    got = {k: tuple(v.shape) for k, v in state.items()}
    if set(expected) != set(got):
        raise PolicyFileError(f"{where}: tensors missing {sorted(set(expected) - set(got))}, unexpected "
                              f"{sorted(set(got) - set(expected))} for the architecture in the JSON")
    bad = {k: (got[k], expected[k]) for k in expected if got[k] != expected[k]}
    if bad:
        name, (g, e) = next(iter(bad.items()))
        raise PolicyFileError(f"{where}: tensor {name!r} has shape {g}, the architecture needs {e}")
    pol.load_state_dict(state, strict=True)
    pol.set_training_mode(False)
    norm = _check_normalization(meta["normalization"], shape, where)
    return SavedPolicy(policy=pol, meta=meta, path=json_path, _norm=norm)


__all__ = ["save_policy", "load_policy", "copy_policy", "SavedPolicy", "PolicyFileError", "policy_paths", "FORMAT",
           "FORMAT_VERSION", "ALGOS"]
