"""tunnelgym: Gymnasium maintenance environments on a vehicle-track-tunnel solver.

Importing the package registers the environment ids (lazy entry points; the environment
module is imported by ``gymnasium.make``)::

    import gymnasium as gym
    import tunnelgym  # noqa: F401
    env = gym.make("tunnelgym/TunnelMaintenance-v0")

| id | sections | horizon |
|---|---|---|
| ``tunnelgym/TunnelMaintenanceSmall-v0`` | 4 x 100 m | 120 months |
| ``tunnelgym/TunnelMaintenance-v0`` | 12 x 100 m | 120 months |
| ``tunnelgym/TunnelMaintenanceLarge-v0`` | 40 x 100 m | 120 months |
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

ENV_IDS = {
    "tunnelgym/TunnelMaintenanceSmall-v0": 4,
    "tunnelgym/TunnelMaintenance-v0": 12,
    "tunnelgym/TunnelMaintenanceLarge-v0": 40,
}
DEFAULT_HORIZON_MONTHS = 120

for _id, _n in ENV_IDS.items():
    if _id not in registry:
        register(id=_id, entry_point="tunnelgym.env:TunnelMaintenanceEnv",
                 max_episode_steps=DEFAULT_HORIZON_MONTHS,
                 kwargs={"n_sections": _n, "horizon_months": DEFAULT_HORIZON_MONTHS})

__all__ = ["ENV_IDS", "DEFAULT_HORIZON_MONTHS"]
