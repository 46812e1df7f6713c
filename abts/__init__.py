"""abts: autonomous braking and throttle control learned with DDPG on Eclipse SUMO.

Importing the package registers the Gymnasium environments
``abts/StaticObstacle-v0``, ``abts/StopSign-v0``, ``abts/Intersection-v0``, ``abts/Pedestrian-v0`` and
``abts/LeadVehicle-v0``.
"""

from __future__ import annotations

__version__ = "0.1.0"

ENV_IDS = {
    "abts/StaticObstacle-v0": "static_obstacle",
    "abts/StopSign-v0": "stop_sign",
    "abts/Intersection-v0": "intersection",
    "abts/Pedestrian-v0": "pedestrian",
    "abts/LeadVehicle-v0": "lead_vehicle",
}


def register_envs() -> None:
    import gymnasium

    for env_id, name in ENV_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(
                id=env_id,
                entry_point="abts.envs.env:AbtsEnv",
                vector_entry_point="abts.envs.vector:AbtsVectorEnv",
                kwargs={"default_name": name},
                disable_env_checker=False,
            )


register_envs()
