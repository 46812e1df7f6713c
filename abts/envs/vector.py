"""K scenario copies in one libsumo simulation, as a Gymnasium ``VectorEnv``.

``gymnasium.make_vec("abts/Intersection-v0", num_envs=K)`` builds one network
holding K copies of the scenario 10 km apart (generated once per scenario and K
into a cache folder, see :func:`copies_network`) and steps them all with a
single ``simulationStep``.  Each copy behaves exactly as :class:`abts.envs.env.AbtsEnv`:
copy i, seeded ``seed + i``, samples the same cases as a single environment
reset with ``seed + i`` (as ``SyncVectorEnv`` would seed it) and, given the same
case, yields the same observations, rewards and outcomes.

On a network abts did not make (``net=PATH``), the K copies play at sites of that one
network whose cars cannot meet (:func:`abts.world.sites.disjoint_sites`): each copy draws its
next site among those no other copy is using; a network with fewer such sites than K is
refused.  Copy i's cases then depend on the other copies' sites too.

Autoreset follows Gymnasium 1.x's default ``NEXT_STEP`` mode: the step after a
copy's episode ends resets that copy (its action is ignored) and returns the
first observation of the new episode with reward 0.

Explicit cases: ``reset(options={"cases": [case_or_None, ...]})``, one entry per copy
(``None`` samples that copy's case).  The single environment's option is ``case``
(one mapping); the vector's is plural because it is a list of K, and a mapping given
as ``case`` to K copies would leave open whether all copies run it.  The keys inside
each case are the same: ``ego_speed``, ``obstacle_distance`` / ``foe_speed``,
``ego_distance``, ``foe_distance``.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from abts.envs.cases import check_fast_share, sample_training_case
from abts.envs.env import (
    ACTION_SPACE,
    ScenarioCore,
    default_net,
    given_case,
    load_world,
    observation_space,
    reset_options,
    step_info,
)
from abts.envs.observation import PAPER
from abts.world.case import Case
from abts.world.generate import generate
from abts.world.network import recorded_origin, scenario_path_for
from abts.world.sites import cache_dir


def copies_network(net: str | Path, scenario_path: str | Path | None, copies: int) -> tuple[Path, Path]:
    """A network with ``copies`` copies of ``net``'s scenario; (network path, scenario path).

    Built by :func:`abts.world.generate.generate` into a cache folder (``$ABTS_CACHE`` or
    ``~/.cache/abts``) keyed by the scenario file and the generator, so it is made
    once and always matches its scenario.
    """
    if recorded_origin(Path(net)) is None:  # any other network holds the copies at its own sites
        return Path(net), Path(scenario_path) if scenario_path is not None else scenario_path_for(net)
    spec, network = load_world(net, scenario_path)
    if network.copies == copies:
        return Path(net), spec.path
    # Keyed by what determines the output: the scenario file, the generator's code and K.
    generator = Path(generate.__code__.co_filename).read_bytes()
    key = hashlib.sha256(spec.path.read_bytes() + generator + f"|{copies}".encode()).hexdigest()[:16]
    out = cache_dir() / "nets" / f"{spec.name}_x{copies}_{key}"
    target = out / f"{spec.name}_x{copies}.net.xml"
    if not target.exists():
        generate(spec, out, str(spec.path), stem=f"{spec.name}_x{copies}", copies=copies)
    return target, spec.path


class AbtsVectorEnv(VectorEnv):
    """K independent copies of an abts scenario stepped by one libsumo simulation.

    ## Description
    Copy i is :class:`abts.envs.env.AbtsEnv` (how the copies share one network: this module's docstring).

    ## Action Space, Observation Space, Rewards
    :class:`~abts.envs.env.AbtsEnv`'s, batched: actions (K, 1), observations (K, 40) (K, 41 with
    ``observe_friction``), rewards (K,).

    ## Starting State
    ``reset(seed=s)`` seeds copy i's case generator with ``s + i`` (or ``seed=[s0, ..., s(K-1)]``);
    ``reset(options={"cases": [case_or_None, ...]})`` gives one case per copy (None: sampled).

    ## Episode End
    Each copy's, as :class:`~abts.envs.env.AbtsEnv`'s; the step after a copy's episode ends resets that
    copy (``NEXT_STEP`` autoreset).

    ## Info
    :class:`~abts.envs.env.AbtsEnv`'s keys, each a (K,) array (:func:`abts.envs.env.step_info`), but ``case``:
    the copies' cases are :attr:`cases`.

    ## Arguments
    ``num_envs``: K; the others are :class:`~abts.envs.env.AbtsEnv`'s (no ``gui``).
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        num_envs: int = 1,
        net: str | Path | None = None,
        scenario: str | Path | None = None,
        default_name: str | None = None,
        sumo_seed: int = 0,
        reward: dict | None = None,
        fast_case_share: float = 0.0,
        junctions=None,
        observe_friction: bool = False,
        zone: str | None = None,
        observation: str = PAPER,
        friction: tuple[float, float] | None = None,
        sensor: str | None = None,
        collision_at: str | None = None,
    ):
        if num_envs < 1:
            raise ValueError(f"num_envs must be ≥ 1, got {num_envs}")
        if net is None:
            if default_name is None:
                raise ValueError("AbtsVectorEnv needs net= (a network made by tools/make_nets.py)")
            net = default_net(default_name)
        net_path, scenario_path = copies_network(net, scenario, num_envs)
        self.core = ScenarioCore(
            net_path,
            scenario_path,
            seed=sumo_seed,
            reward=reward,
            copies=num_envs,
            junctions=junctions,
            observe_friction=observe_friction,
            zone=zone,
            layout=observation,
            friction=friction,
            sensor=sensor,
            collision_at=collision_at,
        )
        self.scenario = self.core.scenario
        self.fast_case_share = check_fast_share(self.scenario, fast_case_share)
        self.num_envs = num_envs
        self.single_observation_space = observation_space(self.scenario, observe_friction, observation)
        self.single_action_space = ACTION_SPACE
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._rngs = [seeding.np_random(None)[0] for _ in range(num_envs)]
        self._done = np.zeros(num_envs, bool)
        self.cases: list[Case | None] = [None] * num_envs

    @property
    def case_rngs(self) -> list[np.random.Generator]:
        """Each copy's case-sampling generator (``np_random`` of a single environment), for checkpoints."""
        return self._rngs

    def _case(self, copy: int, given, placing: dict | None = None) -> Case:
        """Copy ``copy``'s next case: ``given``, else sampled (on other networks at a site no other copy's cars
        can reach: copies ``placing`` now, or still running, keep theirs)."""
        if given is None:
            sites = self.core.sampling_sites
            if sites is not None:
                taken = set().union(
                    *(
                        self._site_of(other, placing).footprint
                        for other in range(self.num_envs)
                        if other != copy and (other in (placing or {}) or not self._done[other])
                    )
                )
                sites = [site for site in sites if not site.footprint & taken]
            return sample_training_case(self.scenario, self._rngs[copy], self.fast_case_share, sites)
        return given_case(self.scenario, given, f"reset cases[{copy}]")

    def _site_of(self, copy: int, placing: dict | None):
        """The site copy ``copy`` plays at (or is about to)."""
        if placing and copy in placing:
            return self.core.site_for(copy, placing[copy])
        return self.core.stepper.sites[copy]

    def reset(self, *, seed: int | list[int] | None = None, options: dict | None = None):
        options = reset_options(options, ("cases",))
        if seed is not None:
            seeds = seed if isinstance(seed, (list, tuple)) else [seed + i for i in range(self.num_envs)]
            if len(seeds) != self.num_envs:
                raise ValueError(f"reset: {len(seeds)} seeds for {self.num_envs} copies")
            self._rngs = [seeding.np_random(s)[0] for s in seeds]
        given = options.get("cases") or [None] * self.num_envs
        if len(given) != self.num_envs:
            raise ValueError(f"reset options: {len(given)} cases for {self.num_envs} copies")
        self._done[:] = True  # no copy's cars hold a site until placed again
        place = {}
        for i, g in enumerate(given):
            place[i] = self._case(i, g, place)
        self.cases = list(place.values())
        result = self.core.step(np.zeros(self.num_envs), place)
        self._done[:] = False
        return result.obs, step_info(self.core, result)

    def step(self, actions):
        place = {}
        for i in np.flatnonzero(self._done):
            place[int(i)] = self._case(int(i), None, place)
        for i, case in place.items():
            self.cases[i] = case
        result = self.core.step(actions, place)
        self._done = result.terminated | result.truncated
        return result.obs, result.reward, result.terminated, result.truncated, step_info(self.core, result)

    def close_extras(self, **kwargs):
        self.core.close()
