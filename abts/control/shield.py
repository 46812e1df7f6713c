"""The safety filter (a shield, or Simplex): a policy proposes, the filter keeps the action only while an escape is left.

Every step, for the action a policy proposes, the filter runs a forward model from the state the
environment reports (``info``, read into a :class:`FilterState` by :func:`filter_state`, which refuses an
``info`` that lacks a key rather than guess it): one step of the proposed action, then each escape (full
brake, hold speed, full throttle, each reached along a jerk-limited ramp), until the situation is decided.
If one escape still avoids the collision **for every future of the foe the model admits**, the proposed
action passes.  Otherwise the filter applies the action nearest to the proposed one that still leaves an
escape: a bisection between the proposal and the first step of each escape that is left, the nearest
certified action winning.  If no escape is left at all, the filter has nothing to certify and lets the
proposed action pass: a policy can know a way out that is no escape of the model (brake, then go), and
overriding it there can turn its escape into a collision.

The foe is the other road user, the crossing car or the pedestrian; scenario 1's obstacle (the stopped
car, the stop line) takes its place as a foe that is always in the box and never moves.

The forward model
-----------------
* **The ego** follows abts's vehicle model (:class:`abts.world.vehicle.LongitudinalModel`, the very code the
  environment runs): the road's friction μ (``info["friction"]``), the actuator's state
  (``info["actuator_mps2"]``: the lag's, and the ramp's start), and SUMO's position update, the new speed
  times the step.
* **The foe's future is a set** (:class:`Envelope`, interval reachability): along its path its speed stays
  between ``max(0, v − b·t)`` and ``min(top, v + a·t)``, so its distance travelled lies between the slowest
  and the fastest of those futures, and it may be in its stretch of the box whenever that interval meets it:
  from its earliest entry (accelerating at ``a``) to its latest exit (braking at ``b``, never if it can stop
  inside).  The defaults (:meth:`Shield.bounds`):

  - the crossing car: ``b``, ``a`` from the scenario's sampled ``foe_accel`` range (widened to hold 0)
    when it has one, so the guarantee covers every foe the world draws; otherwise ``b`` = 0
    (:data:`FOE_BRAKE_MPS2`: a red-light runner that ignores the ego does not brake for it) and ``a`` =
    2 m/s² (:data:`FOE_ACCEL_MPS2`: a brisk driver's acceleration, one speeding up to beat the light);
    ``top``: the road's speed limit, or the car's speed if faster (:func:`abts.world.case.foe_top_speed_mps`);
  - the pedestrian: any speed from standing to the scenario's highest walking speed (its sampled
    ``pedestrian_speed`` range's top, 2.22 m/s, Euro NCAP's 8 km/h), or its current speed if faster;
    it may stop anywhere, inside the band too;
  - the lead vehicle's car ahead (in the ego's lane): any braking up to :meth:`Shield.lead_brake_mps2` (the
    scenario's sampled ``lead_decel`` top, 8 m/s²) down to a stop, never faster than it is; the ego meets it when it
    gains the gap less the safety distance on its slowest future, and the situation is decided once the ego stands;
  - ``foe="constant"`` (``P+shield-const``, the filter of before): the foe keeps its current speed.

  Each future of the set is followed in SUMO's own discrete update (speed changed, then the position moved by
  the new speed × step), so a car driven by ``foe_accel`` within the bound is one of them, step for step.
  The movers are a list (:meth:`Shield.movers`): the foe, and a hidden one (the phantom pedestrian at the
  occlusion's edge) with its own stretches.
* **The escapes ramp** (``jerk_mps3``, :data:`JERK_MPS3`): each escape moves the commanded acceleration from
  the actuator's present value towards its target (full brake, zero, full drive) by at most ``jerk × step``
  a step, then holds it.  A ramped escape needs more room than a sudden one, so the filter steps in earlier,
  and its first step is a gentle one; the nearest certified action lies between that step and the proposal.
* **The collision is the environment's**, judged at the end of every step (:mod:`abts.envs.rules`): the ego
  breaching the safety distance (scenario 1), or both bodies in the safety box at once (the
  intersection; the pedestrian's box and band).
* A situation is decided when the ego has stopped outside the box, when the ego has left it, when even the
  slowest future of the foe has left it, or when the foe can never reach it; ``horizon_s`` bounds the
  look-ahead (undecided counts as a collision).

What it guarantees
------------------
If at some step an escape exists, the filter keeps one in existence from then on, so **the episode
ends without a collision**: the action it applies is certified by "that action for one step, then escape E
from the state it leads to", and at the next step E is again an escape (its ramp starts from the actuator's
state the certified step left, which is where the certificate's ramp continued from; the foe's real step is
one of the set's, and the set from the new state lies inside the old one).  The jerk limit does not weaken
this: the ramp is part of each escape's model, so an escape is certified only with its ramp.  This holds
under the assumptions:

1. the foe stays inside its set: a crossing car accelerates at most ``a`` and brakes at most ``b``, a
   pedestrian walks no faster than the bound, a car ahead brakes no harder than its bound (a car speeding up
   harder, a person running faster, breaks it: tests/test_foe_accel.py);
2. the filter knows the road's μ and the vehicle's parameters (a road icier than it is told breaks it);
3. a hidden pedestrian walks out past the parked car's front corner: while one may be hidden, the filter
   keeps a phantom there (:meth:`Shield.phantoms`), standing or walking in at up to the bound, so the
   guarantee holds from the episode's start, not from the first sight (the constant-speed filter has no
   phantom: a hidden person is no threat to it until seen).  A person who steps out elsewhere, or is
   already in the road beside the parked car, breaks it;
4. SUMO moves the cars as the model does.  It does for the ego (speed mode 32 and ``setAcceleration`` apply
   exactly the model's acceleration) and for a crossing car held at, or stepped to, its speed; a person's
   striping model can shift it sideways in the walking areas, and SUMO's own collision check (bodies
   touching) is not modelled, although the safety box, larger than the bodies, is breached first;
5. rounding: the box is 1 mm larger each way (:data:`MARGIN_M`), and the ramp's replay agrees with the
   certificate to rounding.  With an actuator lag the ramp is off (the lag smooths the command; the ramp's
   start would no longer be the actuator's state).
6. the sensor (:mod:`abts.world.sensor`) has seen the foe: an object outside its envelope is no mover and cannot be
   braked for.  With latency the picture is ``perception_age_steps`` old; the filter rolls it forward (the ego's
   distances by its own travel since, ``perception_travel_m``; the foe's futures begun that many steps ago,
   :attr:`FilterState.age_steps`), so the guarantee holds from the first sight on.  The brake's dead time and
   build-up are in the forward model, with the commands in flight.

A case that no escape avoids from the start (an *unavoidable* case for this set of foes) is outside the
guarantee: there the filter tries weaker certificates in turn (the foe keeping its speed; where the scenario judges
collisions at contact, ``[episode] collision_at = "contact"``, the same against the bodies themselves, without the
safety distance and without a phantom), and where none has an escape either the policy drives alone.  Against the
bounded set fewer cases are avoidable than against the one foe the world plays (the oracle's ``avoidable`` plays
that foe).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from abts.envs.rules import CONTACT_KEYS
from abts.world.case import foe_top_speed_mps
from abts.world.scenario import Scenario
from abts.world.sensor import delay_steps
from abts.world.vehicle import (
    LongitudinalModel,
    action_for_acceleration,
    brake_limit_mps2,
    commanded_mps2,
    hold_speed_action,
)
from abts.xp import scalar

ESCAPES = ("full-brake", "hold-speed", "full-throttle")
"""The oracle's constant escapes, in the order they are tried."""
MARGIN_M = 1e-3
"""The box as the filter sees it is 1 mm larger each way, so that rounding cannot decide a tie: without it, an escape
found at one step could be gone at the next."""
HORIZON_S = 30.0
"""How far the forward model looks ahead at most: a full stop from 28 m/s on ice (μ 0.1) takes 29 s."""


FOE_ACCEL_MPS2 = 2.0
"""The crossing car's default bound on speeding up (m/s²), where the scenario samples no ``foe_accel``: a brisk
driver's acceleration, one speeding up to beat the light (a full-throttle launch reaches 3–4)."""
FOE_BRAKE_MPS2 = 0.0
"""The crossing car's default bound on braking (m/s²), where the scenario samples no ``foe_accel``: 0, a red-light
runner that ignores the ego does not brake for it (a foe that may brake must be waited for until it has left)."""
JERK_MPS3 = 10.0
"""The escapes' jerk limit (m/s³): full braking from cruising builds up in 0.8 s, the brake ramp of an emergency
brake assistant (a driver's emergency braking reaches 10–20); ``None``: the escapes jump, as before."""
REACH_STEPS = 40
"""How far (steps) the movers' reach is computed at first; a rollout that looks farther grows it."""
SEARCH_STEPS = 8
"""Bisection steps between the proposal and an escape's first step: the action to 2/2⁸ ≈ 0.008 (0.06 m/s²)."""
FOE_MODELS = ("bounded", "constant")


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
    """Whether the ego's sensor sees the foe: the filter acts on what it sees, a hidden pedestrian (or any object
    outside the sensor's envelope, :mod:`abts.world.sensor`) is no threat."""
    pending: tuple = ()
    """The commands in flight in the brake's dead time (``info["actuator_pending"]``, oldest first): the forward
    model's delay line starts from them."""
    age_steps: int = 0
    """How many steps old the sensor's picture is (``info["perception_age_steps"]``, its latency): the foe's futures
    start that many steps before now, the ego's distances are already rolled forward by its own travel."""

    def conflict_possible(self) -> bool:
        """The foe is seen and in the box, or will reach it, and the ego has not left it."""
        if not self.visible or self.ego_far_m <= 0.0 or self.foe_far_m <= 0.0:
            return False
        return self.foe_near_m < 0.0 or self.foe_speed > 0.0


#: The ``info`` keys every state is read from (numbers); a scenario with a safety box adds :data:`BOX_KEYS`, the
#: pedestrian's also ``visible`` (the only foe that can be hidden).
EGO_KEYS = ("ego_speed", "actuator_mps2", "friction", "gap_m")
BOX_KEYS = ("ego_to_clear_m", "foe_to_box_m", "foe_to_clear_m", "foe_speed")
#: The pedestrian's phantom (with ``phantom``, whether one may be hidden): :meth:`Shield.phantoms`.
PHANTOM_KEYS = ("phantom_gap_m", "phantom_ego_to_clear_m", "phantom_to_box_m", "phantom_to_clear_m", "phantom_speed")


def state_keys(scenario: Scenario, contact: bool = False) -> tuple[str, ...]:
    """The ``info`` keys the filter reads in ``scenario`` (``contact``: its tier at contact, :func:`filter_state`)."""
    if scenario.follows_lead:  # scenario 1's, and the car ahead's speed
        return EGO_KEYS + ("foe_speed",)
    keys = EGO_KEYS if scenario.is_static else (*EGO_KEYS[:-1], *_box_keys(contact), "foe_speed")
    return keys + ("visible",) if scenario.kind == "pedestrian" or not scenario.sensor.is_ideal else keys


def _pending(scenario: Scenario, info: dict, i: int | None) -> tuple:
    """The brake commands in flight (``info["actuator_pending"]``, oldest first) with a dead time; () without one."""
    if not delay_steps(scenario.actuator.dead_time_s, scenario.episode.step_s):
        return ()
    try:
        pending = info["actuator_pending"]
    except KeyError:
        has = f"the {scenario.name} scenario's brake has a dead time"
        raise KeyError(f"safety filter: info has no 'actuator_pending'; {has}") from None
    return tuple(map(float, np.asarray(pending)[i] if i is not None else pending))


def filter_state(scenario: Scenario, info: dict, i: int | None = None, contact: bool = False) -> FilterState:
    """The :class:`FilterState` in an environment's ``info`` (``i``: a vector environment's copy; ``contact``: the
    box of the bodies themselves, without the safety distance, :data:`abts.envs.rules.CONTACT_KEYS`).

    Every key of :func:`state_keys` must be there, with a number: a missing key is a KeyError and a NaN a
    ValueError, each naming the key, never a default (a renamed key would otherwise read as 0 and the
    filter certify a state that is not the environment's).
    """
    keys = state_keys(scenario, contact)
    try:
        raw = [info[key] if i is None else np.asarray(info[key])[i] for key in keys]
    except KeyError:
        missing = ", ".join(repr(key) for key in keys if key not in info)
        raise KeyError(f"safety filter: info has no {missing}; the {scenario.name} scenario's state is {list(keys)}") from None
    visible = True  # by the ideal sensor a crossing car, and scenario 1's obstacle, are always seen
    if keys[-1] == "visible":
        keys, raw, visible = keys[:-1], raw[:-1], bool(raw[-1])
    value = dict(zip(keys, map(float, raw)))
    bad = [key for key, number in value.items() if math.isnan(number)]
    if bad:
        copy = "" if i is None else f" (copy {i})"
        raise ValueError(f"safety filter: info{copy} has NaN for {', '.join(map(repr, bad))}")
    ego = (value["ego_speed"], value["actuator_mps2"], value["friction"])
    pending = _pending(scenario, info, i)
    age, travel = _perception_age(scenario, info, i)
    room = 0.0 if contact else scenario.episode.safety_distance_m
    if scenario.is_static:
        near = value["gap_m"] - travel - room
        return FilterState(*ego, near, math.inf, -math.inf, math.inf, 0.0, visible, pending, age)
    if scenario.follows_lead:  # as scenario 1's obstacle, at the car ahead's speed
        near = value["gap_m"] - travel - room
        return FilterState(*ego, near, math.inf, -math.inf, math.inf, value["foe_speed"], visible, pending, age)
    ego_near, ego_far, *foe = (value[key] for key in (*_box_keys(contact), "foe_speed"))
    return FilterState(*ego, ego_near - travel, ego_far - travel, *foe, visible, pending, age)


def _never_touch(info: dict, i: int | None) -> bool:
    """Whether the site has no contact stretch (NaN): the lengthened bodies meet there, the bodies themselves never."""
    value = info.get(CONTACT_KEYS[0])
    return value is not None and math.isnan(float(value if i is None else np.asarray(value)[i]))


def _box_keys(contact: bool) -> tuple[str, ...]:
    """The box's four distances in ``info``: the safety box's, or (``contact``) the bodies' own."""
    return CONTACT_KEYS if contact else ("gap_m", *BOX_KEYS[:3])


def _perception_age(scenario: Scenario, info: dict, i: int | None) -> tuple[int, float]:
    """(steps, the ego's travel since, m) of the sensor's picture (``info["perception_age_steps"]``,
    ``info["perception_travel_m"]``); (0, 0.0) without latency."""
    if not delay_steps(scenario.sensor.latency_s, scenario.episode.step_s):
        return 0, 0.0
    try:
        age, travel = (
            info[k] if i is None else np.asarray(info[k])[i] for k in ("perception_age_steps", "perception_travel_m")
        )
    except KeyError:
        raise KeyError(
            f"safety filter: info has no 'perception_age_steps'; the {scenario.name} sensor has a latency"
        ) from None
    return int(age), float(travel)


def threat_from_info(scenario: Scenario, info: dict, i: int | None = None) -> FilterState | None:
    """The :class:`FilterState` in ``info`` (:func:`filter_state`); None when nothing is to be avoided: the foe
    unseen, or the ego or the foe past the box."""
    state = filter_state(scenario, info, i)
    return state if state.conflict_possible() else None


@dataclass(frozen=True, slots=True)
class Envelope:
    """One mover's set of futures against the ego (m, m/s, m/s²): interval reachability along its path.

    The ego's body is in this mover's conflict while ``ego_near_m`` < x < ``ego_far_m``; the mover's body while
    ``near_m`` < s < ``far_m``, s its distance travelled, which after n steps lies in [``lo[n]``, ``hi[n]``]: the
    futures whose speed is ``speed_mps + accel · t`` for ``accel`` in [``accel_lo``, ``accel_hi``], each kept in
    [0, ``top_mps``] (±inf: any speed at once, a pedestrian).  Both ends equal 0: the mover keeps its speed.
    """

    ego_near_m: float
    ego_far_m: float
    near_m: float
    far_m: float
    speed_mps: float
    accel_lo: float
    accel_hi: float
    top_mps: float
    follows: bool = False
    """The mover drives ahead in the ego's lane (the lead vehicle's car ahead): the ego meets it once the ego has driven
    ``ego_near_m`` farther than the mover's slowest future (the one braking hardest, ``accel_lo``)."""

    def can_reach(self) -> bool:
        """Whether some future of the mover is, or gets, inside its stretch."""
        if self.far_m <= 0.0:
            return False  # past it: the mover only moves on
        return self.near_m < 0.0 or ((self.speed_mps > 0.0 or self.accel_hi > 0.0) and self.top_mps > 0.0)

    def reach(self, step_s: float, steps: int, grown: tuple[list, list] | None = None) -> tuple[list, list]:
        """The slowest and the fastest future's distance travelled after 1 … ``steps`` steps (SUMO's update: the
        speed changes, then the position moves by the new speed × step).  ``grown``: the lists of an earlier call,
        extended in place (a rollout grows them only as far as it looks)."""
        v = self.speed_mps
        if self.accel_lo == 0.0 and self.accel_hi == 0.0:
            moved = grown[0] if grown else []  # one list: the slowest future is the fastest
            moved.extend(n * step_s * v for n in range(len(moved) + 1, steps + 1))  # as the constant filter computed it
            return moved, moved
        slow, fast = grown or ([], [])
        low, high, top = self.accel_lo, self.accel_hi, self.top_mps
        s_slow, s_fast = (slow[-1], fast[-1]) if slow else (0.0, 0.0)
        for n in range(len(slow) + 1, steps + 1):
            t = n * step_s  # ±inf × t: any speed at once
            s_slow += min(top, max(0.0, v + low * t)) * step_s
            s_fast += min(top, max(0.0, v + high * t)) * step_s
            slow.append(s_slow)
            fast.append(s_fast)
        return slow, fast


class Shield:
    """The filter for one scenario: :meth:`filter` one action, :meth:`filter_batch` a vector environment's.

    ``foe``: ``bounded`` (the foe's future as a set, :class:`Envelope`) or ``constant`` (it keeps its speed);
    ``foe_accel_mps2``: the crossing car's [lowest, highest] acceleration (default :meth:`bounds`);
    ``pedestrian_speed_mps``: the highest walking speed (default the scenario's sampled top);
    ``jerk_mps3``: the escapes' ramp (None: they jump); ``search``: apply the nearest certified action (False:
    the nearest whole escape, as before).  ``friction``: the μ the filter believes, instead of the one ``info``
    reports (to test the filter against a road it misjudges).  :meth:`constant_speed` is the filter of before.
    """

    def __init__(
        self,
        scenario: Scenario,
        horizon_s: float = HORIZON_S,
        friction: float | None = None,
        foe: str = "bounded",
        foe_accel_mps2: tuple[float, float] | None = None,
        pedestrian_speed_mps: float | None = None,
        jerk_mps3: float | None = JERK_MPS3,
        search: bool = True,
        fallback: bool = True,
        contact: bool = False,
    ):
        if foe not in FOE_MODELS:
            raise ValueError(f"foe must be one of {list(FOE_MODELS)}, got {foe!r}")
        self.scenario, self.vehicle = scenario, scenario.vehicle
        self.step_s = scenario.episode.step_s
        self.max_steps = int(round(horizon_s / self.step_s))
        self.friction = friction
        self.foe = foe
        default_accel, default_walk = self.bounds(scenario)
        self.foe_accel_mps2 = foe_accel_mps2 or default_accel
        self.pedestrian_speed_mps = pedestrian_speed_mps if pedestrian_speed_mps is not None else default_walk
        self._model = LongitudinalModel(self.vehicle, self.step_s, scalar, actuator=scenario.actuator)
        self._lagged = self.vehicle.actuator_lag_s > 0.0
        self._slow_brake = not scenario.actuator.is_ideal  # a dead time or a build-up: no closed-form bound
        self.jerk_mps3 = None if self._lagged else jerk_mps3
        self.search = search
        self.contact = contact
        """Certify against the bodies themselves, without the safety distance (the last tier where the scenario
        judges collisions at contact)."""
        self.fallbacks: tuple[Shield, ...] = ()
        """Weaker certificates, tried in order where this one has no escape left at all (:meth:`filter`)."""
        if fallback and foe == "bounded":
            common = {"horizon_s": horizon_s, "friction": friction, "search": search, "fallback": False}
            jerks = dict.fromkeys((self.jerk_mps3, None))
            self.fallbacks = tuple(Shield(scenario, jerk_mps3=jerk, foe="constant", **common) for jerk in jerks)
            if scenario.episode.collision_at == "contact" and not contact:  # then no escape keeps the safety distance
                bounds = {"foe_accel_mps2": self.foe_accel_mps2, "pedestrian_speed_mps": self.pedestrian_speed_mps}
                bounded = Shield(scenario, jerk_mps3=self.jerk_mps3, contact=True, **bounds, **common)
                constant = (Shield(scenario, jerk_mps3=jerk, foe="constant", contact=True, **common) for jerk in jerks)
                self.fallbacks += (bounded, *constant)
        self._current: list | None = None  # [the last state, its movers, their reach (computed when first needed)]

    @classmethod
    def constant_speed(cls, scenario: Scenario, **options) -> Shield:
        """The filter of before (``P+shield-const``): the foe keeps its speed, sudden escapes, the nearest whole escape."""
        return cls(scenario, foe="constant", jerk_mps3=None, search=False, fallback=False, **options)

    @staticmethod
    def bounds(scenario: Scenario) -> tuple[tuple[float, float], float | None]:
        """The default set: the crossing car's [lowest, highest] acceleration, and the pedestrian's top speed.

        The car's from the scenario's sampled ``foe_accel`` range, widened to hold 0 (a foe that keeps its speed),
        where it has one; else [−:data:`FOE_BRAKE_MPS2`, :data:`FOE_ACCEL_MPS2`].  The pedestrian's: the top of
        its sampled ``pedestrian_speed`` range."""
        ranges = scenario.cases
        if ranges.foe_accel is not None and ranges.foe_accel_share > 0.0:
            car = (min(ranges.foe_accel[0], 0.0), max(ranges.foe_accel[1], 0.0))
        else:
            car = (-FOE_BRAKE_MPS2, FOE_ACCEL_MPS2)
        walk = ranges.pedestrian_speed[1] if ranges.pedestrian_speed is not None else None
        return car, walk

    @staticmethod
    def lead_brake_mps2(scenario: Scenario) -> float:
        """The lead vehicle's bound on the car ahead's braking (m/s²): the top of the scenario's sampled ``lead_decel``
        range (8 m/s² in ``scenarios/lead_vehicle.toml``, a full stop on dry asphalt), so the guarantee covers every
        car ahead the world draws; one braking harder (an explicit case) breaks assumption 1."""
        return scenario.cases.lead_decel[1]

    # -- the forward model ------------------------------------------------------------------------------------

    def envelope(self, state: FilterState) -> Envelope:
        """The foe's set of futures from ``state`` (scenario 1's obstacle: always in the box, never moving)."""
        box = (state.ego_near_m, state.ego_far_m, state.foe_near_m, state.foe_far_m, state.foe_speed)
        if self.scenario.follows_lead:  # the car ahead: it may brake as hard as :meth:`lead_brake_mps2`, down to a stop
            brake = 0.0 if self.foe == "constant" else self.lead_brake_mps2(self.scenario)
            return Envelope(*box, -brake, 0.0, state.foe_speed, follows=True)
        if self.foe == "constant" or self.scenario.is_static:
            return Envelope(*box, 0.0, 0.0, state.foe_speed)
        if self.scenario.kind == "pedestrian":
            return Envelope(*box, -math.inf, math.inf, max(self.pedestrian_speed_mps, state.foe_speed))
        low, high = self.foe_accel_mps2
        return Envelope(*box, low, high, foe_top_speed_mps(self.scenario, state.foe_speed))

    def movers(self, state: FilterState, info: dict | None = None, i: int | None = None) -> tuple[Envelope, ...]:
        """Everyone the ego must not meet: the seen foe's :class:`Envelope`, then :meth:`phantoms`."""
        foe = (self.envelope(state),) if state.visible else ()
        return foe + self.phantoms(state, info, i)

    def phantoms(self, state: FilterState, info: dict | None, i: int | None) -> tuple[Envelope, ...]:
        """Movers the sensor cannot see but the world may hold: while a person may be hidden behind the parked car
        (``info["phantom"]``), a phantom at the occlusion's edge (:func:`abts.envs.rules.phantom_situation`) that
        stands, or walks in at any speed up to the bound from now or any later step.  Its body starts at the edge
        of the band the ego sweeps (a person pressed against the parked car's flank, already inside the band, is
        not modelled: the ego could never pass a parked car).  The constant-speed filter has none, as before."""
        if self.scenario.kind != "pedestrian" or self.foe == "constant" or self.contact or info is None:
            return ()
        keys = ("phantom", *PHANTOM_KEYS)
        try:
            raw = [info[key] if i is None else np.asarray(info[key])[i] for key in keys]
        except KeyError:
            missing = ", ".join(repr(key) for key in keys if key not in info)
            raise KeyError(f"safety filter: info has no {missing}; the pedestrian's phantom is {list(keys)}") from None
        if not bool(raw[0]):
            return ()
        gap, clear, to_band, across, _ = map(float, raw[1:])
        walk = max(self.pedestrian_speed_mps, float(raw[-1]))
        return (Envelope(gap, clear, max(0.0, to_band), across, 0.0, -math.inf, math.inf, walk),)

    def threat(self, info: dict, i: int | None = None) -> FilterState | None:
        """The state in ``info`` (:func:`filter_state`); None when nothing is to be avoided: no mover seen, the ego
        past the box, or no future of any mover in it (at contact: also where the bodies themselves never meet, the
        contact stretch NaN)."""
        if self.contact and not self.scenario.is_static and _never_touch(info, i):
            return None
        state = filter_state(self.scenario, info, i, self.contact)
        if state.ego_far_m <= 0.0:
            return None
        movers = self.movers(state, info, i)
        if not any(m.ego_far_m > 0.0 and m.can_reach() for m in movers):
            return None
        self._current = [state, movers, None]
        return state

    def _movers(self, threat: FilterState) -> tuple[Envelope, ...]:
        if self._current is None or self._current[0] is not threat:
            self._current = [threat, self.movers(threat), None]
        return self._current[1]

    def _reach(self, threat: FilterState):
        movers = self._movers(threat)
        if self._current[2] is None:
            # the picture's age first (the foe's futures start then), then grown further by a rollout that looks farther
            first = min(self.max_steps, REACH_STEPS) + threat.age_steps
            self._current[2] = [m.reach(self.step_s, first) for m in movers]
        return movers, self._current[2]

    def _escape_action(self, escape: str, speed_mps: float) -> float:
        """A sudden escape's action (no ramp)."""
        if escape == "hold-speed":
            return float(hold_speed_action(self.vehicle, speed_mps, scalar))
        return -1.0 if escape == "full-brake" else 1.0

    def _ramp_action(self, escape: str, speed_mps: float, previous_mps2: float, friction: float) -> tuple[float, bool]:
        """(the action, whether the ramp has reached its target) of a ramped escape's step from the commanded
        acceleration ``previous_mps2``."""
        vehicle = self.vehicle
        if escape == "full-brake":
            target = commanded_mps2(vehicle, 0.0, 1.0, speed_mps, scalar, friction)
        elif escape == "full-throttle":
            target = commanded_mps2(vehicle, 1.0, 0.0, speed_mps, scalar, friction)
        else:
            target = 0.0
        room = self.jerk_mps3 * self.step_s
        if abs(target - previous_mps2) <= room:
            return self._escape_action(escape, speed_mps), True
        wanted = previous_mps2 + (room if target > previous_mps2 else -room)
        return action_for_acceleration(vehicle, wanted, speed_mps, friction), False

    def first_action(self, threat: FilterState, escape: str) -> float:
        """The action of ``escape``'s first step from ``threat`` (the start of its ramp)."""
        if self.jerk_mps3 is None:
            return self._escape_action(escape, threat.ego_speed)
        friction = threat.friction if self.friction is None else self.friction
        return self._ramp_action(escape, threat.ego_speed, threat.actuator_mps2, friction)[0]

    def rollout(self, threat: FilterState, first: float | None, escape: str) -> tuple[bool, float]:
        """(collides, impact speed) of ``first`` for one step (None: none), then ``escape`` until decided, against
        every future of every mover (:meth:`movers`)."""
        model, step = self._model, self.step_s
        model.applied_mps2 = threat.actuator_mps2
        if model.dead_steps:  # the commands already in flight act first
            model.pending[0, :] = threat.pending
        model.friction = friction = threat.friction if self.friction is None else self.friction
        movers, reach = self._reach(threat)
        age = threat.age_steps  # the movers' futures began that many steps ago: step n is their step n + age
        grown = len(reach[0][0]) if reach else self.max_steps + age
        v, x = threat.ego_speed, 0.0
        ramped = self.jerk_mps3 is not None
        reached = not ramped
        throttle = escape == "full-throttle"
        # With a dead time a stopped ego is held only once no drive command is left in flight: the last step one
        # was given (those already in flight may drive), plus the dead time.  Without one: as soon as it stops.
        dead = model.dead_steps
        pushed = 0 if dead else -1
        for n in range(1, self.max_steps + 1):
            if n == 1 and first is not None:
                action = first
            elif reached:
                action = self._escape_action(escape, v)
            else:
                action, reached = self._ramp_action(escape, v, model.applied_mps2, friction)
            pushed = n if dead and action > 0.0 else pushed
            v = max(0.0, v + model.acceleration_mps2(action, v) * step)
            x += v * step
            still = v <= 0.0 and n > pushed + dead
            if n + age > grown:  # look farther: the movers' reach grows in place (cached for this state)
                grown = min(self.max_steps + age, 2 * grown)
                reach = [mover.reach(step, grown, r) for mover, r in zip(movers, reach)]
            anywhere, pending = False, False
            j = n - 1 + age
            for mover, (slow, fast) in zip(movers, reach):
                if mover.follows:  # the car ahead: met when the ego gains ego_near_m on its slowest future
                    if mover.ego_near_m - (x - slow[j]) < MARGIN_M:
                        return True, v
                    pending = pending or not still  # decided once the ego stands behind it (it never backs up)
                    continue
                ego_in = mover.ego_near_m - x < MARGIN_M and mover.ego_far_m - x > -MARGIN_M
                if ego_in and mover.near_m - fast[j] < MARGIN_M and mover.far_m - slow[j] > -MARGIN_M:
                    return True, v
                anywhere = anywhere or ego_in
                # undecided while the ego has not left this stretch and the slowest future has not either
                pending = pending or (mover.ego_far_m - x > -MARGIN_M and mover.far_m - slow[j] > -MARGIN_M)
            if not pending:
                return False, 0.0  # the ego or the mover has left each box
            if still and not anywhere and not throttle:
                return False, 0.0  # stopped short of the box, and held there
        return True, v  # undecided within the horizon: not an escape

    def surely_stops_short(self, threat: FilterState) -> bool:
        """A closed-form bound, no simulation: whatever the next action, the brake escape then stops before the box.

        One step of at most the full drive (speed v₁), then the brake's ramp from at most the full drive down to the
        brake's (or the grip's) deceleration b, in τ = (drive + b)/J, the speed at most v₁ + drive²/(2J) = vₚ,
        then at least b every step: the ego covers at most v₁·Δt + vₚ·(τ + Δt) + vₚ²/(2b) (without the ramp,
        v₁·Δt + v₁²/(2b)).  Without actuator lag only (a lagged brake builds up).  Only the box nearest the ego
        counts (the foe's; scenario 1's safety distance).
        """
        if self._lagged or self._slow_brake:
            return False
        drive = self.vehicle.max_drive_mps2
        v1 = threat.ego_speed + drive * self.step_s
        friction = threat.friction if self.friction is None else self.friction
        brake = brake_limit_mps2(self.vehicle, friction)
        if self.jerk_mps3 is None:
            needed = v1 * self.step_s + v1 * v1 / (2.0 * brake)
        else:
            peak = v1 + drive * drive / (2.0 * self.jerk_mps3)
            needed = v1 * self.step_s + peak * ((drive + brake) / self.jerk_mps3 + self.step_s) + peak * peak / (2.0 * brake)
        nearest = min((m.ego_near_m for m in self._movers(threat)), default=threat.ego_near_m)
        return nearest > needed + MARGIN_M

    def keeps_escape(self, threat: FilterState, action: float) -> bool:
        """Whether, after one step of ``action``, some escape still avoids the collision."""
        return self.surely_stops_short(threat) or any(not self.rollout(threat, action, e)[0] for e in ESCAPES)

    def best_escape(self, threat: FilterState, proposed: float) -> float | None:
        """The whole escape to apply now (``search`` off): of those that avoid the collision, the nearest to
        ``proposed``; None if none does."""
        options = []
        for escape in ESCAPES:
            if not self.rollout(threat, None, escape)[0]:
                action = self.first_action(threat, escape)
                options.append((abs(action - proposed), action))
        return min(options)[1] if options else None

    def nearest_safe(self, threat: FilterState, proposed: float) -> float | None:
        """The action nearest to ``proposed`` that still leaves an escape: for each escape left from now, a bisection
        between its first step (certified: it is the escape) and ``proposed`` (not certified), each candidate
        certified by one step of it, then that escape; the nearest wins.  None if no escape is left."""
        best = None
        for escape in ESCAPES:
            if self.rollout(threat, None, escape)[0]:
                continue
            safe, unsafe = self.first_action(threat, escape), proposed
            for _ in range(SEARCH_STEPS):
                middle = 0.5 * (safe + unsafe)
                if self.rollout(threat, middle, escape)[0]:
                    unsafe = middle
                else:
                    safe = middle
            if best is None or abs(safe - proposed) < abs(best - proposed):
                best = safe
        return best

    def filter(self, action: float, info: dict, i: int | None = None) -> tuple[float, bool]:
        """(the action to apply, whether it overrode ``action``) for the state in ``info``.

        The strongest certificate left decides: this filter's (the bounded foe); where it has no escape at all, each
        of :attr:`fallbacks` in turn (the foe keeping its speed, with the ramp, then without: one when the brake lags;
        where the scenario judges at contact, then the same against the bodies themselves; :meth:`constant_speed`
        has none), so a case the set makes hopeless is still guarded as the
        constant-speed filter guards it.  Once an escape for the set exists it
        stays (the guarantee), and this filter alone decides from then on."""
        action = float(min(1.0, max(-1.0, action)))
        for level in (self, *self.fallbacks):
            threat = level.threat(info, i)
            if threat is None:  # nothing to avoid (a smaller set of futures reaches no more)
                return action, False
            if level.keeps_escape(threat, action):
                return action, False
            applied = level.nearest_safe(threat, action) if level.search else level.best_escape(threat, action)
            if applied is not None:
                return applied, True
        return action, False  # no escape is left at all: nothing to certify, the proposer may know a way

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
    model against the one foe the case plays: its ``foe_accel`` from ``info["case"]``, else its constant speed; the
    oracle asks this where an episode ended at high speed before the collision it was heading for; a collision as the
    scenario judges it, within the safety distance or at contact)."""
    accel = (info.get("case") or {}).get("foe_accel")
    contact = scenario.episode.collision_at == "contact"
    if accel:
        shield = Shield(scenario, foe_accel_mps2=(accel, accel), jerk_mps3=None, search=False, contact=contact)
    else:
        shield = Shield.constant_speed(scenario, contact=contact)
    threat = shield.threat(info)
    return threat is not None and shield.rollout(threat, None, escape)[0]
