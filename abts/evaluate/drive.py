"""Whole drives in SUMO traffic: the situation that matters most each step, the controllers of each kind, the metrics.

:mod:`abts.world.traffic` gives what the ego meets after every 0.1 s step: the car ahead in its lanes, the foes of
the junctions ahead (libsumo's ``getJunctionFoes``), the next traffic light, the people on crossings its route
passes.  This module turns each into one of the environments' situations, with the environments' own code
(:func:`abts.envs.rules.situation`, :func:`abts.envs.observation.step_features`), picks the one that matters most,
and hands its observation and ``info`` to the policy of that situation's kind, unchanged.

**Situations** (each as the kind's scenario file defines it, its safety distance included):

* the car ahead → ``lead_vehicle``: the gap along the lane to its rear bumper, its speed;
* a junction foe → ``intersection``: the conflict area SUMO computes for the two links (``getJunctionFoes``: each
  one's distance to its entry and exit), each car's stretch widened by the safety distance at both ends and
  lengthened by its body, as the environments' ``conflict`` zone;
* a person on a crossing → ``pedestrian``: the ego's stretch is the crossing's walking line ± the safety distance
  and the person's half length; the person's is the band the ego's body sweeps across it, ± the safety distance;
* a red light (or an amber one the ego can stop for at 4 m/s²) → ``stop_sign``: the stop line;
* nothing of these → free road: the ``lead_vehicle`` kind with nothing seen (the paper's "nothing" reading, every
  zone distance at the cap), so that the controllers drive at the lane's speed limit.

**Which foes count.**  A junction foe that must yield to the ego (SUMO's right of way) counts only once it can no
longer stop before the conflict area at :data:`FOE_COMFORT_DECEL_MPS2` (it is not yielding), or is in it.  A foe more
than :data:`FOE_HORIZON_S` from its stretch at its speed does not count yet (no driver waits for a car that far off;
without it a stopped ego waits for every car in 150 m).  A foe past its stretch, or a stretch the ego has left, does
not count.  The car ahead always counts; a junction foe that is also the car ahead is the car ahead.

**Which matters most.**  The lowest time to conflict, the environments' ``ttc_s`` (the car ahead: until the gap falls
below the safety distance at present speeds; a junction or a crossing: the start of both stretches' overlap at
present speeds; a red light: until the safety distance before the line).  When none is on course (every ``ttc_s``
infinite, e.g. the ego stopped), the one the ego reaches first along its path.

**A change of situation** (another kind, another car or person, another light, or another speed limit) is a new
episode: the history is filled with the new situation's first reading (as a reset does), the kind's controller is
reset with the lane's speed limit as the speed it wants (the rule baselines' "case speed"), and a filter forgets its
state.  The actuator's state carries on (it is the car's).

**Policies.**  ``sumo`` is the ego as an ordinary SUMO vehicle (its own car-following and junction model, no
controller).  Any other spec is built per kind by the evaluation's own :func:`abts.evaluate.runner.make_policy`:
built-ins (``idm``, ``ttc-aeb`` …) with the kind's scenario; ``pretrained`` is the shipped ``policies/<kind>.pt`` of
the situation's kind (the stop line's is ``stop_sign.pt``, free road's ``lead_vehicle.pt``); ``unified`` the one
``policies/unified.pt`` for every kind; a file one policy for every kind; ``+shield`` puts each kind's controller
behind that kind's filter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from types import SimpleNamespace

import numpy as np

from abts import data
from abts.control.geometry import box_view
from abts.envs import rules
from abts.envs.observation import RANGE_M, RICHEST, features_per_step, step_features
from abts.world.scenario import Scenario, load_scenario
from abts.world.traffic import EGO_LENGTH_M, EGO_WIDTH_M, PERSON_LENGTH_M, STEP_S, Step, TrafficSim, Trip
from abts.world.vehicle import LongitudinalModel, action_for_acceleration
from abts.xp import scalar

KINDS = ("lead_vehicle", "intersection", "pedestrian", "stop_sign")
"""The situation kinds a drive meets, each played by its shipped scenario file."""
FREE = "free"
FOE_COMFORT_DECEL_MPS2 = 3.0
FOE_HORIZON_S = 6.0
AMBER_DECEL_MPS2 = 4.0
STOPPED_MPS, MOVING_MPS = 0.5, 1.0
LIMITER_GAIN_PER_S = 1.0
HARD_BRAKE_MPS2 = 4.0
"""A hard brake: a deceleration beyond 4 m/s² (0.4 g) begins."""
TIME_LIMIT_FACTOR_S_PER_M = 0.3
"""A trip ends unfinished after max(300 s, 0.3 s per metre) (3.3 m/s on average)."""
LEADERBOARD_PENALTY = {"pedestrian": 0.50, "vehicle": 0.60, "static": 0.65, "red_light": 0.70}
"""The CARLA Leaderboard's infraction coefficients (collision with a pedestrian, a vehicle, a static object; a red
light run): each infraction multiplies the route's penalty by its coefficient."""


def scenarios() -> dict[str, Scenario]:
    return {kind: load_scenario(data.scenario_file(kind)) for kind in KINDS}


def time_limit_s(trip: Trip) -> float:
    return max(300.0, TIME_LIMIT_FACTOR_S_PER_M * trip.length_m)


@dataclass
class Choice:
    """One candidate situation: its kind, what it is about (``key``), the environments' geometry and readings."""

    kind: str
    key: str
    sit: rules.Situation
    readings: SimpleNamespace
    ego_near_m: float

    @property
    def ttc_s(self) -> float:
        return float(self.sit.ttc_s)


def _readings(ego, foe_pose, foe_route_m: float) -> SimpleNamespace:
    return SimpleNamespace(
        ego_x=ego.x, ego_y=ego.y, ego_speed=ego.speed, ego_heading=ego.heading,
        foe_x=foe_pose.x, foe_y=foe_pose.y, foe_speed=foe_pose.speed, foe_heading=foe_pose.heading,
        sumo_collision=False, ego_route_m=0.0, foe_route_m=foe_route_m, path_end=False,
    )  # fmt: skip


def _box_choice(kind: str, key: str, scen: Scenario, ego, pose, ego_in, ego_out, foe_in, foe_out) -> Choice | None:
    """A junction's or a crossing's stretches (front-bumper distances along each path) as the environments' box."""
    s = scen.episode.safety_distance_m
    box = rules.BoxCoordinates(ego_in - s, ego_out + s, ego_in, ego_out, foe_in - s, foe_out + s)
    r = _readings(ego, pose, 0.0)
    crossing = SimpleNamespace(kind="intersection", follows_lead=False, is_static=False, episode=scen.episode)
    sit = rules.situation(crossing, r, box, scalar)
    if sit.ego_to_clear_m <= 0.0 or sit.foe_to_clear_m <= 0.0:
        return None  # one of them is past the other's stretch
    return Choice(kind, key, sit, r, float(sit.gap_m))


def _walker_choice(w, scen: Scenario, ego) -> Choice | None:
    """A person on a crossing: the ego's stretch is the walking line ± the crossing's half width and the person's half
    length (the box is these ± the safety distance); the person's, the band the ego's body sweeps."""
    half = w.crossing_width_m / 2.0 + PERSON_LENGTH_M / 2.0
    band = EGO_WIDTH_M / 2.0
    ego_in, ego_out = w.ego_to_line_m - half, w.ego_to_line_m + half + EGO_LENGTH_M
    foe_in, foe_out = w.to_band_m - band, w.to_band_m + band + PERSON_LENGTH_M
    return _box_choice("pedestrian", f"person:{w.id}", scen, ego, w.pose, ego_in, ego_out, foe_in, foe_out)


def candidates(step: Step, scen: dict[str, Scenario]) -> list[Choice]:
    """Every situation that counts this step (the module's rules)."""
    ego, out = step.ego, []
    if step.ahead is not None:
        r = _readings(ego, step.ahead.pose, step.ahead.gap_m)
        sit = rules.lead_situation(scen["lead_vehicle"], r, scalar)
        out.append(Choice("lead_vehicle", f"car:{step.ahead.id}", sit, r, step.ahead.gap_m))
    ahead = step.ahead.id if step.ahead is not None else None
    for c in step.conflicts:
        if c.id == ahead:
            continue
        foe = c.pose.speed
        inside = c.foe_dist_m <= 0.0 < c.foe_exit_m + c.foe_length_m
        if c.foe_yields and not inside and foe * foe / (2 * FOE_COMFORT_DECEL_MPS2) < c.foe_dist_m:
            continue  # it can still stop for the ego: it is yielding
        if not inside and (foe <= 0.0 or c.foe_dist_m / foe > FOE_HORIZON_S):
            continue
        choice = _box_choice("intersection", f"car:{c.id}", scen["intersection"], ego, c.pose, c.ego_dist_m,
                             c.ego_exit_m + EGO_LENGTH_M, c.foe_dist_m, c.foe_exit_m + c.foe_length_m)  # fmt: skip
        if choice is not None:
            out.append(choice)
    for w in step.walkers:
        choice = _walker_choice(w, scen["pedestrian"], ego)
        if choice is not None:
            out.append(choice)
    light = step.light
    if light is not None and light.state in "rRyYu":
        amber = light.state in "yYu"
        if not amber or light.distance_m > ego.speed * ego.speed / (2 * AMBER_DECEL_MPS2):
            r = _readings(ego, light.pose, light.distance_m)
            sit = rules.situation(scen["stop_sign"], r, None, scalar)
            out.append(Choice("stop_sign", f"light:{light.id}", sit, r, light.distance_m))
    return out


def pick(choices: list[Choice]) -> Choice | None:
    """The situation that matters most: the lowest time to conflict; with none on course, the nearest."""
    if not choices:
        return None
    on_course = [c for c in choices if math.isfinite(c.ttc_s)]
    if on_course:
        return min(on_course, key=lambda c: (c.ttc_s, c.ego_near_m))
    return min(choices, key=lambda c: c.ego_near_m)


def free_road(step: Step, scen: Scenario) -> Choice:
    """Nothing ahead: the car-ahead kind with nothing seen, 1 km ahead at the ego's speed."""
    ego = step.ego
    far = SimpleNamespace(x=ego.x + 1000.0 * math.cos(ego.heading), y=ego.y + 1000.0 * math.sin(ego.heading),
                          heading=ego.heading, speed=ego.speed)  # fmt: skip
    r = _readings(ego, far, 1000.0)
    sit = rules.lead_situation(scen, r, scalar)
    sit.visible = False
    return Choice(FREE, FREE, sit, r, math.inf)


def info_of(choice: Choice, scen: Scenario, model: LongitudinalModel) -> dict:
    """The step's ``info`` as the environment of the choice's kind gives it (the keys the controllers and filters
    read)."""
    sit, r = choice.sit, choice.readings
    info = {
        "gap_m": float(sit.gap_m),
        "distance_m": float(sit.distance_m),
        "ego_speed": float(r.ego_speed),
        "ttc_s": float(sit.ttc_s),
        "friction": float(model.friction),
        "actuator_mps2": float(model.applied_mps2),
        "sumo_collision": False,
    }
    if scen.follows_lead:
        info["foe_speed"] = float(r.foe_speed)
        if choice.kind == FREE:
            info["visible"] = False
    elif not scen.is_static:
        info |= {"ego_to_clear_m": float(sit.ego_to_clear_m), "foe_to_box_m": float(sit.foe_to_box_m),
                 "foe_to_clear_m": float(sit.foe_to_clear_m), "foe_speed": float(r.foe_speed)}  # fmt: skip
    if scen.kind == "pedestrian":
        info |= {"visible": True, "phantom": False, "phantom_gap_m": math.inf, "phantom_ego_to_clear_m": math.inf,
                 "phantom_to_box_m": math.inf, "phantom_to_clear_m": math.inf, "phantom_speed": 0.0}  # fmt: skip
    return info


def scenario_of(kind: str, scen: dict[str, Scenario]) -> Scenario:
    return scen["lead_vehicle" if kind == FREE else kind]


class History:
    """The observation history of the current situation, as the environments keep it (the richest layout)."""

    def __init__(self, steps: int):
        self.steps = steps
        self.features = features_per_step(RICHEST)
        self.buffer = np.zeros((steps, self.features), np.float32)

    def push(self, choice: Choice, scen: Scenario, fresh: bool) -> np.ndarray:
        reading = step_features(scen, choice.sit, choice.readings, None, scalar)
        self.buffer[:-1] = self.buffer[1:]
        self.buffer[-1] = reading
        if not choice.sit.visible:
            self.buffer[-1, :4] = (RANGE_M, 0.0, 0.0, 0.0)
        if fresh:
            self.buffer[:] = self.buffer[-1]
        return self.buffer.reshape(-1).copy()


def policy_source(spec: str, kind: str) -> str:
    """What :func:`abts.evaluate.runner.make_policy` builds for ``spec`` in a situation of ``kind``."""
    from abts.control.wrappers import split_filter

    base, wrapper = split_filter(spec)
    suffix = "" if wrapper is None else f"+{wrapper}"
    kind = "lead_vehicle" if kind == FREE else kind
    if base == "pretrained":
        return f"{data.policy_file(kind)}{suffix}"
    if base == "unified":
        return f"{data.policy_file('unified')}{suffix}"
    return spec


class Driver:
    """A policy spec as one controller per situation kind."""

    def __init__(self, spec: str, scen: dict[str, Scenario]):
        from abts.evaluate.runner import make_policy

        self.spec, self.scen = spec, scen
        self.controllers = {kind: make_policy(policy_source(spec, kind), scen[kind]) for kind in KINDS}

    def controller(self, kind: str):
        return self.controllers["lead_vehicle" if kind == FREE else kind]


@dataclass
class TripResult:
    """One trip of one policy: what trips.csv holds."""

    trip: int
    policy: str
    route_m: float
    length_m: float = 0.0
    time_s: float = 0.0
    completed: bool = False
    collisions: int = 0
    collisions_at_fault: int = 0
    collisions_pedestrian: int = 0
    collisions_vehicle: int = 0
    red_lights: int = 0
    stops: int = 0
    jerk_rms_mps3: float = 0.0
    hard_brakes: int = 0
    teleports: int = 0
    conflicts: dict = field(default_factory=dict)
    """kind → [met, of them with a collision, of them with a stop]."""
    shield_rate: float = 0.0

    @property
    def route_completion(self) -> float:
        return min(1.0, self.length_m / self.route_m) if self.route_m > 0 else 0.0

    def infractions(self) -> list[str]:
        return (
            ["pedestrian"] * self.collisions_pedestrian
            + ["vehicle"] * self.collisions_vehicle
            + (["red_light"] * self.red_lights)
        )

    @property
    def driving_score(self) -> float:
        return driving_score(self.route_completion, self.infractions())


def infraction_penalty(infractions: list[str]) -> float:
    """The Leaderboard's infraction penalty: the product of each infraction's coefficient (1 without any)."""
    penalty = 1.0
    for name in infractions:
        penalty *= LEADERBOARD_PENALTY[name]
    return penalty


def driving_score(route_completion: float, infractions: list[str]) -> float:
    """The Leaderboard's driving score of one route, in %: route completion (%) × infraction penalty."""
    return 100.0 * route_completion * infraction_penalty(infractions)


def governed(action: float, speed_mps: float, limit_mps: float, scen: Scenario) -> float:
    """The action, capped by a speed limiter at the lane's limit (the EU's Intelligent Speed Assistance): at most the
    throttle that closes the gap to the limit at :data:`LIMITER_GAIN_PER_S` (it never brakes, it takes throttle
    away)."""
    accel = min(scen.vehicle.max_drive_mps2, LIMITER_GAIN_PER_S * (limit_mps - speed_mps))
    return min(action, max(0.0, action_for_acceleration(scen.vehicle, accel, speed_mps)))


class _Events:
    """Collisions and conflict-zone entries counted once per partner, red lights once per light."""

    def __init__(self):
        self.partners: dict[str, tuple[str, bool]] = {}
        self.at_fault: set[str] = set()
        self.zone_state: dict[str, bool] = {}
        self.red_runs = 0
        self.last_light = None

    def collide(self, partner: str, kind: str, front: bool) -> None:
        if partner not in self.partners:
            self.partners[partner] = (kind, front)
        if front:
            self.at_fault.add(partner)

    def zones(self, step: Step) -> None:
        """The ego enters a junction's crossing conflict area (SUMO's, no safety margin) while the foe is in it: at
        fault.  A merge's area is left to SUMO's collisions: the foe ahead in it is the car the ego then follows."""
        for c in step.conflicts:
            if c.merging:
                continue
            ego_in = c.ego_dist_m <= 0.0 < c.ego_exit_m + EGO_LENGTH_M
            foe_in = c.foe_dist_m <= 0.0 < c.foe_exit_m + c.foe_length_m
            was = self.zone_state.get(c.id, ego_in)
            if ego_in and not was and foe_in:
                self.collide(c.id, "vehicle", True)
            self.zone_state[c.id] = ego_in

    def lights(self, step: Step) -> None:
        light = step.light
        if step.teleported:  # a teleport skips the light: no run
            self.last_light = None
        last = self.last_light
        if last is not None and (light is None or light.id != last.id) and last.state in "rR" and last.distance_m < 10.0:
            self.red_runs += 1
        self.last_light = light


class _Control:
    """A policy's controllers in one trip: each step's situation in, the governed action out."""

    def __init__(self, spec: str, scen: dict[str, Scenario]):
        self.driver, self.scen = Driver(spec, scen), scen
        self.model = LongitudinalModel(scen["lead_vehicle"].vehicle, STEP_S, scalar)
        self.history = History(scen["lead_vehicle"].episode.history_steps)
        self.action, self.steps, self.overrides = 0.0, 0, 0

    def act(self, choice: Choice, step: Step, fresh: bool) -> None:
        kind_scen = scenario_of(choice.kind, self.scen)
        info = info_of(choice, kind_scen, self.model)
        obs = self.history.push(choice, kind_scen, fresh)
        controller = self.driver.controller(choice.kind)
        if fresh:
            controller.reset(SimpleNamespace(ego_speed=max(step.lane_speed_mps, 1.0)), info)
        before = getattr(controller, "overrides", 0)
        action = float(controller.act(obs, info, box_view(info)))
        self.action = governed(action, step.ego.speed, step.lane_speed_mps, kind_scen)
        self.overrides += getattr(controller, "overrides", 0) - before
        self.steps += 1

    def acceleration_mps2(self, speed_mps: float) -> float:
        return self.model.acceleration_mps2(self.action, speed_mps)


class _Tally:
    """What a trip's steps add up to: stops, accelerations, the situations met, collisions and lights."""

    def __init__(self):
        self.events = _Events()
        self.accels: list[float] = []
        self.met: dict[str, set] = {}
        self.stopped, self.stops, self.teleports = True, 0, 0
        self.current = None

    def record(self, step: Step, accel: float) -> None:
        self.accels.append(accel)
        for partner, kind, front, _ in step.collisions:
            self.events.collide(partner, "pedestrian" if kind == "person" else "vehicle", front)
        self.events.zones(step)
        self.events.lights(step)
        self.teleports += step.teleported
        speed = step.ego.speed
        if self.stopped and speed > MOVING_MPS:
            self.stopped = False
        elif not self.stopped and speed < STOPPED_MPS:
            self.stopped, self.stops = True, self.stops + 1

    def situation(self, choice: Choice, step: Step) -> bool:
        """Whether ``choice`` is a new situation (a new episode for the controllers)."""
        key = (choice.kind, choice.key, round(step.lane_speed_mps, 2))
        fresh = key != self.current
        if fresh and choice.kind != FREE:
            self.met.setdefault(choice.kind, set()).add(choice.key)
        self.current = key
        return fresh

    def finish(self, result: TripResult) -> None:
        accels = np.asarray(self.accels, float)
        jerk = np.diff(accels) / STEP_S
        result.jerk_rms_mps3 = float(np.sqrt(np.mean(jerk * jerk))) if jerk.size else 0.0
        decel = accels < -HARD_BRAKE_MPS2
        result.hard_brakes = int(np.sum(decel[1:] & ~decel[:-1]) + decel[0]) if decel.size else 0
        partners = self.events.partners
        result.collisions = len(partners)
        result.collisions_at_fault = len(self.events.at_fault)
        result.collisions_pedestrian = sum(kind == "pedestrian" for kind, _ in partners.values())
        result.collisions_vehicle = sum(kind == "vehicle" for kind, _ in partners.values())
        result.red_lights = self.events.red_runs
        result.stops, result.teleports = self.stops, self.teleports
        crashed = {f"{'person' if k == 'pedestrian' else 'car'}:{p}" for p, (k, _) in partners.items()}
        result.conflicts = {kind: [len(keys), len(keys & crashed)] for kind, keys in self.met.items()}


def drive(sim: TrafficSim, trip: Trip, spec: str, scen: dict[str, Scenario], warmup_s: float) -> TripResult:
    """One trip of one policy in a started simulation: warm-up, the ego's departure, every step until it arrives
    or the time limit."""
    control = _Control(spec, scen) if spec != "sumo" else None
    sim.warm_up(warmup_s)
    sim.add_ego(trip, control is not None)
    result, tally = TripResult(trip.index, spec, trip.length_m), _Tally()
    limit, start, step = time_limit_s(trip), None, None
    while result.time_s < limit:
        if step is not None and control is not None:
            sim.command(control.acceleration_mps2(step.ego.speed))
        sim.advance()
        if not sim.ego_present():
            if step is not None or sim.ego_arrived():
                result.completed = sim.ego_arrived()
                break
            continue
        if step is None:
            sim.place_ego()
        step = sim.read()
        start = step.time_s - STEP_S if start is None else start  # it departed during its first step
        result.length_m, result.time_s = step.odometer_m, step.time_s - start
        tally.record(step, sim.ego_accel())
        choice = pick(candidates(step, scen)) or free_road(step, scen["lead_vehicle"])
        fresh = tally.situation(choice, step)
        if control is not None:
            control.act(choice, step, fresh)
    tally.finish(result)
    result.shield_rate = control.overrides / control.steps if control is not None and control.steps else 0.0
    return result
