"""Responsibility-Sensitive Safety (Shalev-Shwartz, Shammah & Shashua 2017) through Intel's ``ad-rss`` library.

``ad-rss`` (``pip install 'abts[rss]'``) checks a world model of road segments and the cars on them and
answers with the *proper response*: the range of longitudinal accelerations the ego may use now.  abts
builds that world model every step from the state the environment reports, read as the safety filter
reads it (:func:`abts.control.shield.filter_state`, which refuses an ``info`` that lacks a key):

* scenario 1 is RSS's *same direction* case: a stopped leader at the safety distance before the
  obstacle (breaching it is the collision);
* the intersection and the pedestrian are RSS's intersection case with the **foe having priority**
  (the crossing car ignores the ego's right of way; a person on the road has it): each on its own
  road, the conflict area being the safety box along each path.  While the foe is in the box, it is a
  stopped leader at the box's edge instead: across the ego's lane it does not move along it, and
  RSS's intersection logic, fed a foe already inside, answers "safe" to an ego driving in after it.
  With the ego given priority RSS would never brake for a car that ignores it.

The parameters are RSS's: the ego may still accelerate at ``accel_max`` for the response time ρ, then
brakes at least ``brake_min``; a leader brakes at most ``brake_max``.  abts's defaults
(:data:`DEFAULT_DYNAMICS`) are the vehicle's full drive, its full brake within the road's grip for both
brakes, and ρ = 0.2 s, chosen on the static obstacle (docs/experiments.md).  ``ad-rss``'s safe distance is
the closed form v·ρ + a·ρ²/2 + (v + ρ·a)²/(2·b_min) (tests/test_rss.py).

RSS is no safety filter for the intersection: the cases start inside its safe distance, and RSS keeps a
safe state but does not recover one; it knows no escape by crossing first; and its promise rests on the
foe's proper response, while abts's crossing car ignores the ego.

Two users: the ``rss`` baseline (drive at the case's speed within RSS's range) and the ``+rss`` filter,
which clamps any policy's acceleration to that range.  The check is stateful (RSS remembers the last
safe state of each pair), so each episode gets a fresh monitor.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from abts.control.shield import FilterState, filter_state
from abts.world.scenario import Scenario
from abts.world.vehicle import action_for_acceleration, brake_limit_mps2, commanded_mps2, split_action
from abts.xp import scalar

_EGO, _FOE = 0, 1


def _library():
    try:
        with warnings.catch_warnings():  # its two bindings both register one vector converter, and say so
            warnings.simplefilter("ignore", RuntimeWarning)
            import ad_rss
    except ImportError:
        raise ImportError("the rss policies need Intel's ad-rss library: pip install 'abts[rss]'") from None
    ad_rss.rss.core.setLogLevel("off")  # it logs every dangerous state at info level
    return ad_rss


@dataclass(frozen=True)
class Dynamics:
    """RSS's parameters for the ego and the foe (accelerations as positive magnitudes, m/s²)."""

    response_time_s: float = 0.2
    """Ours: two control steps, shorter than RSS's textbook 0.5 s, which lets the static cases that start closer
    than its safe distance collide (RSS only keeps a safe state, it does not recover one)."""
    accel_max_mps2: float | None = None
    """Acceleration during the response time; None: the vehicle's full drive."""
    brake_min_mps2: float | None = None
    """Braking the ego is sure to apply after the response time; None: the full brake within the road's grip
    (an automated brake applies it)."""
    brake_max_mps2: float | None = None
    """Hardest braking a leader may apply; None: the vehicle's full brake, within the road's grip."""


DEFAULT_DYNAMICS = Dynamics()


class RssMonitor:
    """One episode's ``ad-rss`` checker: :meth:`allowed_mps2` gives the proper response's acceleration range."""

    def __init__(self, scenario: Scenario, dynamics: Dynamics = DEFAULT_DYNAMICS):
        self.ad = _library()
        self.scenario, self.vehicle, self.dynamics = scenario, scenario.vehicle, dynamics
        self.reset()

    def reset(self) -> None:
        self._check = self.ad.rss.core.RssCheck()
        self._time_index = 0

    # -- the world model ------------------------------------------------------------------------

    def _rss_dynamics(self, friction: float):
        P, W = self.ad.physics, self.ad.rss.world
        d, v = self.dynamics, self.vehicle
        brake_max = d.brake_max_mps2 or brake_limit_mps2(v, friction)
        dyn = W.RssDynamics()
        dyn.alpha_lon.accel_max = P.Acceleration(d.accel_max_mps2 or v.max_drive_mps2)
        brake_min = min(d.brake_min_mps2 or brake_max, brake_max)
        dyn.alpha_lon.brake_min = P.Acceleration(-brake_min)
        dyn.alpha_lon.brake_max = P.Acceleration(-brake_max)
        dyn.alpha_lon.brake_min_correct = P.Acceleration(-brake_min)
        dyn.alpha_lat.accel_max = P.Acceleration(0.2)  # lateral values: unused in one dimension, but checked
        dyn.alpha_lat.brake_min = P.Acceleration(-0.8)
        dyn.lateral_fluctuation_margin = P.Distance(0.0)
        dyn.response_time = P.Duration(d.response_time_s)
        dyn.max_speed_on_acceleration = P.Speed(100.0)  # 0 would silently drop the response-time acceleration
        dyn.min_longitudinal_safety_distance = P.Distance(0.0)  # the gaps given are to where the collision begins
        u = dyn.unstructured_settings  # unused here, but NaN by default and then the input check fails
        u.pedestrian_turning_radius, u.drive_away_max_angle = P.Distance(2.0), P.Angle(2.4)
        u.vehicle_yaw_rate_change, u.vehicle_min_radius = P.AngularAcceleration(0.3), P.Distance(3.5)
        u.vehicle_trajectory_calculation_step = P.Duration(0.2)
        return dyn

    def _segment(self, seg_id: int, kind, length_m: float, width_m: float):
        P, W = self.ad.physics, self.ad.rss.world
        lane = W.LaneSegment()
        lane.id, lane.driving_direction = seg_id, W.LaneDrivingDirection.Positive
        lane.length.minimum = lane.length.maximum = P.Distance(length_m)
        lane.width.minimum = lane.width.maximum = P.Distance(width_m)
        road = W.RoadSegment()
        road.type = kind
        road.lane_segments.append(lane)
        return road

    def _object(self, object_id: int, speed_mps: float, regions, length_m: float, width_m: float):
        P, W = self.ad.physics, self.ad.rss.world
        o = W.Object()
        o.object_id = object_id
        o.object_type = W.ObjectType.EgoVehicle if object_id == _EGO else W.ObjectType.OtherVehicle
        o.velocity.speed_lon_min = o.velocity.speed_lon_max = P.Speed(speed_mps)
        o.velocity.speed_lat_min = o.velocity.speed_lat_max = P.Speed(0.0)
        s = o.state  # used by RSS's unstructured checks only; NaN by default fails the input check
        s.yaw, s.yaw_rate, s.steering_angle = P.Angle(0.0), P.AngularVelocity(0.0), P.Angle(0.0)
        s.dimension.length, s.dimension.width = P.Distance(length_m), P.Distance(width_m)
        s.center_point.x = s.center_point.y = P.Distance(0.0)
        s.speed_range.minimum = s.speed_range.maximum = P.Speed(speed_mps)
        for region in regions:
            o.occupied_regions.append(region)
        return o

    def _region(self, seg_id: int, start: float, end: float, lateral: tuple[float, float]):
        P, W = self.ad.physics, self.ad.rss.world
        r = W.OccupiedRegion()
        r.segment_id = seg_id
        r.lon_range.minimum, r.lon_range.maximum = P.ParametricValue(start), P.ParametricValue(end)
        r.lat_range.minimum, r.lat_range.maximum = P.ParametricValue(lateral[0]), P.ParametricValue(lateral[1])
        return r

    def _road(self, first_id: int, near_m: float, box_m: float, length_m: float, width_m: float):
        """The ego's or the foe's road: approach, the conflict area (the safety box along its path), exit; and its
        body on it."""
        W = self.ad.rss.world
        lane_w = max(self.scenario.road.lane_width_m, width_m + 0.2)
        lateral = ((lane_w - width_m) / 2 / lane_w, (lane_w + width_m) / 2 / lane_w)
        approach = max(near_m, 0.0) + length_m + 1.0
        bounds = [(-approach, 0.0), (0.0, box_m), (box_m, box_m + length_m + 20.0)]
        kinds = [W.RoadSegmentType.Normal, W.RoadSegmentType.Intersection, W.RoadSegmentType.Normal]
        front, road, regions = -near_m, W.RoadArea(), []
        for seg_id, (a, b), kind in zip(range(first_id, first_id + 3), bounds, kinds):
            road.append(self._segment(seg_id, kind, b - a, lane_w))
            lo, hi = max(front - length_m, a), min(front, b)
            if hi > lo:
                regions.append(self._region(seg_id, (lo - a) / (b - a), (hi - a) / (b - a), lateral))
        return road, regions

    def _constellation(self, threat: FilterState):
        W = self.ad.rss.world
        v, c = self.vehicle, W.Constellation()
        if self.scenario.is_static or threat.foe_near_m < 0.0 < threat.foe_far_m:
            # A stopped leader at the box's edge: the obstacle (its safety distance), or the foe in the ego's path,
            # which along the ego's lane does not move.
            gap = threat.ego_near_m
            lane_w = self.scenario.road.lane_width_m
            lateral = ((lane_w - v.width_m) / 2 / lane_w, (lane_w + v.width_m) / 2 / lane_w)
            total = 2 * v.length_m + max(gap, 0.0) + 1.0
            c.constellation_type = W.ConstellationType.SameDirection
            c.ego_vehicle = self._object(
                _EGO, threat.ego_speed, [self._region(1, 0.0, v.length_m / total, lateral)], v.length_m, v.width_m
            )
            lead = (v.length_m + max(gap, 0.0)) / total
            c.object = self._object(
                _FOE, 0.0, [self._region(1, lead, lead + v.length_m / total, lateral)], v.length_m, v.width_m
            )
            c.ego_vehicle_road.append(self._segment(1, W.RoadSegmentType.Normal, total, lane_w))
            return c
        foe_length, foe_width = self._foe_body()
        ego_box = threat.ego_far_m - threat.ego_near_m - v.length_m
        foe_box = threat.foe_far_m - threat.foe_near_m - foe_length
        ego_road, ego_regions = self._road(10, threat.ego_near_m, ego_box, v.length_m, v.width_m)
        foe_road, foe_regions = self._road(20, threat.foe_near_m, foe_box, foe_length, foe_width)
        c.constellation_type = W.ConstellationType.IntersectionObjectHasPriority
        c.ego_vehicle = self._object(_EGO, threat.ego_speed, ego_regions, v.length_m, v.width_m)
        c.object = self._object(_FOE, threat.foe_speed, foe_regions, foe_length, foe_width)  # ad-rss's "object"
        c.ego_vehicle_road, c.intersecting_road = ego_road, foe_road
        return c

    def _foe_body(self) -> tuple[float, float]:
        """(length along its path, width) of the foe: the crossing car, or the pedestrian walking across."""
        if self.scenario.kind == "pedestrian":
            street = self.scenario.street
            return street.pedestrian_depth_m, street.pedestrian_width_m
        return self.vehicle.length_m, self.vehicle.width_m

    def allowed_mps2(self, threat: FilterState | None) -> tuple[float, float]:
        """The proper response's longitudinal acceleration range [low, high] (m/s²); the whole range without a threat."""
        if threat is None:
            return -math.inf, math.inf
        ad = self.ad
        c = self._constellation(threat)
        dyn = self._rss_dynamics(threat.friction)
        c.ego_vehicle_rss_dynamics = c.object_rss_dynamics = dyn
        world = ad.rss.world.WorldModel()
        self._time_index += 1
        world.time_index = self._time_index
        world.default_ego_vehicle_rss_dynamics = dyn
        world.constellations.append(c)
        response = ad.rss.state.ProperResponse()
        if not self._check.calculateProperResponse(
            world, ad.rss.core.RssSituationSnapshot(), ad.rss.state.RssStateSnapshot(), response
        ):
            raise RuntimeError(f"ad-rss refused the world model of {threat}")
        if response.is_safe:
            return -math.inf, math.inf
        allowed = response.acceleration_restrictions.longitudinal_range
        return float(allowed.minimum.mAcceleration), float(allowed.maximum.mAcceleration)


def _threat(scenario: Scenario, state: FilterState) -> FilterState | None:
    """The state as RSS needs it: None when no threat is seen, or the ego is already in the box (RSS's
    intersection model has the ego approach the conflict area; once inside, only crossing on is left)."""
    if not state.conflict_possible() or (not scenario.is_static and state.ego_near_m < 0.0):
        return None
    return state


class RssShield:
    """RSS as a safety filter (``P+rss``, with :class:`abts.control.shield.Shielded`): the proposed action's acceleration
    is clamped to the proper response's range; :meth:`filter` has :class:`abts.control.shield.Shield`'s interface."""

    def __init__(self, scenario: Scenario):
        self.scenario, self.vehicle = scenario, scenario.vehicle
        self.monitor = RssMonitor(scenario)

    def reset(self) -> None:
        self.monitor.reset()

    def filter(self, action: float, info: dict) -> tuple[float, bool]:
        """(the action to apply, whether it overrode ``action``)."""
        proposed = float(np.clip(action, -1.0, 1.0))
        state = filter_state(self.scenario, info)
        low, high = self.monitor.allowed_mps2(_threat(self.scenario, state))
        v, friction = state.ego_speed, state.friction
        accel = float(commanded_mps2(self.vehicle, *split_action(proposed, scalar), v, scalar, friction))
        if low <= accel <= high:
            return proposed, False
        return action_for_acceleration(self.vehicle, min(max(accel, low), high), v, friction), True


class Rss:
    """The ``rss`` baseline: drive at the case's initial speed (gain 1/s, up to 2 m/s²), within RSS's range."""

    GAIN_PER_S = 1.0
    CRUISE_ACCEL_MPS2 = 2.0

    def __init__(self, scenario: Scenario):
        self.scenario, self.vehicle = scenario, scenario.vehicle
        self.monitor = RssMonitor(scenario)
        self.desired_mps = 0.0

    def reset(self, case, info: dict) -> None:
        self.monitor.reset()
        self.desired_mps = case.ego_speed

    def act(self, obs, info: dict, view) -> float:
        state = filter_state(self.scenario, info)
        v = state.ego_speed
        low, high = self.monitor.allowed_mps2(_threat(self.scenario, state))
        cruise = float(np.clip(self.GAIN_PER_S * (self.desired_mps - v), -self.CRUISE_ACCEL_MPS2, self.CRUISE_ACCEL_MPS2))
        return action_for_acceleration(self.vehicle, min(max(cruise, low), high), v, state.friction)
