"""The safety filter (a shield, or Simplex): a policy proposes, the filter keeps the action only while an escape is left.

Every step, for the action a policy proposes, the filter runs a forward model from the state the
environment reports (``info``): one step of the proposed action, then each of the oracle's constant
escapes (full brake, hold speed, full throttle), until the situation is decided.  If one escape still
avoids the collision, the proposed action passes.  Otherwise the filter applies the best escape from
now: of those that avoid the collision, the one nearest the proposed action.  If none is left at all,
the filter has nothing to certify and lets the proposed action pass: a policy can know a way out that is
no constant action (brake, then go); on the intersection, overriding it there turned two of the
shipped policy's escapes into collisions (100 cases, seed 7).

The forward model
-----------------
* **The ego** follows abts's vehicle model (:class:`abts.world.vehicle.LongitudinalModel`, the very code the
  environment runs): the road's friction μ (``info["friction"]``), the actuator lag from its state
  (``info["actuator_mps2"]``), and SUMO's position update, the new speed times the step.
* **The other mover keeps its current speed** along its path: the intersection's crossing car, the
  pedestrian walking across.  The static obstacle and the stop line do not move.
* **The collision is the environment's**, judged at the end of every step (:mod:`abts.envs.rules`): the ego
  breaching the safety distance (scenario 1), or both bodies in the safety box at once (the
  intersection; the pedestrian's box and band).
* A situation is decided when the ego has stopped outside the box, when either mover has left it,
  or when the other mover can never reach it; ``horizon_s`` bounds the look-ahead (undecided counts
  as a collision).

What it guarantees
------------------
If at some step an escape exists, the filter keeps one in existence from then on, so **the episode
ends without a collision** (a constant escape stays valid when the filter replays it: its next step
is again "one step of the escape, then the escape").  This holds under the assumptions:

1. the other mover keeps its speed (a crossing car that speeds up or brakes, a pedestrian who
   stops or runs, breaks it);
2. the filter knows the road's μ and the vehicle's parameters (a road icier than it is told breaks
   it);
3. the mover is seen: the filter acts on what the sensor reports, so a pedestrian behind a parked car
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
"""The box as the filter sees it is 1 mm larger each way, so that rounding cannot decide a tie: on a case of
whole-metre distances and speeds, without it, an escape found one step was gone the next."""
HORIZON_S = 30.0
"""How far the forward model looks ahead at most: a full stop from 28 m/s on ice (μ 0.1) takes 29 s."""


@dataclass(frozen=True, slots=True)
class Threat:
    """One copy's situation as the filter sees it, along each mover's path (m, m/s, m/s²).

    The ego's body is in the box while ``ego_near_m`` < x < ``ego_far_m`` (x: the distance it drives from
    now); the other mover's while ``other_near_m`` < s < ``other_far_m`` with s = speed × time.  In
    scenario 1 the box starts at the safety distance before the obstacle and never ends, and the
    obstacle is always in it.
    """

    ego_speed: float
    actuator_mps2: float
    friction: float
    ego_near_m: float
    ego_far_m: float
    other_near_m: float
    other_far_m: float
    other_speed: float

    def conflict_possible(self) -> bool:
        """The other mover is in the box, or will reach it, and the ego has not left it."""
        if self.ego_far_m <= 0.0 or self.other_far_m <= 0.0:
            return False
        return self.other_near_m < 0.0 or self.other_speed > 0.0


def _value(info: dict, key: str, i: int | None, default=0.0):
    if key not in info:
        return default
    return info[key] if i is None else np.asarray(info[key])[i]


def threat_from_info(scenario: Scenario, info: dict, i: int | None = None) -> Threat | None:
    """The :class:`Threat` in an environment's ``info`` (``i``: a vector environment's copy); None when
    nothing is to be avoided: the other mover unseen, or either mover past the box."""
    if not bool(_value(info, "visible", i, True)):
        return None
    ego = tuple(float(_value(info, key, i)) for key in ("ego_speed", "actuator_mps2", "friction"))
    if scenario.is_static:
        near = float(_value(info, "gap_m", i)) - scenario.episode.safety_distance_m
        threat = Threat(*ego, near, math.inf, -math.inf, math.inf, 0.0)
    else:
        box = (
            float(_value(info, key, i)) for key in ("gap_m", "ego_to_clear_m", "foe_to_box_m", "foe_to_clear_m", "foe_speed")
        )
        threat = Threat(*ego, *box)
    return threat if threat.conflict_possible() else None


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

    def rollout(self, threat: Threat, first: float | None, escape: str) -> tuple[bool, float]:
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
            moved = n * step * threat.other_speed
            other_in = threat.other_near_m - moved < MARGIN_M and threat.other_far_m - moved > -MARGIN_M
            ego_in = near - x < MARGIN_M and far - x > -MARGIN_M
            if ego_in and other_in:
                return True, v
            if far - x <= -MARGIN_M or threat.other_far_m - moved <= -MARGIN_M:
                return False, 0.0  # one of the two has left the box
            if v <= 0.0 and not ego_in and escape != "full-throttle":
                return False, 0.0  # stopped short of the box, and held there
        return True, v  # undecided within the horizon: not an escape

    def surely_stops_short(self, threat: Threat) -> bool:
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

    def keeps_escape(self, threat: Threat, action: float) -> bool:
        """Whether, after one step of ``action``, some constant escape still avoids the collision."""
        return self.surely_stops_short(threat) or any(not self.rollout(threat, action, e)[0] for e in ESCAPES)

    def best_escape(self, threat: Threat, proposed: float) -> float | None:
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
