"""Scenario files (``scenarios/*.toml``) loaded into typed, frozen dataclasses.

A scenario file holds every number the paper gives (Table 1, the reward weights)
and every threshold it leaves open, each as a named field with its unit.  The
loader is strict: an unknown key, a wrong type or an impossible value is a
:class:`ScenarioError` whose message names the file, the section and the key.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from dataclasses import dataclass
from pathlib import Path

from abts.data import scenario_file

KINDS = ("static_obstacle", "stop_sign", "intersection", "pedestrian", "lead_vehicle")
#: Scenario 1 of the paper covers both the stopped car and the stop sign.
STATIC_KINDS = ("static_obstacle", "stop_sign")
#: Kinds judged by the paper's scenario-2 logic: a safety box that both movers must not occupy at once.
BOX_KINDS = ("intersection", "pedestrian")
#: Kinds judged on the gap along the ego's path to what is ahead in its lane: scenario 1's obstacle, or a car ahead
#: that drives at its own speed and may brake (``lead_vehicle``: collision below the safety distance, as scenario 1).
GAP_KINDS = (*STATIC_KINDS, "lead_vehicle")
#: What the intersection's collision is judged on (``[episode] zone``): the paper's box, or the paths' conflict zone.
ZONES = ("box", "conflict")
#: Where a collision is judged (``[episode] collision_at``): within the safety distance (the paper's rule, every
#: scenario file's), or at contact, where the bodies touch (what Euro NCAP measures an impact speed at).
COLLISION_AT = ("safety_distance", "contact")


#: A road friction coefficient above this is a typo, not a road (racing slicks on a dry track reach about 1.5).
MAX_FRICTION = 1.5
#: Dry asphalt's friction coefficient: a scenario's road unless its file says otherwise.
DRY_FRICTION = 0.9


class ScenarioError(ValueError):
    """A scenario file (or a value derived from one) is wrong; the message names it."""


Range = tuple[float, float]


@dataclass(frozen=True)
class Road:
    """Geometry of the generated SUMO network."""

    approach_length_m: float
    """Road from its start to the obstacle (scenario 1) or the stop line."""
    exit_length_m: float
    """Road after the obstacle or the intersection, to drive on."""
    lane_width_m: float = 3.2
    speed_limit_mps: float = 33.33
    """Edge speed in the network; the ego is commanded directly, so this is informative."""


@dataclass(frozen=True)
class CaseRanges:
    """Where sampled initial conditions come from (paper Table 1), SI units."""

    ego_speed: Range
    ttc_s: Range
    """Every sampled case keeps its time to collision in this window (paper: 1.5–5 s)."""
    obstacle_distance: Range | None = None
    """Scenario 1: gap from the ego's front bumper to the obstacle."""
    ego_distance: Range | None = None
    """Scenario 2: ego's front bumper to its stop line."""
    foe_distance: Range | None = None
    """Scenario 2: the crossing car's front bumper to its stop line."""
    foe_speed: Range | None = None
    pedestrian_speed: Range | None = None
    """Pedestrian: walking or running speed (Euro NCAP: 5 km/h adults near side and children, 8 km/h adults far side)."""
    impact_offset: Range | None = None
    """Pedestrian: where on the car's front it would be hit at constant speeds, as a share of the car's width from
    the side it comes from (Euro NCAP: 0.25, 0.5, 0.75)."""
    near_side_share: float | None = None
    """Pedestrian: the share of sampled cases whose pedestrian starts at the near kerb (the ego's right)."""
    occluded_share: float | None = None
    """Pedestrian: the share of near-side sampled cases with a parked car hiding the pedestrian."""
    friction: Range = (DRY_FRICTION, DRY_FRICTION)
    """Road friction coefficient μ (dry asphalt about 0.9, wet 0.5–0.7, snow 0.2–0.4, ice about 0.1)."""
    foe_accel: Range | None = None
    """Intersection: the crossing car's constant acceleration from the start (m/s², below 0 it brakes; it stops at 0
    and drives at most the road's ``speed_limit_mps``), drawn from this range for ``foe_accel_share`` of the sampled
    cases.  None: every foe keeps its speed (and the samples are those of a file without the key)."""
    foe_accel_share: float = 0.0
    """Intersection: the share of sampled cases whose crossing car accelerates or brakes (``foe_accel``)."""
    step_out_share: float = 0.0
    """Pedestrian: the share of sampled cases whose pedestrian stands (at the kerb, or behind the parked car) and steps
    out when the ego's time to the walking line reaches ``step_out_ttc_s``.  0: every pedestrian walks from the start
    (and the samples are those of a file without the key)."""
    step_out_ttc_s: Range | None = None
    """Pedestrian: the range the kerb-start cases' ``step_out_ttc_s`` is drawn from (s)."""
    lead_speed: Range | None = None
    """Lead vehicle: the car ahead's speed at the start (m/s; 0: stopped)."""
    lead_gap: Range | None = None
    """Lead vehicle: the ego's front bumper to the car ahead's rear bumper at the start (m)."""
    lead_decel: Range | None = None
    """Lead vehicle: the deceleration the car ahead brakes at, down to a stop (m/s², ≥ 0; 0: it keeps its speed)."""
    lead_brake_at_s: Range | None = None
    """Lead vehicle: when the car ahead starts braking, from the episode's start (s)."""


@dataclass(frozen=True)
class Vehicle:
    """Longitudinal model of the ego: throttle/brake in [0, 1] to acceleration."""

    length_m: float = 5.0
    width_m: float = 1.8
    mass_kg: float = 1500.0
    max_brake_mps2: float = 8.0
    """Full brake on a dry road (about 0.8 g)."""
    max_drive_mps2: float = 3.5
    """Full throttle at low speed (traction / gearing bound)."""
    drive_power_w: float = 90_000.0
    """Engine power at the wheels: above max_drive·m·v it bounds the drive force."""
    rolling_resistance: float = 0.012
    """Dimensionless rolling-resistance coefficient c_rr."""
    drag_area_m2: float = 0.65
    """Drag coefficient times frontal area, c_d·A."""
    air_density_kgpm3: float = 1.2
    actuator_lag_s: float = 0.0
    """First-order lag between commanded and applied acceleration; 0 disables it."""


@dataclass(frozen=True)
class Episode:
    step_s: float
    history_steps: int
    time_limit_s: float
    safety_distance_m: float
    early_stop_gap_m: float
    stopped_speed_mps: float
    intersection_speed_limit_mps: float | None = None
    restart_grace_s: float | None = None
    zone: str = "box"
    """The intersection: where "both cars in it at once" is a collision.  ``box``, the paper's: the junction's
    area widened by the safety distance on every side; ``conflict``: each path's stretch of the two paths'
    conflict zone (:mod:`abts.world.conflict`), which does not grow with the junction."""
    fall_back_headway_s: float | None = None
    """Lead vehicle: falling back (slower than the car ahead while it moves) with a gap above ``early_stop_gap_m`` +
    this time headway × the car ahead's speed is an early stop; with the car ahead stopped, scenario 1's rule."""
    collision_at: str = "safety_distance"
    """Where a collision is judged.  ``safety_distance``, the paper's: the ego closer than the safety distance to
    the obstacle or the car ahead, or both road users in the (safety-widened) box or conflict zone at once.
    ``contact``: the bodies touch (the gap below 0; both bodies, not lengthened, in each other's corridor; the
    person's body in the band the car's body sweeps), so an ego that stops 1 m short has avoided the collision.
    The controllers keep their safety distance either way; the filter does but for its last tier at contact
    (:class:`abts.control.shield.Shield`), where no escape keeps it."""


@dataclass(frozen=True)
class RewardWeights:
    """The paper's weights (Section 4); ``lambda`` is spelled ``lambda_`` in Python.

    ``brake_effort``, ``jerk``, ``hard_brake`` and ``peak_decel`` are not the paper's: comfort terms for
    its stated aim that the car "apply control smoothly instead of sudden brake/throttle".
    ``progress`` is not the paper's either: a term for its scenario-2 aim that the ego go on
    through the intersection instead of waiting.  All are 0 in the scenario files (the
    paper's reward); training presets set them.
    """

    alpha: float
    beta: float
    eta: float
    lambda_: float
    gamma: float
    mu: float
    delta: float
    brake_effort: float = 0.0
    """Per step −brake_effort·brake², brake in [0, 1]: favours braking early and gently."""
    jerk: float = 0.0
    """Per step −jerk·(Δaction)², the change of the [-1, 1] action since the last step."""
    hard_brake: float = 0.0
    """Per step −hard_brake·excess², excess = brake − comfort_decel_mps2 / max_brake_mps2 where positive:
    only braking harder than a comfortable deceleration costs, so peaks cost and moderate braking does not."""
    hard_brake_need_share: float = 0.0
    """With hard_brake: braking up to this share of the deceleration the situation needs is never hard braking.
    The need is v²/(2·room), the constant deceleration that stops in the room left (scenario 1: to the safety
    distance; scenario 2: to the safety box).  So an emergency stop is not made costly for comfort, while braking
    harder than both comfort and the situation ask still is.  0 (the default): the comfortable deceleration alone."""
    peak_decel: float = 0.0
    """Per step −peak_decel·rise/max_brake_mps2, rise = how far this step's deceleration (m/s², the one the car
    gets: resistances included, as the evaluation's ``peak_decel_mps2`` measures it) exceeds the episode's largest
    so far.  Over an episode the charges sum to −peak_decel·(the episode's peak deceleration)/max_brake_mps2: alone
    and undiscounted, the term makes a stop of constant deceleration the cheapest in a given room (the discount
    charges a later rise a little less); beside the per-step terms it flattens their front-loaded optimum
    (tools/stop_profile.py).  Paid once, where the peak rises: the same peak held for longer costs nothing more
    (brake_effort charges that)."""
    comfort_speed_power: float = 0.0
    """brake_effort and hard_brake are charged per step times (v / comfort_ref_speed_mps)^power, v the ego speed.
    0 (the default): per step.  Charged per unit of time, the cheapest stop in a given distance is front-loaded:
    brake hard while fast, where each second covers the most ground, then a long gentle tail (for ∫a²dt alone the
    best stop is a linear ramp down to zero, peaking at 4/3 of the constant deceleration).  Charged per metre
    (power 1) constant deceleration is the cheapest, but the training discount 0.99 then favours braking late; about
    0.5–0.75 makes the cheapest stop near constant, the lowest peak for the distance (tools/stop_profile.py
    computes it).  At rest nothing is charged."""
    comfort_ref_speed_mps: float = 20.0
    """The speed at which comfort_speed_power leaves the charge as it is: about the middle of the paper's speed range,
    so the comfort weights keep their size."""
    progress: float = 0.0
    """Scenario 2 only, per step +progress·min(v_ego, limit)/limit once the crossing car has left the safety box
    (limit: the intersection's speed limit): after the crossing car has passed, driving on pays, so the ego resumes
    instead of idling, and slowing down more than it must costs it later.  Before that nothing is paid, so the term
    never urges the ego to cross first.  0 in scenario 1, where the task is to stop."""
    comfort_decel_mps2: float = 3.4
    """The comfortable deceleration of hard_brake: 3.4 m/s², the rate AASHTO's stopping sight distance assumes
    (most drivers stay below it when stopping for an unexpected object in the road)."""


@dataclass(frozen=True)
class Street:
    """The pedestrian scenario's street across the ego's lane (metres; the ego's lane width is [road] lane_width_m).

    From the ego's right: its own lane, a parking lane, the near sidewalk, and a footpath that meets it at the
    crossing point; to its left: the oncoming lane, the far sidewalk and the far footpath.  The pedestrian starts
    on a footpath and walks straight across.
    """

    sidewalk_width_m: float = 2.0
    parking_lane_width_m: float = 2.2
    """The parked car (``occluded`` cases) stands in the middle of it."""
    footpath_length_m: float = 20.0
    """Each footpath, from the sidewalk outwards: the farthest a pedestrian can start from the kerb."""
    pedestrian_width_m: float = 0.5
    """Across the walking direction (shoulders)."""
    pedestrian_depth_m: float = 0.3
    """Along the walking direction."""
    parked_gap_m: float = 1.0
    """The parked car's front bumper stops this short of the pedestrian's body (Euro NCAP's obstructed child: 1 m)."""
    sensor_range_m: float = 150.0
    """The ego's sensor sees a pedestrian within this range and line of sight; "nothing seen" reads as an object this
    far straight ahead moving with the ego."""


@dataclass(frozen=True)
class Sensor:
    """What the ego's perception sees (``[sensor]``; :mod:`abts.world.sensor` holds the named presets).

    The defaults are the ``ideal`` sensor: no latency, unlimited range, all around, no loss at night; a scenario file
    without the table has it, and plays as before to the last digit."""

    name: str = "ideal"
    latency_s: float = 0.0
    """Perception latency: what is seen at step t is the reading of step t − round(latency_s / step_s) (≥ 0)."""
    range_m: float = math.inf
    """Detection range by day, from the ego's front bumper (> 0; inf: unlimited)."""
    fov_deg: float = 360.0
    """Horizontal field of view, the full angle about the ego's heading, in (0, 360]."""
    night_range_m: float = math.inf
    """Detection range at night (a case's ``night``), > 0 and ≤ ``range_m``."""

    @property
    def is_ideal(self) -> bool:
        return self.latency_s == 0.0 and self.range_m == math.inf and self.fov_deg >= 360.0 and self.night_range_m == math.inf


@dataclass(frozen=True)
class Actuator:
    """How the brake turns a command into deceleration (``[actuator]``), beyond ``[vehicle] actuator_lag_s``.

    The defaults are the ``ideal`` actuator: the command acts within the step, at any rate of build-up."""

    dead_time_s: float = 0.0
    """From a command to its onset at the wheels (≥ 0): a delay line of the commands, round(dead_time_s / step_s) steps."""
    brake_jerk_mps3: float = math.inf
    """The brake's build-up: the largest rise of deceleration per second (> 0; inf: ideal).  Release is not limited."""

    @property
    def is_ideal(self) -> bool:
        return self.dead_time_s == 0.0 and self.brake_jerk_mps3 == math.inf


#: Sensor and actuator keys that may be infinite (``inf`` in TOML, or the string "inf"): the ideal's.
_MAY_BE_INFINITE = frozenset({"range_m", "night_range_m", "brake_jerk_mps3"})


@dataclass(frozen=True)
class Scenario:
    name: str
    kind: str
    road: Road
    cases: CaseRanges
    vehicle: Vehicle
    episode: Episode
    reward: RewardWeights
    path: Path | None = None
    street: Street | None = None
    """The pedestrian kind's street (its ``[street]`` table); None for the other kinds."""
    sensor: Sensor = Sensor()
    """What the observation, the rule baselines and the filter see through (``[sensor]``; absent: ideal)."""
    actuator: Actuator = Actuator()
    """The brake's dead time and build-up (``[actuator]``; absent: ideal)."""

    @property
    def is_static(self) -> bool:
        return self.kind in STATIC_KINDS

    @property
    def follows_lead(self) -> bool:
        """A car ahead in the ego's lane that moves (the ``lead_vehicle`` kind)."""
        return self.kind == "lead_vehicle"

    @property
    def on_gap(self) -> bool:
        """Judged on the gap along the ego's path to what is ahead (scenario 1, the lead vehicle): :data:`GAP_KINDS`."""
        return self.kind in GAP_KINDS

    @property
    def has_box(self) -> bool:
        """Judged by scenario 2's safety box (the intersection, and the pedestrian's crossing)."""
        return self.kind in BOX_KINDS

    @property
    def max_steps(self) -> int:
        return int(round(self.episode.time_limit_s / self.episode.step_s))


_SECTIONS = {"road": Road, "cases": CaseRanges, "vehicle": Vehicle, "episode": Episode, "reward": RewardWeights}
#: Tables every kind may carry, each with defaults for every key (absent: the ideal sensor and brake).
_OPTIONAL_SECTIONS = {"sensor": Sensor, "actuator": Actuator}
_TOML_NAME = {"lambda_": "lambda"}


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file (a path, or one of abts's own by name); raise :class:`ScenarioError`."""
    path = scenario_file(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ScenarioError(f"{path}: scenario file not found") from None
    except OSError as err:
        raise ScenarioError(f"{path}: cannot read scenario file ({err.strerror})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ScenarioError(f"{path}: not valid TOML ({err})") from None
    return scenario_from_dict(data, source=path)


def with_reward(scenario: Scenario, overrides: dict | None) -> Scenario:
    """The scenario with some reward weights replaced (e.g. the tuned preset's comfort terms)."""
    if not overrides:
        return scenario
    table = {_TOML_NAME.get(f.name, f.name): getattr(scenario.reward, f.name) for f in dataclasses.fields(RewardWeights)}
    for key in overrides:
        if key not in table:
            raise ScenarioError(f"reward override: unknown key '{key}' (expected one of {sorted(table)})")
    reward = _build(RewardWeights, {**table, **overrides}, "reward override:")
    changed = dataclasses.replace(scenario, reward=reward)
    _validate(changed, "reward override")
    return changed


def with_zone(scenario: Scenario, zone: str | None) -> Scenario:
    """The scenario with the intersection's collision judged on ``zone`` (``box`` or ``conflict``; None: unchanged).

    Other kinds have no zone to judge on: they come back unchanged, so one training preset serves every kind."""
    if zone is None or zone == scenario.episode.zone or (scenario.kind != "intersection" and zone in ZONES):
        return scenario
    changed = dataclasses.replace(scenario, episode=dataclasses.replace(scenario.episode, zone=zone))
    _validate(changed, "zone")
    return changed


def with_collision_at(scenario: Scenario, collision_at: str | None) -> Scenario:
    """The scenario with its collisions judged ``collision_at`` (:data:`COLLISION_AT`; None: unchanged)."""
    if collision_at is None or collision_at == scenario.episode.collision_at:
        return scenario
    changed = dataclasses.replace(scenario, episode=dataclasses.replace(scenario.episode, collision_at=collision_at))
    _validate(changed, "collision_at")
    return changed


def scenario_from_dict(data: dict, source: Path | str = "<scenario>") -> Scenario:
    where = str(source)
    known = {"name", "kind", "street", *_SECTIONS, *_OPTIONAL_SECTIONS}
    for key in data:
        if key not in known:
            raise ScenarioError(f"{where}: unknown key '{key}' (expected one of {sorted(known)})")
    for key in ("name", "kind"):
        if not isinstance(data.get(key), str):
            raise ScenarioError(f"{where}: '{key}' must be given as a string")
    if data["kind"] not in KINDS:
        raise ScenarioError(f"{where}: kind '{data['kind']}' is not one of {list(KINDS)}")
    sections = {}
    for section, cls in _SECTIONS.items():
        table = data.get(section, {})
        if not isinstance(table, dict):
            raise ScenarioError(f"{where}: [{section}] must be a table")
        sections[section] = _build(cls, table, f"{where}: [{section}]")
    for section, cls in _OPTIONAL_SECTIONS.items():
        table = data.get(section, {})
        if not isinstance(table, dict):
            raise ScenarioError(f"{where}: [{section}] must be a table")
        sections[section] = _build(cls, table, f"{where}: [{section}]")
    if data["kind"] == "pedestrian":
        table = data.get("street", {})
        if not isinstance(table, dict):
            raise ScenarioError(f"{where}: [street] must be a table")
        sections["street"] = _build(Street, table, f"{where}: [street]")
    elif "street" in data:
        raise ScenarioError(f"{where}: [street] applies to kind 'pedestrian' only, not '{data['kind']}'")
    scenario = Scenario(name=data["name"], kind=data["kind"], path=Path(source) if source else None, **sections)
    _validate(scenario, where)
    return scenario


def _build(cls, table: dict, where: str):
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    by_toml = {_TOML_NAME.get(name, name): name for name in fields}
    for key in table:
        if key not in by_toml:
            raise ScenarioError(f"{where} unknown key '{key}' (expected one of {sorted(by_toml)})")
    values = {}
    for toml_key, name in by_toml.items():
        field = fields[name]
        if toml_key not in table:
            if field.default is dataclasses.MISSING:
                raise ScenarioError(f"{where} missing key '{toml_key}'")
            continue
        value = table[toml_key]
        if toml_key in _MAY_BE_INFINITE and cls in (Sensor, Actuator) and (value == "inf" or value == math.inf):
            values[name] = math.inf
            continue
        values[name] = _coerce(value, hints[name], f"{where} {toml_key}")
    return cls(**values)


def _coerce(value, hint, where: str):
    optional = typing.get_origin(hint) in (typing.Union, types.UnionType)
    if optional:
        hint = next(arg for arg in typing.get_args(hint) if arg is not type(None))
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ScenarioError(f"{where}: expected a finite number, got {value!r}")
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise ScenarioError(f"{where}: expected a string, got {value!r}")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(f"{where}: expected an integer, got {value!r}")
        return value
    if hint == Range:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            value = [value, value]
        if not (isinstance(value, list) and len(value) == 2):
            raise ScenarioError(f"{where}: expected [low, high] or a single number, got {value!r}")
        low, high = (_coerce(v, float, where) for v in value)
        if low > high:
            raise ScenarioError(f"{where}: low {low} is above high {high}")
        return (low, high)
    raise TypeError(f"unsupported field type {hint}")  # a bug in this module, not in the file


def _validate(s: Scenario, where: str) -> None:
    def fail(section, key, problem):
        raise ScenarioError(f"{where}: [{section}] {key}: {problem}")

    def positive(section, obj, *keys, allow_zero=False):
        for key in keys:
            value = getattr(obj, key)
            if value is None:
                continue
            low = value[0] if isinstance(value, tuple) else value
            if low < 0 or (low == 0 and not allow_zero):
                fail(section, _TOML_NAME.get(key, key), f"must be {'≥ 0' if allow_zero else '> 0'}, got {value}")

    positive("road", s.road, "approach_length_m", "exit_length_m", "lane_width_m", "speed_limit_mps")
    positive(
        "cases",
        s.cases,
        "ego_speed",
        "ttc_s",
        "obstacle_distance",
        "ego_distance",
        "foe_distance",
        "foe_speed",
        "pedestrian_speed",
        "lead_gap",
    )
    positive("cases", s.cases, "lead_speed", "lead_decel", "lead_brake_at_s", allow_zero=True)
    positive("vehicle", s.vehicle, "length_m", "width_m", "mass_kg", "max_brake_mps2", "max_drive_mps2", "drive_power_w")
    positive(
        "vehicle", s.vehicle, "rolling_resistance", "drag_area_m2", "air_density_kgpm3", "actuator_lag_s", allow_zero=True
    )
    positive(
        "episode", s.episode, "step_s", "time_limit_s", "stopped_speed_mps", "early_stop_gap_m", "intersection_speed_limit_mps"
    )
    positive("episode", s.episode, "safety_distance_m", "restart_grace_s", "fall_back_headway_s", allow_zero=True)
    positive("reward", s.reward, *[f.name for f in dataclasses.fields(RewardWeights)], allow_zero=True)
    positive("reward", s.reward, "comfort_ref_speed_mps")  # comfort_speed_power divides by it
    if not 0.0 < s.cases.friction[0] <= s.cases.friction[1] <= MAX_FRICTION:
        fail("cases", "friction", f"must lie in (0, {MAX_FRICTION}], got {list(s.cases.friction)}")
    if s.episode.history_steps < 1:
        fail("episode", "history_steps", f"must be ≥ 1, got {s.episode.history_steps}")
    for key in ("time_limit_s", "restart_grace_s"):
        value = getattr(s.episode, key)
        if value is not None and abs(value / s.episode.step_s - round(value / s.episode.step_s)) > 1e-6:
            fail("episode", key, f"{value} is not a whole number of {s.episode.step_s} s steps")

    _check_case_keys(s, fail)
    check_sensor(s.sensor, s.actuator, fail)
    if s.street is not None:
        positive("street", s.street, *[f.name for f in dataclasses.fields(Street)])
    _check_shares(s, fail)
    _check_step_out(s, fail)
    _check_kind_keys(s, fail)
    _check_room(s, fail)
    _check_ttc_window(s, fail)


def check_sensor(sensor: Sensor, actuator: Actuator, fail) -> None:
    """The ``[sensor]`` and ``[actuator]`` values (``fail(section, key, problem)`` raises)."""
    if not sensor.latency_s >= 0.0:
        fail("sensor", "latency_s", f"must be ≥ 0, got {sensor.latency_s}")
    if not sensor.range_m > 0.0:
        fail("sensor", "range_m", f"must be > 0, got {sensor.range_m}")
    if not 0.0 < sensor.fov_deg <= 360.0:
        fail("sensor", "fov_deg", f"must lie in (0, 360], got {sensor.fov_deg}")
    if not 0.0 < sensor.night_range_m <= sensor.range_m:
        fail("sensor", "night_range_m", f"must lie in (0, range_m = {sensor.range_m}], got {sensor.night_range_m}")
    if not actuator.dead_time_s >= 0.0:
        fail("actuator", "dead_time_s", f"must be ≥ 0, got {actuator.dead_time_s}")
    if not actuator.brake_jerk_mps3 > 0.0:
        fail("actuator", "brake_jerk_mps3", f"must be > 0 (or inf), got {actuator.brake_jerk_mps3}")


def _check_shares(s: Scenario, fail) -> None:
    """Shares and offsets that are fractions."""
    for key in ("near_side_share", "occluded_share"):
        value = getattr(s.cases, key)
        if value is not None and not 0.0 <= value <= 1.0:
            fail("cases", key, f"must lie in [0, 1], got {value}")
    if s.cases.impact_offset is not None and not 0.0 <= s.cases.impact_offset[0] <= s.cases.impact_offset[1] <= 1.0:
        fail("cases", "impact_offset", f"must lie in [0, 1], got {list(s.cases.impact_offset)}")
    if not 0.0 <= s.cases.foe_accel_share <= 1.0:
        fail("cases", "foe_accel_share", f"must lie in [0, 1], got {s.cases.foe_accel_share}")
    if s.kind != "intersection" and (s.cases.foe_accel is not None or s.cases.foe_accel_share):
        fail("cases", "foe_accel", f"applies to kind 'intersection' only (a crossing car), not '{s.kind}'")
    if s.cases.foe_accel_share and s.cases.foe_accel is None:
        fail("cases", "foe_accel_share", "needs a foe_accel range to draw from")
    if s.cases.foe_accel is not None and not -s.vehicle.max_brake_mps2 <= s.cases.foe_accel[0] <= s.cases.foe_accel[1] <= (
        s.vehicle.max_drive_mps2
    ):
        fail(
            "cases",
            "foe_accel",
            f"must lie in [-{s.vehicle.max_brake_mps2}, {s.vehicle.max_drive_mps2}] (a car's brake and drive), "
            f"got {list(s.cases.foe_accel)}",
        )


def _check_step_out(s: Scenario, fail) -> None:
    """The kerb-start keys: the pedestrian kind's only, a share, and a range of positive times inside the episode."""
    share, window = s.cases.step_out_share, s.cases.step_out_ttc_s
    if not 0.0 <= share <= 1.0:
        fail("cases", "step_out_share", f"must lie in [0, 1], got {share}")
    if s.kind != "pedestrian" and (share or window is not None):
        fail("cases", "step_out_ttc_s", f"applies to kind 'pedestrian' only (a person at the kerb), not '{s.kind}'")
    if share and window is None:
        fail("cases", "step_out_share", "needs a step_out_ttc_s range to draw from")
    if window is not None and not 0.0 < window[0] <= window[1] <= s.episode.time_limit_s:
        fail("cases", "step_out_ttc_s", f"must lie in (0, {s.episode.time_limit_s:g}] s, got {list(window)}")


def _check_kind_keys(s: Scenario, fail) -> None:
    """Episode keys one kind requires and another refuses."""
    if s.has_box and s.episode.restart_grace_s is None:
        fail("episode", "restart_grace_s", f"required for kind '{s.kind}'")
    if s.kind == "intersection" and s.episode.intersection_speed_limit_mps is None:
        fail("episode", "intersection_speed_limit_mps", "required for kind 'intersection'")
    if not s.has_box and s.episode.intersection_speed_limit_mps is not None:
        fail("episode", "intersection_speed_limit_mps", f"does not apply to kind '{s.kind}'")
    if s.episode.zone not in ZONES:
        fail("episode", "zone", f"must be one of {list(ZONES)}, got {s.episode.zone!r}")
    if s.episode.collision_at not in COLLISION_AT:
        fail("episode", "collision_at", f"must be one of {list(COLLISION_AT)}, got {s.episode.collision_at!r}")
    if s.follows_lead and s.episode.fall_back_headway_s is None:
        fail("episode", "fall_back_headway_s", f"required for kind '{s.kind}'")
    if not s.follows_lead and s.episode.fall_back_headway_s is not None:
        fail("episode", "fall_back_headway_s", f"applies to kind 'lead_vehicle' only (a car ahead that moves), not '{s.kind}'")
    if s.kind != "intersection" and s.episode.zone != "box":
        fail("episode", "zone", f"applies to kind 'intersection' only (the pedestrian's box is its own body), not '{s.kind}'")


def _check_room(s: Scenario, fail) -> None:
    """The road is long enough for the sampled distances and for a car leaving the junction."""
    distances = {
        key: getattr(s.cases, key)
        for key in ("obstacle_distance", "ego_distance", "foe_distance")
        if getattr(s.cases, key) is not None
    }
    for key, rng in distances.items():
        if rng[0] <= s.episode.safety_distance_m and s.is_static:
            fail("cases", key, f"low end {rng[0]} m is inside the safety distance {s.episode.safety_distance_m} m")
        if rng[1] + 2 * s.vehicle.length_m > s.road.approach_length_m:
            fail("road", "approach_length_m", f"{s.road.approach_length_m} m is too short for {key} up to {rng[1]} m")
    if s.follows_lead:
        _check_lead_room(s, fail)
    if s.episode.early_stop_gap_m <= s.episode.safety_distance_m:
        fail("episode", "early_stop_gap_m", f"must exceed safety_distance_m ({s.episode.safety_distance_m} m)")
    if s.has_box:
        v_max = (
            max(s.cases.ego_speed[1], (s.cases.foe_speed or (0.0, 0.0))[1]) + s.vehicle.max_drive_mps2 * s.episode.time_limit_s
        )
        needed = v_max * s.episode.time_limit_s
        if s.road.exit_length_m < needed:
            fail(
                "road",
                "exit_length_m",
                f"{s.road.exit_length_m} m is too short: a car may cover {needed:.0f} m in the time limit",
            )


def _check_lead_room(s: Scenario, fail) -> None:
    """The lead vehicle's road: room behind the car ahead for the farthest start, and ahead of it for its drive."""
    gap, length = s.cases.lead_gap, s.vehicle.length_m
    if gap[0] <= s.episode.safety_distance_m:
        fail("cases", "lead_gap", f"low end {gap[0]} m is inside the safety distance {s.episode.safety_distance_m} m")
    if gap[1] + 2 * length > s.road.approach_length_m:
        fail("road", "approach_length_m", f"{s.road.approach_length_m} m is too short for lead_gap up to {gap[1]} m")
    needed = s.cases.lead_speed[1] * s.episode.time_limit_s + 2 * length
    if s.road.exit_length_m < needed:
        fail("road", "exit_length_m", f"{s.road.exit_length_m} m is too short: the car ahead may cover {needed:.0f} m")


#: The [cases] ranges each kind samples; every other range must be absent.
CASE_RANGES = {
    "static_obstacle": ("obstacle_distance",),
    "stop_sign": ("obstacle_distance",),
    "intersection": ("ego_distance", "foe_distance", "foe_speed"),
    "pedestrian": ("ego_distance", "pedestrian_speed", "impact_offset", "near_side_share", "occluded_share"),
    "lead_vehicle": ("lead_speed", "lead_gap", "lead_decel", "lead_brake_at_s"),
}


def _check_case_keys(s: Scenario, fail) -> None:
    need = CASE_RANGES[s.kind]
    for key in need:
        if getattr(s.cases, key) is None:
            fail("cases", key, f"required for kind '{s.kind}'")
    for key in {k for keys in CASE_RANGES.values() for k in keys} - set(need):
        if getattr(s.cases, key) is not None:
            fail("cases", key, f"does not apply to kind '{s.kind}'")


def _check_ttc_window(s: Scenario, fail) -> None:
    """The TTC window must admit some case: distance/speed ranges must overlap it (the lead vehicle's depends on the
    car ahead's braking too: its sampler says when it finds none)."""
    if s.follows_lead:
        return
    pairs = (
        [("obstacle_distance", s.cases.obstacle_distance, s.cases.ego_speed)]
        if s.is_static
        else [("ego_distance", s.cases.ego_distance, s.cases.ego_speed)]
    )
    if s.kind == "intersection":
        pairs.append(("foe_distance", s.cases.foe_distance, s.cases.foe_speed))
    lo, hi = s.cases.ttc_s
    for key, dist, speed in pairs:
        reach = (dist[0] / speed[1], dist[1] / speed[0])
        if reach[1] < lo or reach[0] > hi:
            fail(
                "cases", "ttc_s", f"window [{lo}, {hi}] s admits no case: {key}/speed spans [{reach[0]:.2f}, {reach[1]:.2f}] s"
            )
