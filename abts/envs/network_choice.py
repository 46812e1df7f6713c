"""Several networks as one environment (:class:`NetworkChoice`), and the network files a list of paths names.

Training on a folder of junctions, on SUMO's own networks or on a mixture of scenario kinds plays one
:class:`abts.envs.env.AbtsEnv` per network, a network drawn per episode.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding

from abts.data import network_file
from abts.envs.cases import sample_case
from abts.envs.env import AbtsEnv
from abts.world.case import Case, CaseError
from abts.world.network import NetworkError


def network_files(paths) -> list[Path]:
    """Network files from paths and folders (a folder: its ``*.net.xml`` and ``*.net.xml.gz``, sorted); a name that
    is no file may be a network the SUMO wheel ships (``cross``, ``A10KW``, ``game/grid6/grid6``:
    :mod:`abts.envs.sumo_wheel`)."""
    from abts.envs.sumo_wheel import wheel_network

    files = []
    for given in paths:
        path = network_file(given)
        if not path.exists():
            path = wheel_network(given) or path
        if path.is_dir():
            found = sorted([*path.glob("*.net.xml"), *path.glob("*.net.xml.gz")])
            if not found:
                raise NetworkError(f"{path}: a folder without network files (*.net.xml, *.net.xml.gz)")
            files += found
        else:
            files.append(path)
    return files


class NetworkChoice(gym.Env):
    """Several networks as one environment: each episode draws a network, then a case on it.

    Every network gets its own :class:`AbtsEnv`; libsumo runs one simulation per process, so
    switching networks restarts the simulation (an episode's reset; about as costly as a few
    dozen steps).  ``reset(seed=s)`` seeds the draw with ``s`` and network i's cases with
    ``s + 1 + i``.  A case given to ``reset(options={"case": ...})`` names its network
    (``net``); :meth:`sample_cases` gives such cases, for evaluation.  ``info["net"]`` says
    where an episode plays.

    ``scenario``: one scenario file for every network, or None for each network's own.  Networks
    of different scenarios (``scenario=None``) make a *mixture*, one policy for every situation:
    their observations must have one layout (history length, features, step).  :attr:`scenario`
    is then the first network's, for that layout; :attr:`current` plays the episode.  A mixture's
    episode draws its scenario first, each as often, then one of that scenario's networks, so that
    twenty junctions do not crowd out the one pedestrian street; ``scenario_weights`` ({name: weight},
    a scenario not named weighing 1) makes some scenarios more frequent than others.
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        nets,
        scenario: str | Path | None = None,
        junctions=None,
        scenario_weights: dict[str, float] | None = None,
        **kwargs,
    ):
        nets = network_files(nets)
        if not nets:
            raise NetworkError("no network given")
        self.envs = [AbtsEnv(net=net, scenario=scenario, junctions=junctions, **kwargs) for net in nets]
        self.paths = [env.core.network.path.resolve() for env in self.envs]
        self.scenario = self.envs[0].scenario
        self.mixture = len({env.scenario.name for env in self.envs}) > 1
        for env, path in zip(self.envs, self.paths):
            layout = (env.scenario.episode.history_steps, env.scenario.episode.step_s)
            if layout != (self.scenario.episode.history_steps, self.scenario.episode.step_s):
                raise NetworkError(
                    f"{path}: {env.scenario.name} observes {layout[0]} steps of {layout[1]} s, "
                    f"{self.scenario.name} {self.scenario.episode.history_steps} of "
                    f"{self.scenario.episode.step_s} s: one policy cannot play both"
                )
        self.observation_space, self.action_space = self.envs[0].observation_space, self.envs[0].action_space
        self.current, self._net = self.envs[0], str(self.paths[0])
        self.weights = self._scenario_shares(scenario_weights)

    def _scenario_shares(self, weights: dict[str, float] | None):
        """Each scenario's share of a mixture's episodes, in :attr:`scenario_names`' order (None: each as often)."""
        if weights is None:
            return None
        names = self.scenario_names
        unknown = sorted(set(weights) - set(names))
        if unknown or not self.mixture:
            raise NetworkError(
                f"scenario weights name {unknown or sorted(weights)}: the networks play {', '.join(names)}"
                + ("" if self.mixture else " only, so there is nothing to weigh")
            )
        shares = np.array([weights.get(name, 1.0) for name in names])
        return shares / shares.sum()

    @property
    def scenario_names(self) -> list[str]:
        """The scenarios the networks play, each once, in the networks' order."""
        return list(dict.fromkeys(env.scenario.name for env in self.envs))

    def scenario_of(self, case: Case):
        """The scenario a case (naming its network) plays."""
        return self.envs[self._index(case.net)].scenario

    def _index(self, net) -> int:
        path = Path(net).resolve()
        if path not in self.paths:
            raise CaseError(f"reset case: network {net} is not one of this environment's {len(self.paths)}")
        return self.paths.index(path)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            for i, env in enumerate(self.envs):
                env.np_random, _ = seeding.np_random(seed + 1 + i)  # network i's case generator
        case = (options or {}).get("case")
        if case is not None:
            net = case.net if isinstance(case, Case) else dict(case).get("net")
            if net is None:
                raise CaseError("reset case: with several networks a case names its network ('net')")
            index = self._index(net)
        else:
            index = self._draw()
        self.current, self._net = self.envs[index], str(self.paths[index])
        obs, info = self.current.reset(options=options)
        return obs, info | {"net": self._net}

    def _draw(self) -> int:
        """The next episode's network: uniform over the networks; a mixture's over its scenarios first (each as
        often, or by their weights), then over that scenario's networks."""
        if not self.mixture:
            return int(self.np_random.integers(len(self.envs)))
        names = self.scenario_names
        if self.weights is None:
            name = names[int(self.np_random.integers(len(names)))]
        else:
            name = names[int(self.np_random.choice(len(names), p=self.weights))]
        members = [i for i, env in enumerate(self.envs) if env.scenario.name == name]
        return members[int(self.np_random.integers(len(members)))]

    def step(self, action):
        obs, reward, terminated, truncated, info = self.current.step(action)
        return obs, reward, terminated, truncated, info | {"net": self._net}

    def sample_cases(self, count: int, seed: int) -> list[Case]:
        """``count`` cases spread over the networks (network drawn per case), each naming its network."""
        rng = np.random.default_rng(seed)
        picks = rng.integers(len(self.envs), size=count)
        width = len(str(max(count - 1, 0)))
        cases = []
        for i, pick in enumerate(picks):
            env = self.envs[pick]
            case = sample_case(env.scenario, rng, sites=env.core.sampling_sites)
            cases.append(dataclasses.replace(case, case=f"s{seed}_{i:0{width}d}", net=str(self.paths[pick])))
        return cases

    def close(self):
        for env in self.envs:
            env.close()
