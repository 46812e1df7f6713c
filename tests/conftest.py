"""Shared fixtures: the real generated networks and scenario files of the project."""

from __future__ import annotations

from pathlib import Path

import pytest

from abts.world.scenario import KINDS

ROOT = Path(__file__).resolve().parent.parent
NETS = ROOT / "sumo_nets"
SCENARIOS = ROOT / "scenarios"
NAMES = KINDS


def net_path(name: str) -> Path:
    return NETS / f"{name}.net.xml"


@pytest.fixture
def make_env():
    """Build AbtsEnv instances and close them after the test (one libsumo simulation per process)."""
    from abts.envs.env import AbtsEnv

    made = []

    def factory(name: str = "static_obstacle", **kwargs):
        env = AbtsEnv(net=kwargs.pop("net", net_path(name)), **kwargs)
        made.append(env)
        return env

    yield factory
    for env in made:
        env.close()
