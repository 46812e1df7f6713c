"""Gymnasium environments for the paper's scenarios, on a libsumo simulation.

:class:`ScenarioCore` steps K scenario copies of one simulation with array
arithmetic (the rules live in :mod:`abts.envs.rules`); :class:`AbtsEnv` is the
single-copy Gymnasium environment on top of it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import asdict, dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np

from abts.data import network_file
from abts.envs import rules
from abts.envs.cases import check_fast_share, sample_training_case
from abts.envs.observation import PAPER, RANGE_M, bounds, features_per_step, step_features
from abts.world import pedestrian
from abts.world.case import Case, CaseError, case_friction, case_from_mapping, check_fits
from abts.world.generate import REAL_TIME_DELAY_MS
from abts.world.network import read_network, scenario_path_for
from abts.world.scenario import MAX_FRICTION, Scenario, load_scenario, with_collision_at, with_reward, with_zone
from abts.world.sensor import delay_steps, in_envelope, with_sensor
from abts.world.stepper import SumoStepper
from abts.world.vehicle import LongitudinalModel, split_action
from abts.xp import array, scalar

_SAFE = rules.OUTCOMES.index("safe")
OUTCOME_NAMES = np.array(rules.OUTCOMES, dtype=object)
"""The outcomes' names by index, as an array: K copies' ``info["outcome"]`` is ``OUTCOME_NAMES[outcome]``."""


def default_net(name: str) -> Path:
    return network_file(name)


def with_friction(scenario: Scenario, friction: tuple[float, float] | None) -> Scenario:
    """``scenario`` whose sampled cases draw the road's μ uniformly from ``friction`` (None: as it is)."""
    if friction is None:
        return scenario
    return dataclasses.replace(scenario, cases=dataclasses.replace(scenario.cases, friction=tuple(friction)))


def load_world(
    net: str | Path, scenario: str | Path | None = None, copies: int = 1, junctions=None, collision_at: str | None = None
):
    """(scenario, network) for a network file; the scenario is found from the network unless given
    (``scenarios/intersection.toml`` for a network abts did not make); ``collision_at``: where the scenario judges a
    collision instead of its file's (the network's sites then hold the contact stretches it needs)."""
    scenario_path = Path(scenario) if scenario is not None else scenario_path_for(net)
    spec = with_collision_at(load_scenario(scenario_path), collision_at)
    return spec, read_network(net, spec, copies=copies, junctions=junctions)


class ScenarioCore:
    """Scenario copies of one simulation: actions in, observations, rewards and outcomes out.

    With ``vectorised=False`` (one copy) values are plain floats and the rules run on
    :data:`abts.xp.scalar`; otherwise on NumPy arrays of shape (K,).
    """

    def __init__(
        self,
        net: str | Path,
        scenario: str | Path | None = None,
        seed: int = 0,
        vectorised: bool = True,
        reward: dict | None = None,
        gui: bool = False,
        gui_delay_ms: float = REAL_TIME_DELAY_MS,
        copies: int = 1,
        junctions=None,
        observe_friction: bool = False,
        zone: str | None = None,
        layout: str = PAPER,
        friction: tuple[float, float] | None = None,
        sensor: str | None = None,
        collision_at: str | None = None,
    ):
        self.features = features_per_step(layout)
        spec, self.network = load_world(net, scenario, copies=copies, junctions=junctions, collision_at=collision_at)
        self.observe_friction, self.layout = observe_friction, layout
        self.scenario = with_sensor(with_friction(with_zone(with_reward(spec, reward), zone), friction), sensor)
        k, e = self.network.copies, self.scenario.episode
        if not vectorised and k != 1:
            raise ValueError(f"{net}: holds {k} scenario copies; use gymnasium.make_vec for several")
        self.stepper = SumoStepper(
            self.network, self.scenario, seed=seed, scalar=not vectorised, gui=gui, gui_delay_ms=gui_delay_ms
        )
        self.copies, self.vectorised = k, vectorised
        self.xp = array if vectorised else scalar
        zero = np.zeros(k) if vectorised else 0.0
        self.model = LongitudinalModel(self.scenario.vehicle, e.step_s, self.xp, k, actuator=self.scenario.actuator)
        self.sensing = not self.scenario.sensor.is_ideal
        """A sensor that may miss an object or see it late (:mod:`abts.world.sensor`); the ideal one sees all at once."""
        self.latency = delay_steps(self.scenario.sensor.latency_s, e.step_s)
        """The sensor's latency in steps: the observation's newest step, and ``info``'s perceived keys, are this old."""
        self.night = np.zeros(k, bool) if vectorised else False
        """Per copy: its case plays at night (the sensor's night range)."""
        self.perceived: dict | None = None
        self.world: dict | None = None
        """With a sensor that is not ideal: ``info``'s perceived keys as the sensor delivers them this step, and
        their true values (:func:`perception`)."""
        self._line: dict | None = None  # the perceived keys' delay line, per key (K, latency + 1), oldest first
        self._route_line = np.zeros((k, self.latency + 1))  # the ego's route coordinate, the same delay line's ages
        # With latency the history holds that many steps more: the observation is its oldest history_steps.
        self.history = np.zeros((k, e.history_steps + self.latency, self.features), np.float32)
        self.steps = np.zeros(k, np.int64) if vectorised else 0
        self.cleared_steps = np.zeros(k, np.int64) if vectorised else 0
        self.ego_speed = self.last_accel = self.last_action = zero
        self.peak_decel_mps2 = zero
        """The episode's largest deceleration so far, per copy (for the peak_decel reward term)."""
        self.box = self.phantom = None
        """The pedestrian kind: (the phantom's situation, whether it stands in for the person) after each step."""
        if self.scenario.kind == "pedestrian":
            self.box = rules.WalkFrame(
                *(np.full(k, np.nan) if vectorised else np.nan for _ in range(6)), np.zeros(k, bool) if vectorised else False
            )
        elif self.scenario.has_box:
            fields = rules.BoxCoordinates.__dataclass_fields__
            self.box = rules.BoxCoordinates(*(np.full(k, np.nan) if vectorised else np.nan for _ in fields))
        nothing_m = self.scenario.street.sensor_range_m if self.scenario.kind == "pedestrian" else RANGE_M
        self._nothing = np.array([nothing_m, 0.0, 0.0, 0.0], np.float32)
        """What the sensor reports when it sees nothing: something at its range, straight ahead, moving with the ego."""

    @property
    def sampling_sites(self):
        """The sites sampled cases are drawn from: None on abts's own networks (each copy has its one site)."""
        return None if self.network.generated else self.network.sites

    def site_for(self, copy: int, case: Case, where: str = "case"):
        """The site a case plays at in this copy, checked: its cars can start where the case says."""
        try:
            site = self.network.sites[self.network.site_index(case, copy)]
            if case.target is not None and self.scenario.kind == "intersection":  # a crossing motorcycle's own zone
                site = self.network.target_site(site, case.target)
        except ValueError as err:
            raise CaseError(f"{where}: {err}") from None
        check_fits(self.scenario, site, case, where)
        return site

    def _on_road(self, case: Case) -> Case:
        """The case with its road's μ filled in (a case built by hand may leave it to the scenario)."""
        if case.friction is not None:
            return case
        return dataclasses.replace(case, friction=case_friction(self.scenario, None))

    def _set_box(self, copy: int, site, case: Case) -> None:
        if self.scenario.kind == "pedestrian":
            walk = site.walk
            values = (
                *walk.origin_xy,
                *walk.along_xy,
                site.target_m,
                pedestrian.walk_sign(case.pedestrian_side),
                bool(case.occluded),
            )
            names = ("origin_x", "origin_y", "along_x", "along_y", "line_m", "sign", "occluded")
        else:
            conflict = self.scenario.episode.zone == "conflict"
            ego_box, foe_box = (site.ego.zone_m, site.foe.zone_m) if conflict else (site.ego.box_m, site.foe.box_m)
            values = (*ego_box, *site.ego.crossing_m, *foe_box, *site.ego.contact_m, *site.foe.contact_m)
            names = rules.BoxCoordinates.__dataclass_fields__
        for name, value in zip(names, values):
            if self.vectorised:
                getattr(self.box, name)[copy] = value
            else:
                setattr(self.box, name, value)

    def step(self, actions, place: dict[int, Case] | None = None) -> StepResult:
        """Advance every copy one step; copies in ``place`` start a new episode with that case.

        For placed copies the result is the new episode's first observation, with
        reward 0 and neither flag set (their action is ignored).
        """
        xp, place = self.xp, place or {}
        if self.vectorised:
            actions = np.asarray(actions, dtype=float).reshape(self.copies)
        else:
            actions = _one_value(actions)
        actions = xp.minimum(1.0, xp.maximum(-1.0, actions))
        accel = self.model.acceleration_mps2(actions, self.ego_speed)
        placing = {copy: (self._on_road(case), self.site_for(copy, case)) for copy, case in place.items()}
        for copy, (case, _) in placing.items():
            self.model.set_friction(copy, case.friction)
            if self.vectorised:
                self.night[copy] = bool(case.night)
            else:
                self.night = bool(case.night)
        if self.box is not None:
            for copy, (case, site) in placing.items():
                self._set_box(copy, site, case)
        r = self.readings = self.stepper.advance(accel if self.vectorised else (accel,), placing)
        sit = rules.situation(self.scenario, r, self.box, xp)
        if self.sensing:  # seen only within the sensor's envelope (and, for a person, not behind the parked car)
            seen = in_envelope(self.scenario.sensor, sit.distance_m, sit.rel_x, sit.rel_y, self.night, xp)
            sit.visible = seen if sit.visible is True else sit.visible & seen
        if self.scenario.kind == "pedestrian":
            stands_in = self.box.occluded & xp.logical_not(sit.visible)
            self.phantom = rules.phantom_situation(self.scenario, r, self.box, xp), stands_in
        previous_action = self.last_action
        decel = xp.maximum(-accel, 0.0)
        decel_rise = xp.maximum(decel - self.peak_decel_mps2, 0.0)
        self.peak_decel_mps2 = xp.maximum(self.peak_decel_mps2, decel)
        self.ego_speed, self.last_action, self.last_accel = r.ego_speed, actions, accel
        self.steps = self.steps + 1
        self.cleared_steps = xp.where(sit.foe_to_clear_m > 0, 0, self.cleared_steps + 1)
        at_limit = (self.steps >= self.scenario.max_steps) | r.path_end  # the path's end: far past the junction
        outcome = rules.outcomes(self.scenario, sit, r.ego_speed, r.sumo_collision, at_limit, self.cleared_steps, xp)
        terms = rules.reward_terms(
            self.scenario, outcome, sit, actions, previous_action, r.ego_speed, r.foe_speed, decel_rise, xp
        )
        fresh = False
        if place:
            fresh = np.isin(np.arange(self.copies), list(place)) if self.vectorised else True
            outcome, at_limit, terms = self._start_episodes(fresh, outcome, at_limit, terms)
        self._remember(sit, fresh)
        if self.sensing:
            self.world = perception(self, sit)
            self.perceived = self._delay(self.world, fresh)
            if self.latency:
                self.perceived |= self._perception_age(r.ego_route_m, fresh)
        terminated = outcome != _SAFE
        return StepResult(
            self._observation(), sum(terms), terminated, at_limit & xp.logical_not(terminated), outcome, terms, sit
        )

    def _observation(self) -> np.ndarray:
        """(K, steps · F): the history, oldest step first (F features per step of the layout,
        :mod:`abts.envs.observation`); with ``observe_friction`` μ appended."""
        history = self.history[:, : self.scenario.episode.history_steps] if self.latency else self.history
        obs = history.reshape(self.copies, -1).copy()
        if not self.observe_friction:
            return obs
        return np.concatenate([obs, np.reshape(self.model.friction, (self.copies, 1)).astype(np.float32)], axis=1)

    def _start_episodes(self, fresh, outcome, at_limit, terms):
        """Copies whose cars were just placed: this step is their reset, so their counters, actuator
        and reward start from zero, and their episode has not ended."""
        xp = self.xp
        self.model.reset(fresh)
        self.steps = xp.where(fresh, 0, self.steps)
        self.cleared_steps = xp.where(fresh, 0, self.cleared_steps)
        self.last_action, self.last_accel = xp.where(fresh, 0.0, self.last_action), xp.where(fresh, 0.0, self.last_accel)
        self.peak_decel_mps2 = xp.where(fresh, 0.0, self.peak_decel_mps2)
        return (
            xp.where(fresh, _SAFE, outcome),
            at_limit & xp.logical_not(fresh),
            tuple(xp.where(fresh, 0.0, term) for term in terms),
        )

    def _delay(self, values: dict, fresh) -> dict:
        """``values`` (this step's perceived keys) as the sensor delivers them: :attr:`latency` steps old, out of a
        delay line per copy that a new episode fills with its first reading."""
        if not self.latency:
            return values
        if self._line is None:
            self._line = {key: np.zeros((self.copies, self.latency + 1)) for key in values}
        out = {}
        for key, value in values.items():
            line = self._push(self._line[key], value, fresh)
            oldest = line[:, 0].copy()
            if isinstance(value, (bool, np.bool_)) or getattr(value, "dtype", None) == np.bool_:
                oldest = oldest.astype(bool)
            out[key] = oldest if self.vectorised else oldest[0].item()
        return out

    def _push(self, line: np.ndarray, value, fresh) -> np.ndarray:
        """``value`` into the delay ``line`` (copies × steps, oldest first), whose copies starting an episode are
        filled with it; returns the line."""
        line[:, :-1] = line[:, 1:]
        line[:, -1] = value
        if self.vectorised and fresh is not False:
            line[fresh] = line[fresh, -1:]
        elif not self.vectorised and fresh:
            line[:] = line[:, -1:]
        return line

    def _perception_age(self, ego_route_m, fresh) -> dict:
        """How old the perceived keys are (``perception_age_steps``: the latency, or the steps since the episode
        began if fewer) and how far the ego has driven since (``perception_travel_m``, its own odometry): the filter
        rolls its picture forward by them (:mod:`abts.control.shield`)."""
        line = self._push(self._route_line, ego_route_m, fresh)
        age = np.minimum(self.steps, self.latency)  # the episode's steps so far (0 on its first), up to the latency
        travel = line[:, -1] - line[:, 0]  # from where the perceived reading was taken to now
        if self.vectorised:
            return {"perception_age_steps": age, "perception_travel_m": travel}
        return {"perception_age_steps": int(age), "perception_travel_m": float(travel[0])}

    def _remember(self, sit: rules.Situation, fresh) -> None:
        """Push this step's features into the observation history (a new episode's fills it); the relative
        position and velocity of an object the sensor cannot see (a pedestrian behind the parked car, anything
        outside the sensor's envelope) read as :attr:`_nothing`."""
        if self.features == len(rules.PAPER_READING):
            reading = (sit.rel_x, sit.rel_y, sit.rel_vx, sit.rel_vy)
        else:
            reading = step_features(self.scenario, sit, self.readings, self.phantom, self.xp)
        self.history[:, :-1] = self.history[:, 1:]
        paper = len(rules.PAPER_READING)
        if self.vectorised:
            self.history[:, -1] = np.stack(reading, axis=1)
            if self.scenario.kind == "pedestrian" or self.sensing:
                self.history[~np.asarray(sit.visible), -1, :paper] = self._nothing
            if fresh is not False:
                self.history[fresh] = self.history[fresh, -1:]
        else:
            self.history[0, -1] = reading
            if not sit.visible:
                self.history[0, -1, :paper] = self._nothing
            if fresh:
                self.history[0, :] = self.history[0, -1]

    def close(self) -> None:
        self.stepper.close()


def _one_value(action) -> float:
    """The single environment's action as a float (from a float, a (1,) array or a list)."""
    try:
        return float(action)
    except TypeError:
        return float(np.asarray(action).reshape(-1)[0])


@dataclass(slots=True)
class StepResult:
    """What one step gives: ``obs`` (K, steps · F); the rest floats (one copy) or (K,) arrays."""

    obs: np.ndarray
    reward: object
    terminated: object
    truncated: object
    outcome: object
    terms: tuple
    situation: rules.Situation


def observation_space(scenario: Scenario, observe_friction: bool = False, layout: str = PAPER) -> gym.spaces.Box:
    low, high = bounds(layout, scenario.episode.history_steps)
    if not observe_friction:
        return gym.spaces.Box(low, high, dtype=np.float32)
    low, high = np.append(low, np.float32(0.0)), np.append(high, np.float32(MAX_FRICTION))
    return gym.spaces.Box(low, high, dtype=np.float32)


ACTION_SPACE = gym.spaces.Box(-1.0, 1.0, (1,), dtype=np.float32)


def reset_options(options: dict | None, allowed: tuple[str, ...]) -> dict:
    """``options`` of a reset (None: none), checked: a key not in ``allowed`` is an error, not ignored."""
    options = options or {}
    unknown = set(options) - set(allowed)
    if unknown:
        expected = ", ".join(repr(key) for key in allowed)
        raise ValueError(f"reset options: unknown key(s) {sorted(unknown)} (expected {expected})")
    return options


def given_case(scenario: Scenario, given, where: str) -> Case:
    """A case given to a reset: a :class:`Case` as it is, a mapping of case keys read and checked as one."""
    return given if isinstance(given, Case) else case_from_mapping(scenario, dict(given), where)


def _as_is(value):
    return value


def step_info(core: ScenarioCore, result: StepResult) -> dict:
    """One step's ``info`` (its keys: :class:`AbtsEnv`'s Info), built here for one copy and for K alike.

    One copy: plain values.  K copies (:class:`abts.envs.vector.AbtsVectorEnv`): one (K,) array per key, entry i
    for copy i, as Gymnasium's vector environments give ``info``; the values the core keeps and changes in
    place are copied, so an ``info`` stays as it was given.  The case is not here: :class:`AbtsEnv` adds
    ``case``, the vector environment holds its copies' cases in ``cases``.
    """
    scenario, sit, readings = core.scenario, result.situation, core.readings
    if core.vectorised:
        outcome, kept, flag = OUTCOME_NAMES[result.outcome], np.copy, np.copy
    else:
        outcome, kept, flag = rules.OUTCOMES[result.outcome], _as_is, bool
    throttle, brake = split_action(core.last_action, core.xp)
    seen = core.perceived if core.sensing else perception(core, sit)
    info = {
        "outcome": outcome,
        "reward_terms": dict(zip(rules.REWARD_TERMS, result.terms)),
        "time_s": core.steps * scenario.episode.step_s,
        "gap_m": seen["gap_m"],
        "distance_m": seen["distance_m"],
        "ego_speed": kept(core.ego_speed),
        "acceleration_mps2": core.last_accel,
        "actuator_mps2": kept(core.model.applied_mps2),
        "throttle": throttle,
        "brake": brake,
        "ttc_s": seen["ttc_s"],
        "sumo_collision": flag(readings.sumo_collision),
        "friction": kept(core.model.friction),
    }
    info |= {key: value for key, value in seen.items() if key not in info}
    if core.model.dead_steps:  # the commands in flight: the filter's forward model starts from them
        info["actuator_pending"] = core.model.pending.copy() if core.vectorised else tuple(core.model.pending[0].tolist())
    if core.sensing:
        info["world"] = {k: v for k, v in core.world.items() if k in WORLD_KEYS or k in rules.CONTACT_KEYS}
    return info


#: ``info``'s keys that are the truth of what the sensor perceives (``info["world"]``, :mod:`abts.world.sensor`;
#: judged at contact, :data:`abts.envs.rules.CONTACT_KEYS` too).
WORLD_KEYS = ("gap_m", "distance_m", "ttc_s", "ego_to_clear_m", "foe_to_box_m", "foe_to_clear_m", "foe_speed")


def perception(core: ScenarioCore, sit: rules.Situation) -> dict:
    """``info``'s keys that the sensor perceives, this step's true values (the obstacle's or foe's geometry and
    speed, whether it is seen, the phantom's): :func:`step_info` gives them delayed by the sensor's latency."""
    scenario, readings = core.scenario, core.readings
    kept, flag = (np.copy, np.copy) if core.vectorised else (_as_is, bool)
    keys = {"gap_m": sit.gap_m, "distance_m": sit.distance_m, "ttc_s": sit.ttc_s}
    if scenario.follows_lead:  # scenario 1's keys, and the car ahead's speed
        keys["foe_speed"] = kept(readings.foe_speed)
    elif not scenario.is_static:
        keys |= {
            "ego_to_clear_m": sit.ego_to_clear_m,
            "foe_to_box_m": sit.foe_to_box_m,
            "foe_to_clear_m": sit.foe_to_clear_m,
            "foe_speed": kept(readings.foe_speed),
        }
    if scenario.kind == "pedestrian" or core.sensing:
        keys["visible"] = flag(sit.visible)
    if scenario.kind == "pedestrian":
        keys |= _phantom_info(core)
    if sit.contact is not None:  # judged at contact: the filter's last tier reads them
        keys |= dict(zip(rules.CONTACT_KEYS, sit.contact))
    return keys


def _phantom_info(core: ScenarioCore) -> dict:
    """The phantom's keys (:func:`abts.envs.rules.phantom_situation`); without a parked car no one can be hidden,
    and the phantom is infinitely far, at speed 0."""
    ghost, stands_in = core.phantom
    xp, occluded = core.xp, core.box.occluded

    def only_parked(value, otherwise=np.inf):
        return xp.where(occluded, value, otherwise)

    return {
        "phantom": np.copy(stands_in) if core.vectorised else bool(stands_in),
        "phantom_gap_m": only_parked(ghost.gap_m),
        "phantom_ego_to_clear_m": only_parked(ghost.ego_to_clear_m),
        "phantom_to_box_m": only_parked(ghost.foe_to_box_m),
        "phantom_to_clear_m": only_parked(ghost.foe_to_clear_m),
        "phantom_speed": only_parked(ghost.gap_m * 0.0 + core.scenario.cases.pedestrian_speed[1], 0.0),
    }


class AbtsEnv(gym.Env):
    """Autonomous braking and throttle on a SUMO scenario (Dubey, Agrawal, Kasad).

    ## Description
    The ego drives straight at an *obstacle*, a stopped car or a stop line (scenario 1:
    ``abts/StaticObstacle-v0``, ``abts/StopSign-v0``), or meets a *foe*, the other road user:
    a car that crosses an intersection ignoring the ego's right of way (scenario 2:
    ``abts/Intersection-v0``), or a pedestrian who crosses the street, stepping out from a
    footpath on the near or the far side, maybe from behind a parked car (scenario 3:
    ``abts/Pedestrian-v0``, :mod:`abts.world.pedestrian`), or follows a car ahead in its lane that drives at its own
    speed and may brake down to a stop (``abts/LeadVehicle-v0``, :mod:`abts.world.lead`; scenario 1's rules and
    reward, :mod:`abts.envs.rules`).  Every 0.1 s the agent applies
    throttle or brake.  SUMO (libsumo) moves everyone: the ego with exactly the acceleration
    of abts's vehicle model (speed mode 32), the crossing car at its initial speed, the
    pedestrian at its own; the stopped car stays stopped.

    ## Action Space
    ``Box(-1, 1, (1,), float32)``: below 0 brake = −a, above 0 throttle = a.
    :mod:`abts.world.vehicle` turns them into an acceleration (drive and brake limits, the
    road's grip, rolling and air resistance, optional actuator lag).

    ## Observation Space
    ``observation="paper"`` (the default): ``Box(low, high, (40,), float32)``, the last 10 steps, oldest
    first, step i at indices 4i to 4i + 3, of the obstacle or foe relative to the ego's front bumper, in
    the ego's frame (x forward, y to the left).  ``observation="invariant"``: ``(110,)``, 11 per step, the
    paper's 4 first, then 7 that say where the conflict is (:mod:`abts.envs.observation`):

    | index (F = 4 or 11) | meaning                                              | unit | bounds |
    |--------|------------------------------------------------------|------|---------|
    | Fi + 0 | obstacle or foe − ego front bumper, x                | m    | ±1000   |
    | Fi + 1 | obstacle or foe − ego front bumper, y                | m    | ±1000   |
    | Fi + 2 | obstacle's or foe's velocity − ego's velocity, x     | m/s  | ±150    |
    | Fi + 3 | obstacle's or foe's velocity − ego's velocity, y     | m/s  | ±150    |
    | 11i + 4 | the ego's speed                                     | m/s  | 0 to 150 |
    | 11i + 5, 6 | the ego's distance along its path to its stretch of the conflict zone, and to its end | m | ±150 |
    | 11i + 7 | the foe's speed (the obstacle's: 0)                 | m/s  | 0 to 150 |
    | 11i + 8, 9 | the foe's distance to its own stretch, and to its end | m | ±150 |
    | 11i + 10 | 1 if the foe is seen, else 0                       | –    | 0 to 1  |
    | last   | the road's friction μ (only with ``observe_friction``) | –  | 0 to 1.5 |

    The point observed is the stopped car's rear bumper, the stop line, the crossing car's
    front bumper, or the pedestrian.  A pedestrian the sensor cannot see (behind the parked
    car) reads as ``(sensor_range_m, 0, 0, 0)``: nothing near, nothing closing; in the
    invariant layout its zone features then describe the *phantom*, a person who may step out
    at the parked car's front corner at the scenario's highest walking speed.  At reset the
    history is filled with the first reading.

    ## Rewards
    The paper's, term by term in ``info["reward_terms"]`` (weights from the scenario file's
    ``[reward]``; d is the distance to the obstacle or foe, v the ego's speed, a the action):

    * ``collision``: −(α·d² + β)·|a| − (η·v² + λ) on the step that ends in a collision
      (scenario 2: v is the ego's speed minus the foe's);
    * ``early_stop``: −(α·d² + γ) on the step that ends in an early stop (scenarios 2 and
      3: d is the gap to the safety box);
    * ``high_speed``: −(α·v² + μ) on the step that crosses too fast;
    * ``safe``: +δ on every other step, a safe stop included;
    * ``brake_effort``, ``jerk``, ``hard_brake``, ``peak_decel``, ``progress``: comfort
      and progress terms that are not the paper's, 0 unless weighted (``reward=``).

    ## Starting State
    ``reset(seed=...)`` samples a case (on another network: a site first) from the scenario
    file's ranges inside its TTC window with ``self.np_random``; ``reset(options={"case": {...}})`` runs an
    explicit case (keys ``ego_speed``, ``obstacle_distance`` / ``foe_speed``,
    ``ego_distance``, ``foe_distance``; the pedestrian's ``pedestrian_speed``,
    ``pedestrian_side``, ``impact_offset``, ``occluded``; SI units).  ``options={"fcd": path}`` also
    records the episode as SUMO FCD output (with acceleration) in ``path``; the
    file is complete after the next reset, :meth:`flush_fcd` or :meth:`close`.

    ## Episode End
    The episode terminates on the first step with one of these outcomes (``info["outcome"]``;
    the thresholds are the scenario file's ``[episode]``):

    1. ``collision``: SUMO reports one, or scenario 1's gap along the ego's path falls below
       the safety distance, or both bodies are in the safety box at once (scenario 2: the
       junction's outline widened by the safety distance; scenario 3: the ego's body in the
       box around the pedestrian while the pedestrian is in the band the ego sweeps);
    2. ``early_stop``: the ego stops (below ``stopped_speed_mps``) farther than
       ``early_stop_gap_m`` from the obstacle or before the safety box; scenario 1: or is
       still that far at the time limit; scenarios 2 and 3: or is still stopped
       ``restart_grace_s`` after the foe has left the box;
    3. ``high_speed`` (scenarios 2 and 3, when ``intersection_speed_limit_mps`` is set): the
       ego's body is on the crossing faster than that limit.

    Every other step is ``safe``: a safe stop does not end the episode (see
    :mod:`abts.envs.rules` for why).

    The episode is truncated at the scenario's time limit (12 s; the intersection 7.5 s), or
    when the ego nears the end of its path (on a network abts did not make, far past the
    junction), unless it terminates on that step.

    ## Info
    Built by :func:`step_info`; distances in m, speeds in m/s, accelerations in m/s².  The keys of what the sensor
    perceives (:func:`perception`: the distances, ``ttc_s``, ``foe_speed``, ``visible``, the phantom's) are as the
    sensor delivers them, after its latency (:mod:`abts.world.sensor`); with the ideal sensor, the truth.

    | key | meaning | scenarios |
    |-----|---------|-----------|
    | ``outcome`` | ``collision``, ``early_stop``, ``high_speed`` or ``safe`` | all |
    | ``reward_terms`` | the reward's terms by name (above) | all |
    | ``time_s`` | time since reset | all |
    | ``gap_m`` | scenario 1: to the obstacle along the ego's path; else: to the safety box | all |
    | ``distance_m`` | ego front bumper to the obstacle or foe, straight line | all |
    | ``ego_speed``, ``acceleration_mps2`` | the ego's speed; the acceleration of the last step | all |
    | ``actuator_mps2`` | the actuator's state: after the lag and the build-up, before the stop at zero speed | all |
    | ``throttle``, ``brake`` | the last action, split (each 0 to 1) | all |
    | ``ttc_s`` | constant-speed time to collision (scenario 1: to the safety distance; else: both in the box) | all |
    | ``sumo_collision`` | SUMO's own collision report | all |
    | ``friction`` | the road's μ | all |
    | ``case`` | the episode's case (its keys) | all |
    | ``ego_to_clear_m`` | what the ego still drives until its rear leaves the safety box (≤ 0: cleared) | 2, 3 |
    | ``foe_to_box_m`` | the foe's front to the box (the pedestrian: to the band) | 2, 3 |
    | ``foe_to_clear_m`` | what the foe still goes until its rear leaves the box (≤ 0: cleared) | 2, 3 |
    | ``foe_speed`` | the foe's speed (the car ahead's) | 2, 3, lead |
    | ``visible`` | whether the ego's sensor sees the foe (every kind with a sensor that is not ideal) | 3 |
    | ``world`` | a sensor that is not ideal: the true ``gap_m``, ``distance_m``, ``ttc_s``, box keys, ``foe_speed`` | all |
    | ``actuator_pending`` | with a brake dead time: the commands in flight, oldest first | all |
    | ``perception_age_steps``, ``perception_travel_m`` | with latency: the picture's age, the ego's travel since | all |
    | ``phantom`` | a person may be hidden behind the parked car (it is there and the person not yet seen) | 3 |
    | ``phantom_gap_m``, ``phantom_ego_to_clear_m`` | ego to the box around the phantom, and past it (inf: no car) | 3 |
    | ``phantom_to_box_m``, ``phantom_to_clear_m`` | phantom to the band the ego sweeps, across it (inf: no car) | 3 |
    | ``phantom_speed`` | the phantom's walking speed: the scenario's highest (0: no parked car) | 3 |
    | ``contact_gap_m`` … ``contact_foe_to_clear_m`` | ``collision_at="contact"``: the four box keys to the bodies | 2, 3 |

    The safety filter (:mod:`abts.control.shield`) reads its state from these keys, and
    refuses an ``info`` that lacks one.

    ## Arguments
    ``net``: a SUMO network file (``.net.xml`` or ``.net.xml.gz``; default: the scenario's
    network in ``sumo_nets/``, named by the registered id's ``default_name``).  On a network
    abts did not make, every junction approach that fits the scenario is a site
    (:mod:`abts.world.sites`), each episode draws one, and a case names its site
    (``junction, ego_from, ego_to`` and, at the intersection, ``foe_from, foe_to``);
    ``junctions`` restricts the sites to these junction ids.  ``scenario``: its scenario file
    (default: the one the network records; ``scenarios/intersection.toml`` on any other
    network); ``sumo_seed``: SUMO's ``--seed``; ``reward``: reward weights to override, e.g.
    ``{"brake_effort": 0.2, "jerk": 1.0}`` (the tuned preset's); ``fast_case_share``: the
    share of sampled cases whose ego speed comes from the top quarter of its range (a
    training option, :func:`abts.envs.cases.sample_training_case`; 0: uniform);
    ``observe_friction``: append the road's μ to the observation; ``observation``: its layout,
    ``paper`` or ``invariant`` (above); ``friction``: (low, high), sampled cases draw μ from it instead of the
    scenario file's range; ``sensor``: a preset's name (``ideal``, ``production``: :mod:`abts.world.sensor`)
    replacing the scenario file's ``[sensor]`` and ``[actuator]``; ``zone``: judge the intersection's collision
    on ``box`` or ``conflict`` instead of the scenario file's (:mod:`abts.world.conflict`); ``collision_at``:
    ``contact`` judges a collision where the bodies touch instead of within the safety distance (the scenario file's
    ``[episode] collision_at``); ``gui``: run in sumo-gui,
    drawn live, ``gui_delay_ms`` of wall time per simulated second (1000: real time; no FCD
    recording then).

    ## Version History
    * v0: initial release.
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        net: str | Path | None = None,
        scenario: str | Path | None = None,
        default_name: str | None = None,
        sumo_seed: int = 0,
        reward: dict | None = None,
        fast_case_share: float = 0.0,
        gui: bool = False,
        gui_delay_ms: float = REAL_TIME_DELAY_MS,
        junctions=None,
        observe_friction: bool = False,
        zone: str | None = None,
        observation: str = PAPER,
        friction: tuple[float, float] | None = None,
        sensor: str | None = None,
        collision_at: str | None = None,
    ):
        if net is None:
            if default_name is None:
                raise ValueError("AbtsEnv needs net= (a SUMO network file)")
            net = default_net(default_name)
        self.core = ScenarioCore(
            net,
            scenario,
            seed=sumo_seed,
            vectorised=False,
            reward=reward,
            gui=gui,
            gui_delay_ms=gui_delay_ms,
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
        self.observation_space = observation_space(self.scenario, observe_friction, observation)
        self.action_space = ACTION_SPACE
        self.case: Case | None = None
        self._recording = False

    def flush_fcd(self) -> None:
        """Finish the FCD file of the recorded episode (SUMO closes it when the simulation reloads)."""
        if self._recording:
            self.core.stepper.restart(fcd_path=None)
            self._recording = False
            self.case = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = reset_options(options, ("case", "fcd"))
        if options.get("fcd") is not None:
            # SUMO writes FCD from simulation start: a recorded episode gets a fresh simulation.
            self.core.stepper.restart(fcd_path=str(options["fcd"]))
            self._recording = True
        elif self._recording:
            self.flush_fcd()
        self.case = None  # a rejected case leaves no episode to step
        if options.get("case") is not None:
            case = given_case(self.scenario, options["case"], "reset case")
            if case.net is not None and Path(case.net).resolve() != self.core.network.path.resolve():
                raise CaseError(f"reset case: plays on {case.net}, not on this environment's {self.core.network.path}")
        else:
            case = sample_training_case(self.scenario, self.np_random, self.fast_case_share, self.core.sampling_sites)
        result = self.core.step(0.0, {0: case})
        self.case, self._case_dict = case, asdict(case)
        return result.obs[0], step_info(self.core, result) | {"case": dict(self._case_dict)}

    def step(self, action):
        if self.case is None:
            raise RuntimeError("call reset() before step()")
        result = self.core.step(action)
        info = step_info(self.core, result) | {"case": dict(self._case_dict)}
        return result.obs[0], float(result.reward), bool(result.terminated), bool(result.truncated), info

    def close(self):
        self.core.close()
