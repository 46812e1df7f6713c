"""The safety filter (a shield, or Simplex): a policy proposes, the filter keeps the action only while an escape is left.

Every step, for the action a policy proposes, the filter runs a forward model from the state the
environment reports (``info``, read into a :class:`FilterState` by :func:`filter_state`, which refuses an
``info`` that lacks a key rather than guess it): one step of the proposed action, then each of the oracle's
constant escapes (full brake, hold speed, full throttle), until the situation is decided.  If one escape
still avoids the collision, the proposed action passes.  Otherwise the filter applies the best escape from
now: of those that avoid the collision, the one nearest the proposed action.  If none is left at all,
the filter has nothing to certify and lets the proposed action pass: a policy can know a way out that is
no constant action (brake, then go), and overriding it there can turn its escape into a collision.

The foe is the other road user, the crossing car or the pedestrian; scenario 1's obstacle (the stopped
car, the stop line) takes its place as a foe that is always in the box and never moves.

The forward model
-----------------
* **The ego** follows abts's vehicle model (:class:`abts.world.vehicle.LongitudinalModel`, the very code the
  environment runs): the road's friction μ (``info["friction"]``), the actuator lag from its state
  (``info["actuator_mps2"]``), and SUMO's position update, the new speed times the step.
* **The foe keeps its current speed** along its path: the intersection's crossing car, the
  pedestrian walking across.  The static obstacle and the stop line do not move.
* **The collision is the environment's**, judged at the end of every step (:mod:`abts.envs.rules`): the ego
  breaching the safety distance (scenario 1), or both bodies in the safety box at once (the
  intersection; the pedestrian's box and band).
* A situation is decided when the ego has stopped outside the box, when the ego or the foe has left
  it, or when the foe can never reach it; ``horizon_s`` bounds the look-ahead (undecided counts
  as a collision).

What it guarantees
------------------
If at some step an escape exists, the filter keeps one in existence from then on, so **the episode
ends without a collision** (a constant escape stays valid when the filter replays it: its next step
is again "one step of the escape, then the escape").  This holds under the assumptions:

1. the foe keeps its speed (a crossing car that speeds up or brakes, a pedestrian who
   stops or runs, breaks it);
2. the filter knows the road's μ and the vehicle's parameters (a road icier than it is told breaks
   it);
3. the foe is seen: the filter acts on what the sensor reports, so a pedestrian behind a parked car
   is no threat until it steps out; the guarantee then starts from the first sight, *if* an escape
   exists at that moment;
4. SUMO moves the cars as the model does.  It does for the ego (speed mode 32 and
   ``setAcceleration`` apply exactly the model's acceleration) and for a car held at constant speed;
   a person's striping model can shift it sideways in the walking areas, and SUMO's own collision
   check (bodies touching) is not modelled, although the safety box, larger than the bodies,
   is breached first.

A case that no escape avoids from the start (an *unavoidable* case, by the oracle's definition)
is outside the guarantee: there the policy drives alone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from abts.world.scenario import Scenario
from abts.world.vehicle import LongitudinalModel, brake_limit_mps2, hold_speed_action
from abts.xp import scalar

ESCAPES = ("full-brake", "hold-speed", "full-throttle")
"""The oracle's constant escapes, in the order they are tried."""
MARGIN_M = 1e-3
"""The box as the filter sees it is 1 mm larger each way, so that rounding cannot decide a tie: without it, an escape
found at one step could be gone at the next."""
HORIZON_S = 30.0
"""How far the forward model looks ahead at most: a full stop from 28 m/s on ice (μ 0.1) takes 29 s."""


@dataclass(frozen=True, slots=True)
class FilterState:
    """One copy's state as the filter reads it, along each one's path (m, m/s, m/s²): :func:`filter_state`.

    The ego's body is in the box while ``ego_near_m`` < x < ``ego_far_m`` (x: the distance it drives from
    now); the foe's while ``foe_near_m`` < s < ``foe_far_m`` with s = speed × time.  In scenario 1 the box
    starts at the safety distance before the obstacle and never ends, and the obstacle, in the foe's
    place, is always in it.
    """

    ego_speed: float
    actuator_mps2: float
    """The actuator's state (``info["actuator_mps2"]``): the forward model's lag starts from it."""
    friction: float
    ego_near_m: float
    ego_far_m: float
    foe_near_m: float
    foe_far_m: float
    foe_speed: float
    visible: bool
    """Whether the ego's sensor sees the foe: the filter acts on what it sees, a hidden pedestrian is no threat."""

    def conflict_possible(self) -> bool:
        """The foe is seen and in the box, or will reach it, and the ego has not left it."""
        if not self.visible or self.ego_far_m <= 0.0 or self.foe_far_m <= 0.0:
            return False
        return self.foe_near_m < 0.0 or self.foe_speed > 0.0


#: The ``info`` keys every state is read from (numbers); a scenario with a safety box adds :data:`BOX_KEYS`, the
#: pedestrian's also ``visible`` (the only foe that can be hidden).
EGO_KEYS = ("ego_speed", "actuator_mps2", "friction", "gap_m")
BOX_KEYS = ("ego_to_clear_m", "foe_to_box_m", "foe_to_clear_m", "foe_speed")


def state_keys(scenario: Scenario) -> tuple[str, ...]:
    """The ``info`` keys the filter reads in ``scenario``."""
    keys = EGO_KEYS if scenario.is_static else EGO_KEYS + BOX_KEYS
    return keys + ("visible",) if scenario.kind == "pedestrian" else keys


def filter_state(scenario: Scenario, info: dict, i: int | None = None) -> FilterState:
    """The :class:`FilterState` in an environment's ``info`` (``i``: a vector environment's copy).

    Every key of :func:`state_keys` must be there, with a number: a missing key is a KeyError and a NaN a
    ValueError, each naming the key, never a default (a renamed key would otherwise read as 0 and the
    filter certify a state that is not the environment's).
    """
    keys = state_keys(scenario)
    try:
        raw = [info[key] if i is None else np.asarray(info[key])[i] for key in keys]
    except KeyError:
        missing = ", ".join(repr(key) for key in keys if key not in info)
        raise KeyError(f"safety filter: info has no {missing}; the {scenario.name} scenario's state is {list(keys)}") from None
    visible = True  # a crossing car, and scenario 1's obstacle, are always seen
    if keys[-1] == "visible":
        keys, raw, visible = keys[:-1], raw[:-1], bool(raw[-1])
    value = dict(zip(keys, map(float, raw)))
    bad = [key for key, number in value.items() if math.isnan(number)]
    if bad:
        copy = "" if i is None else f" (copy {i})"
        raise ValueError(f"safety filter: info{copy} has NaN for {', '.join(map(repr, bad))}")
    ego = (value["ego_speed"], value["actuator_mps2"], value["friction"])
    if scenario.is_static:
        near = value["gap_m"] - scenario.episode.safety_distance_m
        return FilterState(*ego, near, math.inf, -math.inf, math.inf, 0.0, visible)
    box = (value[key] for key in ("gap_m", *BOX_KEYS))
    return FilterState(*ego, *box, visible)


def threat_from_info(scenario: Scenario, info: dict, i: int | None = None) -> FilterState | None:
    """The :class:`FilterState` in ``info`` (:func:`filter_state`); None when nothing is to be avoided: the foe
    unseen, or the ego or the foe past the box."""
    state = filter_state(scenario, info, i)
    return state if state.conflict_possible() else None


class Shield:
    """The filter for one scenario: :meth:`filter` one action, :meth:`filter_batch` a vector environment's.

    ``friction``: the μ the filter believes, instead of the one ``info`` reports (to test the filter
    against a road it misjudges).
    """

    def __init__(self, scenario: Scenario, horizon_s: float = HORIZON_S, friction: float | None = None):
        self.scenario, self.vehicle = scenario, scenario.vehicle
        self.step_s = scenario.episode.step_s
        self.max_steps = int(round(horizon_s / self.step_s))
        self.friction = friction
        self._model = LongitudinalModel(self.vehicle, self.step_s, scalar)
        self._lagged = self.vehicle.actuator_lag_s > 0.0

    def _escape_action(self, escape: str, speed_mps: float) -> float:
        if escape == "hold-speed":
            return float(hold_speed_action(self.vehicle, speed_mps, scalar))
        return -1.0 if escape == "full-brake" else 1.0

    def rollout(self, threat: FilterState, first: float | None, escape: str) -> tuple[bool, float]:
        """(collides, impact speed) of ``first`` for one step (None: none), then ``escape`` until decided."""
        model, step = self._model, self.step_s
        model.applied_mps2 = threat.actuator_mps2
        model.friction = threat.friction if self.friction is None else self.friction
        v, x = threat.ego_speed, 0.0
        near, far = threat.ego_near_m, threat.ego_far_m
        for n in range(1, self.max_steps + 1):
            action = first if n == 1 and first is not None else self._escape_action(escape, v)
            v = max(0.0, v + model.acceleration_mps2(action, v) * step)
            x += v * step
            moved = n * step * threat.foe_speed
            foe_in = threat.foe_near_m - moved < MARGIN_M and threat.foe_far_m - moved > -MARGIN_M
            ego_in = near - x < MARGIN_M and far - x > -MARGIN_M
            if ego_in and foe_in:
                return True, v
            if far - x <= -MARGIN_M or threat.foe_far_m - moved <= -MARGIN_M:
                return False, 0.0  # one of the two has left the box
            if v <= 0.0 and not ego_in and escape != "full-throttle":
                return False, 0.0  # stopped short of the box, and held there
        return True, v  # undecided within the horizon: not an escape

    def surely_stops_short(self, threat: FilterState) -> bool:
        """A closed-form bound, no simulation: whatever the next action, full braking then stops before the box.

        One step of at most the full drive, then at least the brake's (or the grip's) deceleration every
        step: the ego covers at most v₁·Δt + v₁²/(2b).  Without actuator lag only (a lagged brake builds up).
        """
        if self._lagged:
            return False
        v1 = threat.ego_speed + self.vehicle.max_drive_mps2 * self.step_s
        friction = threat.friction if self.friction is None else self.friction
        brake = brake_limit_mps2(self.vehicle, friction)
        return threat.ego_near_m > v1 * self.step_s + v1 * v1 / (2.0 * brake) + MARGIN_M

    def keeps_escape(self, threat: FilterState, action: float) -> bool:
        """Whether, after one step of ``action``, some constant escape still avoids the collision."""
        return self.surely_stops_short(threat) or any(not self.rollout(threat, action, e)[0] for e in ESCAPES)

    def best_escape(self, threat: FilterState, proposed: float) -> float | None:
        """The escape to apply now: of those that avoid the collision, the nearest to ``proposed``; None if none does."""
        options = []
        for escape in ESCAPES:
            if not self.rollout(threat, None, escape)[0]:
                action = self._escape_action(escape, threat.ego_speed)
                options.append((abs(action - proposed), action))
        return min(options)[1] if options else None

    def filter(self, action: float, info: dict, i: int | None = None) -> tuple[float, bool]:
        """(the action to apply, whether it overrode ``action``) for the state in ``info``."""
        threat = threat_from_info(self.scenario, info, i)
        action = float(min(1.0, max(-1.0, action)))
        if threat is None or self.keeps_escape(threat, action):
            return action, False
        escape = self.best_escape(threat, action)
        if escape is None:  # no constant escape is left at all: nothing to certify, the proposer may know a way
            return action, False
        return escape, True

    def reset(self) -> None:
        """Nothing to forget between episodes: the filter judges each step from ``info`` alone."""

    def filter_batch(self, actions: np.ndarray, info: dict) -> tuple[np.ndarray, np.ndarray]:
        """A vector environment's actions (K, 1) filtered copy by copy; and which copies were overridden."""
        filtered = np.array(actions, dtype=np.float32, copy=True)
        overridden = np.zeros(len(filtered), bool)
        for i in range(len(filtered)):
            value, overridden[i] = self.filter(float(filtered[i, 0]), info, i)
            filtered[i, 0] = value
        return filtered, overridden


def escape_collides(scenario: Scenario, info: dict, escape: str) -> bool:
    """Whether the constant ``escape``, played on from the state in ``info``, runs into a collision (the forward
    model; the oracle asks this where an episode ended at high speed before the collision it was heading for)."""
    threat = threat_from_info(scenario, info)
    return threat is not None and Shield(scenario).rollout(threat, None, escape)[0]
