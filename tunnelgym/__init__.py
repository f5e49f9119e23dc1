"""tunnelgym: Gymnasium maintenance environments on a vehicle-track-tunnel solver.

Importing the package registers the environment ids (lazy entry points; the environment
module is imported by ``gymnasium.make``)::

    import gymnasium as gym
    import tunnelgym  # noqa: F401
    env = gym.make("tunnelgym/TunnelMaintenance-v1")

| id | sections | horizon |
|---|---|---|
| ``tunnelgym/TunnelMaintenanceSmall-v1`` | 4 x 100 m | 120 months |
| ``tunnelgym/TunnelMaintenance-v1`` | 12 x 100 m | 120 months |
| ``tunnelgym/TunnelMaintenanceLarge-v1`` | 40 x 100 m | 120 months |

The episode ends at ``horizon_months`` (an argument, 120 by default) as *terminated*: the
observation holds the time left, so the horizon is part of the task and a learner must not
bootstrap a value past it. The ids register no ``max_episode_steps`` (a ``TimeLimit`` would
truncate at 120 months whatever ``horizon_months`` says); pass one to ``gymnasium.make`` to cut
episodes short on purpose (they are then *truncated*).
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

ENV_IDS = {
    "tunnelgym/TunnelMaintenanceSmall-v1": 4,
    "tunnelgym/TunnelMaintenance-v1": 12,
    "tunnelgym/TunnelMaintenanceLarge-v1": 40,
}
#: ids of earlier versions, refused with a message naming their successor
RETIRED_IDS = {
    "tunnelgym/TunnelMaintenanceSmall-v0": "tunnelgym/TunnelMaintenanceSmall-v1",
    "tunnelgym/TunnelMaintenance-v0": "tunnelgym/TunnelMaintenance-v1",
    "tunnelgym/TunnelMaintenanceLarge-v0": "tunnelgym/TunnelMaintenanceLarge-v1",
}
DEFAULT_HORIZON_MONTHS = 120

for _id, _n in ENV_IDS.items():
    if _id not in registry:
        register(id=_id, entry_point="tunnelgym.env:TunnelMaintenanceEnv",
                 kwargs={"n_sections": _n, "horizon_months": DEFAULT_HORIZON_MONTHS})


def retired_id_message(env_id: str) -> str | None:
    """Why ``env_id`` is no longer served (and what replaces it), or None if it is not retired."""
    new = RETIRED_IDS.get(str(env_id))
    if new is None:
        return None
    return (f"{env_id} was retired in tunnelgym 0.2.0: its objective let an incident end the episode's "
            f"cost, its works could damage the track and its settlement ran far beyond the cited lines. "
            f"Use {new} (see CHANGELOG.md); policies and tuned heuristics made for {env_id} must be "
            f"retrained or re-tuned on it")


__all__ = ["ENV_IDS", "RETIRED_IDS", "DEFAULT_HORIZON_MONTHS", "retired_id_message"]
