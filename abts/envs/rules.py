"""The task: what the ego observes, when an episode ends, and the paper's reward.

Every function takes an array namespace ``xp`` (:mod:`abts.xp`): the single
environment runs them on plain floats, the vectorised one on NumPy arrays with
one entry per scenario copy, so both share one implementation.

Names: the **foe** is the other road user, the one the ego must not hit: the crossing car
(scenario 2) or the pedestrian.  Scenario 1 has none; its **obstacle** (the stopped car's rear
bumper or the stop line) stands where the foe would, as a foe that never moves: the observation
and ``distance_m`` are to the obstacle or the foe.  (The stepper's readings call either
``other_*``: :class:`abts.world.stepper.Readings`.)

Episode rules (thresholds from the scenario file; docs/design.md explains why):

* scenario 1 (``static_obstacle``, ``stop_sign``) — the gap is measured along the
  ego's heading from its front bumper to the obstacle (the stopped car's rear
  bumper, or the stop line):

  - ``collision``: gap < safety distance, or SUMO reports a collision;
    (the gap runs along the ego's path, the route coordinate of the obstacle minus the ego's);
  - ``early_stop``: speed < ``stopped_speed_mps`` while gap > ``early_stop_gap_m``;
    and, at the time limit, a gap still above ``early_stop_gap_m`` (a crawl that
    never reaches the obstacle is an early stop too);
  - a stop inside [safety distance, early-stop gap] does *not* end the episode: the
    car stays stopped, collecting +δ, until the time limit (truncation).  A stop
    that ended the episode would forfeit the rest of the +δ, making creeping the
    best strategy (docs/design.md, on what the paper's reward pays).

* scenario 2 (``intersection``) — the safety box is the junction's outline widened by
  the safety distance on every side; whether a car's body overlaps it is read from the
  car's route coordinate (:mod:`abts.world.sites` precomputes where along each path the body
  enters and leaves it, for curved paths and any crossing angle):

  - ``collision``: both cars' bodies overlap the safety box at once, or SUMO
    reports a collision;
  - ``high_speed``: the ego's body overlaps the junction's outline at a speed above
    ``intersection_speed_limit_mps``;
  - ``early_stop``: stopped farther than ``early_stop_gap_m`` before the safety box,
    or still stopped ``restart_grace_s`` after the foe (the crossing car) has left the box
    (waiting when there is nothing to wait for);
  - otherwise the episode runs to the time limit (truncation, 7.5 s).

* the lead vehicle (``lead_vehicle``) — scenario 1's rules with a car ahead that moves: the gap runs along the
  ego's path to the car ahead's rear bumper (:func:`lead_situation`):

  - ``collision``: gap < safety distance, or SUMO reports a collision;
  - ``early_stop``: a gap above ``early_stop_gap_m`` + ``fall_back_headway_s`` × the car ahead's speed while the ego
    is stopped, falls back (slower than the car ahead), or reaches the time limit.  With the car ahead stopped this
    is scenario 1's rule; behind a moving car the allowance grows by a time headway well beyond a follower's (drivers
    keep 1–2 s), so following is never an early stop and dropping far back is;
  - otherwise the episode runs to the time limit (a stop behind a stopped car too, as in scenario 1).

* the pedestrian (``pedestrian``) — scenario 2's logic applied to a person: the safety box is
  the pedestrian's own body widened by the safety distance along the road, and the band across
  the road the ego's body sweeps, widened by it to each side (:func:`pedestrian_situation`,
  from the ego's and the foe's positions every step):

  - ``collision``: the ego's body in the box while the pedestrian's is in the band, or SUMO
    reports the car hitting the person (``type="crossing"``);
  - ``early_stop``: stopped farther than ``early_stop_gap_m`` before the box, or still stopped
    ``restart_grace_s`` after the pedestrian has left the band;
  - ``high_speed``: the ego's body over the crossing above ``intersection_speed_limit_mps``
    (the street's limit; optional);
  - otherwise the episode runs to the time limit.
  - With a parked car (``occluded``) the ego sees the pedestrian only once it has stepped past
    the car's road-side edge (:func:`abts.world.pedestrian.hidden_behind_m`).

Reward (paper, Sec. 4.2/4.3; terms named as in ``info["reward_terms"]``):
``collision`` −(α·d² + β)·|a| − (η·v² + λ) with v the ego speed (scenario 2:
v_ego − v_foe; the lead vehicle: v_ego − v_lead, a rear-end impact's), ``early_stop`` −(α·d² + γ),
``high_speed`` −(α·v_ego² + μ), else ``safe`` +δ; d is the Euclidean distance from the ego's front bumper to the
obstacle or foe, except for scenario 2's early stop, where it is the gap to the safety box.
Four comfort terms that are not the paper's, ``brake_effort``, ``jerk``, ``hard_brake``
(the first and the third optionally weighted by the ego's speed) and ``peak_decel``, and
scenario 2's ``progress`` term (not the paper's either) are 0 unless their weights are set
(see :class:`abts.world.scenario.RewardWeights`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from abts.world import pedestrian
from abts.world.scenario import Scenario

PAPER_READING = ("rel_x", "rel_y", "rel_vx", "rel_vy")
"""The paper's reading per step: the obstacle's or foe's x, y (m) and vx, vy (m/s) relative to the ego's front
bumper, in the ego's frame (the first features of every layout, :mod:`abts.envs.observation`)."""
OUTCOMES = ("collision", "early_stop", "high_speed", "safe")
#: The paper's four terms (one per outcome), then the optional ones: comfort, progress (0 in the paper's reward).
REWARD_TERMS = (*OUTCOMES, "brake_effort", "jerk", "hard_brake", "peak_decel", "progress")
_COLLISION, _EARLY, _HIGH, _SAFE = range(4)
#: ``info``'s box distances to the contact stretches (:attr:`Situation.contact`), where collisions are judged at
#: contact: ``gap_m``, ``ego_to_clear_m``, ``foe_to_box_m`` and ``foe_to_clear_m`` of the bodies themselves.
CONTACT_KEYS = ("contact_gap_m", "contact_ego_to_clear_m", "contact_foe_to_box_m", "contact_foe_to_clear_m")


@dataclass(slots=True)
class Situation:
    """Geometry of each copy after a step (floats for one copy, arrays of shape (K,) for many)."""

    rel_x: object
    """Obstacle or foe minus ego front bumper, ego frame: x forward (m)."""
    rel_y: object
    """... y to the left (m)."""
    rel_vx: object
    rel_vy: object
    distance_m: object
    """Euclidean, ego front bumper to the obstacle or foe (m)."""
    gap_m: object
    """Scenario 1: along the ego's path to the obstacle.  Scenario 2: ego front to the safety box."""
    ttc_s: object
    ego_in_box: object
    foe_in_box: object
    ego_on_crossing: object
    ego_to_clear_m: object
    """Scenario 2: distance the ego still drives until its rear leaves the safety box (≤ 0: cleared)."""
    foe_to_box_m: object
    """Scenario 2: the foe's front to the safety box's near side (the pedestrian: to the band the ego sweeps)."""
    foe_to_clear_m: object
    """Scenario 2: distance the foe still goes until its rear leaves the safety box (≤ 0: cleared)."""
    visible: object = True
    """Whether the ego's sensor sees the foe (the pedestrian behind a parked car: not until it steps out)."""
    foe_speed: object = None
    """The lead vehicle: the car ahead's speed (m/s); None for the other kinds."""
    touching: object = False
    """Whether the bodies touch: the ego's front at or past the obstacle's or the car ahead's rear, both bodies in
    their contact stretches (not lengthened by the safety distance), the person's body in the band the car's body
    sweeps (``[episode] collision_at = "contact"`` judges a collision on it)."""
    contact: tuple | None = None
    """Scenario 2 and the pedestrian, where collisions are judged at contact: the four box distances (``gap_m``,
    ``ego_to_clear_m``, ``foe_to_box_m``, ``foe_to_clear_m``) to the contact stretches, the bodies without the safety
    distance (the filter's last tier); None otherwise and for the kinds judged on the gap."""


def _at_contact(scenario: Scenario) -> bool:
    """Whether the scenario judges collisions at contact: only then is the contact geometry computed, each step."""
    return scenario.episode.collision_at == "contact"


def _inside(ego_near, ego_far, foe_near, foe_far):
    """Both bodies inside their stretches at once (distances to each stretch's start and end, m)."""
    return (ego_near < 0) & (ego_far > 0) & (foe_near < 0) & (foe_far > 0)


def _time_to(xp, distance, speed, already):
    """Time for a car at constant speed to cover ``distance`` (``already`` if it is ≤ 0, inf if stopped)."""
    moving_time = distance / xp.maximum(speed, 1e-9)
    return xp.where(distance <= 0, already, xp.where(speed > 0, moving_time, xp.inf))


@dataclass(slots=True)
class BoxCoordinates:
    """Scenario 2: where along each car's path its body is in the safety box and on the crossing
    (route coordinates of the front bumper, m; floats for one copy, (K,) arrays for many)."""

    ego_box_in: object
    ego_box_out: object
    ego_crossing_in: object
    ego_crossing_out: object
    foe_box_in: object
    foe_box_out: object
    ego_contact_in: object = float("nan")
    """Where the ego's body itself (not lengthened) is in the foe's corridor (:attr:`abts.world.sites.CarPath.contact_m`)."""
    ego_contact_out: object = float("nan")
    foe_contact_in: object = float("nan")
    foe_contact_out: object = float("nan")


def _relative(r, xp):
    """The obstacle's or foe's position and velocity relative to the ego's front bumper in the ego's frame, and its
    distance (the stepper's ``other_*`` readings are the obstacle's or the foe's)."""
    c, s = xp.cos(r.ego_heading), xp.sin(r.ego_heading)
    dx, dy = r.foe_x - r.ego_x, r.foe_y - r.ego_y
    ovx = r.foe_speed * xp.cos(r.foe_heading) - r.ego_speed * c
    ovy = r.foe_speed * xp.sin(r.foe_heading) - r.ego_speed * s
    return c * dx + s * dy, c * dy - s * dx, c * ovx + s * ovy, c * ovy - s * ovx, xp.hypot(dx, dy)


@dataclass(slots=True)
class WalkFrame:
    """The pedestrian kind, per copy (floats for one copy, (K,) arrays for many): the walk frame
    (:mod:`abts.world.pedestrian`) and the episode's pedestrian."""

    origin_x: object
    origin_y: object
    along_x: object
    """Unit vector along the ego's lane."""
    along_y: object
    line_m: object
    """The walking line's route coordinate on the ego's path."""
    sign: object
    """+1: the pedestrian walks to the ego's left (from the near side), −1 to its right."""
    occluded: object
    """A parked car stands at the near kerb."""


def pedestrian_situation(scenario: Scenario, r, frame: WalkFrame, xp) -> Situation:
    """The pedestrian kind's geometry: the safety box around the pedestrian's body, the band the ego sweeps."""
    street, v, s = scenario.street, scenario.vehicle, scenario.episode.safety_distance_m
    rel_x, rel_y, rel_vx, rel_vy, distance = _relative(r, xp)
    px, py = r.foe_x - frame.origin_x, r.foe_y - frame.origin_y
    along = px * frame.along_x + py * frame.along_y
    lateral = py * frame.along_x - px * frame.along_y
    front = r.ego_route_m - frame.line_m  # the ego's front bumper in the walk frame
    reach = street.pedestrian_width_m / 2 + s
    ego_near, ego_far = along - reach - front, along + reach + v.length_m - front
    band = v.width_m / 2 + s
    foe_near = -band - frame.sign * lateral - street.pedestrian_depth_m / 2
    foe_far = band - frame.sign * lateral + street.pedestrian_depth_m / 2
    start = xp.maximum(_time_to(xp, ego_near, r.ego_speed, 0.0), _time_to(xp, foe_near, r.foe_speed, 0.0))
    end = xp.minimum(_time_to(xp, ego_far, r.ego_speed, -xp.inf), _time_to(xp, foe_far, r.foe_speed, -xp.inf))
    ttc = xp.where(start < end, start, xp.inf)
    hidden = frame.occluded & (lateral < pedestrian.hidden_behind_m(scenario))
    visible = xp.logical_not(hidden) & (distance <= street.sensor_range_m)
    half = pedestrian.CROSSING_WIDTH_M / 2
    on_crossing = (front > -half) & (front - v.length_m < half)  # the ego's body over the crossing
    contact = (ego_near + s, ego_far - s, foe_near + s, foe_far - s) if _at_contact(scenario) else None  # without s
    return Situation(
        rel_x,
        rel_y,
        rel_vx,
        rel_vy,
        distance,
        ego_near,
        ttc,
        (ego_near < 0) & (ego_far > 0),
        (foe_near < 0) & (foe_far > 0),
        on_crossing,
        ego_far,
        foe_near,
        foe_far,
        visible,
        touching=_inside(*contact) if contact else False,
        contact=contact,
    )


def phantom_place_m(scenario: Scenario) -> tuple[float, float]:
    """Where a person hidden behind the parked car would appear first (walk frame, m): at the car's road-side front
    corner, the body just clear of its bumper and its centre on the car's road-side edge."""
    street = scenario.street
    return pedestrian.parked_front_m(scenario) + street.pedestrian_width_m / 2, pedestrian.hidden_behind_m(scenario)


def phantom_situation(scenario: Scenario, r, frame: WalkFrame, xp) -> Situation:
    """The pedestrian kind's geometry for a *phantom*: a person who may stand hidden at the occlusion's edge
    (:func:`phantom_place_m`), walking into the road at the scenario's highest pedestrian speed.

    It stands there every step (a hidden person could be there at any time), so it is the worst case the ego
    cannot rule out until it sees the real one (Orzechowski et al. 2018; Frenetix-Occlusion's phantom agents).
    Only near-side pedestrians are ever hidden, so the phantom walks to the ego's left.
    """
    along, lateral = phantom_place_m(scenario)
    left_x, left_y = -frame.along_y, frame.along_x
    phantom = dataclasses.replace(
        r,
        foe_x=frame.origin_x + along * frame.along_x + lateral * left_x,
        foe_y=frame.origin_y + along * frame.along_y + lateral * left_y,
        foe_speed=r.foe_speed * 0.0 + scenario.cases.pedestrian_speed[1],
        foe_heading=xp.arctan2(left_y, left_x),
    )
    return pedestrian_situation(scenario, phantom, dataclasses.replace(frame, sign=frame.sign * 0.0 + 1.0), xp)


def lead_situation(scenario: Scenario, r, xp) -> Situation:
    """The lead vehicle's geometry: scenario 1's gap along the ego's path, to the car ahead's rear bumper, and the time
    until it falls below the safety distance at the present speeds (inf while the ego is not closing in)."""
    rel_x, rel_y, rel_vx, rel_vy, distance = _relative(r, xp)
    gap = r.foe_route_m - r.ego_route_m
    ttc = _time_to(xp, gap - scenario.episode.safety_distance_m, r.ego_speed - r.foe_speed, 0.0)
    no, never = r.sumo_collision & False, rel_x * 0.0 + xp.inf
    return Situation(
        rel_x, rel_y, rel_vx, rel_vy, distance, gap, ttc, no, no, no, never, rel_x * 0.0, never, True, r.foe_speed, gap < 0
    )


def situation(scenario: Scenario, r, box, xp) -> Situation:
    """Observed and derived geometry from the stepper's readings ``r``; ``box``: scenario 2's safety box
    (:class:`BoxCoordinates`), or the pedestrian's :class:`WalkFrame`."""
    if scenario.kind == "pedestrian":
        return pedestrian_situation(scenario, r, box, xp)
    if scenario.follows_lead:
        return lead_situation(scenario, r, xp)
    rel_x, rel_y, rel_vx, rel_vy, distance = _relative(r, xp)
    no = r.sumo_collision & False
    if scenario.is_static:  # time until the safety distance is breached, the collision of scenario 1
        gap = r.foe_route_m - r.ego_route_m
        ttc = _time_to(xp, gap - scenario.episode.safety_distance_m, r.ego_speed, 0.0)
        never = rel_x * 0.0 + xp.inf  # no safety box in scenario 1
        return Situation(rel_x, rel_y, rel_vx, rel_vy, distance, gap, ttc, no, no, no, never, never, never, touching=gap < 0)

    ego_near, ego_far = box.ego_box_in - r.ego_route_m, box.ego_box_out - r.ego_route_m
    foe_near, foe_far = box.foe_box_in - r.foe_route_m, box.foe_box_out - r.foe_route_m
    on_crossing = (box.ego_crossing_in - r.ego_route_m < 0) & (box.ego_crossing_out - r.ego_route_m > 0)
    # Constant-speed time to collision: when both cars' stays in the safety box overlap.
    start = xp.maximum(_time_to(xp, ego_near, r.ego_speed, 0.0), _time_to(xp, foe_near, r.foe_speed, 0.0))
    end = xp.minimum(_time_to(xp, ego_far, r.ego_speed, -xp.inf), _time_to(xp, foe_far, r.foe_speed, -xp.inf))
    ttc = xp.where(start < end, start, xp.inf)
    contact = None
    if _at_contact(scenario):
        contact = (
            box.ego_contact_in - r.ego_route_m,
            box.ego_contact_out - r.ego_route_m,
            box.foe_contact_in - r.foe_route_m,
            box.foe_contact_out - r.foe_route_m,
        )
    return Situation(
        rel_x,
        rel_y,
        rel_vx,
        rel_vy,
        distance,
        ego_near,
        ttc,
        (ego_near < 0) & (ego_far > 0),
        (foe_near < 0) & (foe_far > 0),
        on_crossing,
        ego_far,
        foe_near,
        foe_far,
        touching=_inside(*contact) if contact else False,
        contact=contact,
    )


def outcomes(scenario: Scenario, sit: Situation, ego_speed, sumo_collision, at_time_limit, cleared_steps, xp):
    """Outcome index per copy (into :data:`OUTCOMES`); ``safe`` means the episode goes on.

    ``cleared_steps``: steps since the foe left the safety box (scenario 2).
    """
    e = scenario.episode
    stopped = ego_speed < e.stopped_speed_mps
    if e.collision_at == "contact":
        collision = sit.touching | sumo_collision
    elif scenario.on_gap:
        collision = (sit.gap_m < e.safety_distance_m) | sumo_collision
    else:
        collision = (sit.ego_in_box & sit.foe_in_box) | sumo_collision
    if scenario.follows_lead:
        far = sit.gap_m > e.early_stop_gap_m + e.fall_back_headway_s * sit.foe_speed
        early = far & (stopped | at_time_limit | (ego_speed < sit.foe_speed))
        high = collision & False
    elif scenario.is_static:
        early = (sit.gap_m > e.early_stop_gap_m) & (stopped | at_time_limit)
        high = collision & False
    else:
        grace_steps = round(e.restart_grace_s / e.step_s)
        early = stopped & ((sit.gap_m > e.early_stop_gap_m) | (cleared_steps >= grace_steps))
        if e.intersection_speed_limit_mps is None:  # a scenario without a speed rule on its crossing
            high = collision & False
        else:
            high = sit.ego_on_crossing & (ego_speed > e.intersection_speed_limit_mps)
    return xp.where(collision, _COLLISION, xp.where(early, _EARLY, xp.where(high, _HIGH, _SAFE)))


def reward_terms(
    scenario: Scenario, outcome, sit: Situation, action, previous_action, ego_speed, foe_speed, decel_rise_mps2, xp
) -> tuple:
    """The reward terms in the order of :data:`REWARD_TERMS`; the reward is their sum.

    ``decel_rise_mps2``: how far this step's deceleration exceeds the episode's largest before it (≥ 0).
    """
    w = scenario.reward
    d2 = sit.distance_m * sit.distance_m
    # Scenario 2's early stop is measured to where the ego should have gone on to, the safety
    # box, not to the foe, which may be 100 m away by then: −(α·130² + γ) ≈ −190 would
    # make yielding far costlier than a crash (−50 … −58).  Ours; the paper names one "distance".
    early_d2 = d2 if scenario.on_gap else xp.maximum(sit.gap_m, 0.0) * xp.maximum(sit.gap_m, 0.0)
    # A person's speed runs across the car's: the impact is the ego's own speed (scenario 2: the difference).
    impact = ego_speed - foe_speed if scenario.kind in ("intersection", "lead_vehicle") else ego_speed
    brake = xp.maximum(-action, 0.0)
    threshold = w.comfort_decel_mps2
    if w.hard_brake_need_share:  # only then: this runs every step
        room = sit.gap_m - scenario.episode.safety_distance_m if scenario.on_gap else sit.gap_m
        need = ego_speed * ego_speed / (2.0 * xp.maximum(room, 0.1))  # m/s², to stop in the room left
        threshold = xp.maximum(threshold, w.hard_brake_need_share * need)
    excess = xp.maximum(brake - threshold / scenario.vehicle.max_brake_mps2, 0.0)
    change = action - previous_action
    charge = (ego_speed / w.comfort_ref_speed_mps) ** w.comfort_speed_power if w.comfort_speed_power else 1.0
    if scenario.on_gap or not w.progress:  # scenario 1's task is to stop (the lead's: to follow): no progress term
        progress = 0.0 * ego_speed
    else:  # paid once the foe has left the box, so it never urges the ego to cross first
        limit = scenario.episode.intersection_speed_limit_mps or scenario.road.speed_limit_mps  # the street's, for a person
        progress = xp.where(sit.foe_to_clear_m <= 0.0, w.progress * xp.minimum(ego_speed, limit) / limit, 0.0)
    return (
        xp.where(
            outcome == _COLLISION, -(w.alpha * d2 + w.beta) * xp.abs(action) - (w.eta * impact * impact + w.lambda_), 0.0
        ),
        xp.where(outcome == _EARLY, -(w.alpha * early_d2 + w.gamma), 0.0),
        xp.where(outcome == _HIGH, -(w.alpha * ego_speed * ego_speed + w.mu), 0.0),
        xp.where(outcome == _SAFE, w.delta, 0.0),
        -w.brake_effort * charge * brake * brake,
        -w.jerk * change * change,
        -w.hard_brake * charge * excess * excess,
        -w.peak_decel * decel_rise_mps2 / scenario.vehicle.max_brake_mps2,
        progress,
    )
