"""The libsumo stepper: the only module of abts that imports ``libsumo``.

It runs one headless SUMO simulation holding one or more copies of a scenario
(see :mod:`abts.world.generate`), places each copy's cars at a case's exact distances and
speeds, commands every ego with an acceleration each step, and hands back plain
NumPy arrays.  Everything else in abts sees plain Python values.

SUMO facts this relies on (checked on SUMO 1.28; docs/design.md has the set-up):

* a vehicle given to ``vehicle.add`` is inserted at the next ``simulationStep``,
  at its ``departPos`` and ``departSpeed``, without moving in that step; a fast
  departure close to a junction is refused unless ``insertionChecks`` is ``none``,
  and one closer to a stopped car than its braking distance plus one second
  unless ``--emergency-insert`` is on;
* with speed mode 32, ``setAcceleration(id, a, step)`` gives exactly ``a`` for the
  step (no safe-speed, deceleration or right-of-way capping) and the position then
  advances by the new speed × step; ``setSpeed`` holds a speed until released;
* SUMO's defaults (1 s steps, teleport on collision, no junction collisions) do
  not suit this project and are overridden below.

libsumo runs one simulation per process and is not thread-safe.  A stepper that
starts takes the process's simulation over; a stepper whose simulation was taken
over raises a clear error when used again.

With ``gui=True`` libsumo runs ``sumo-gui`` (from the eclipse-sumo wheel) instead: the
same simulation, stepped by the same calls, drawn live.  sumo-gui cannot reload
(``libsumo.load`` is not implemented for it, SUMO 1.28), so such a stepper records no
FCD; its episodes replace the cars in the one running simulation.  Two more facts of
libsumo under sumo-gui (SUMO 1.28):

* ``libsumo.start`` returns once the window's thread has the network, before that thread
  has read the route file (the vehicle types) and started the simulation: a car added at
  once may find no type.  The first step waits for both, so a GUI stepper takes it
  before it places any car;
* ``libsumo.close`` tells the window's event loop to stop but does not wake it, and then
  waits for it: once the window has drawn the last step its loop sleeps until the next
  X event, and the wait can last for ever (the likelier, the longer sumo-gui's ``--delay``
  lets it rest between steps).  A process that has no SUMO output to finish can end
  without closing instead (:func:`abts.evaluate.runner.run_in_window`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import libsumo
import numpy as np

from abts.world import lead, pedestrian, targets
from abts.world.case import Case, foe_speed_after, stop_distances
from abts.world.generate import GUI_WINDOW_SIZE, PEDESTRIAN_TYPE, REAL_TIME_DELAY_MS
from abts.world.kerb_start import KerbStart
from abts.world.network import Network
from abts.world.scenario import Scenario
from abts.world.sites import CarPath, Site
from abts.world.sumo_programs import sibling, sumo_binary

# The per-step calls go straight to libsumo's compiled functions: the Python wrappers in front
# of them (a static method each, and a step-listener manager around simulationStep, which
# abts does not use) cost about as much as the calls themselves (docs/performance.md).
_native = getattr(libsumo, "_libsumo", None)


def _fast(name: str, fallback):
    return getattr(_native, name, fallback)


_position = _fast("vehicle_getPosition", libsumo.vehicle.getPosition)
_speed = _fast("vehicle_getSpeed", libsumo.vehicle.getSpeed)
_angle = _fast("vehicle_getAngle", libsumo.vehicle.getAngle)
_distance = _fast("vehicle_getDistance", libsumo.vehicle.getDistance)
_set_acceleration = _fast("vehicle_setAcceleration", libsumo.vehicle.setAcceleration)
_simulation_step = _fast("simulation_step", libsumo.simulationStep)
_person_position = _fast("person_getPosition", libsumo.person.getPosition)
_person_speed = _fast("person_getSpeed", libsumo.person.getSpeed)
_person_angle = _fast("person_getAngle", libsumo.person.getAngle)
SPEED_MODE_NO_CHECKS = 32
_owner: SumoStepper | None = None


class SimulationTakenOver(RuntimeError):
    """libsumo's single simulation now belongs to another stepper in this process."""


@dataclass(slots=True)
class Readings:
    """State of every copy after a step: arrays of shape (K,) (plain floats from a scalar stepper),
    in SUMO coordinates (x east, y north).

    ``foe`` is the crossing car (its front bumper), the pedestrian or the car ahead (its rear bumper, and its route
    coordinate too), and in scenario 1 the obstacle that
    takes its place (the stopped car's rear bumper, or the stop line); positions in m, speeds in m/s, headings in radians
    counter-clockwise from east.  ``ego_route_m`` and ``foe_route_m`` are the front
    bumpers' route coordinates along their site's paths (:class:`abts.world.sites.CarPath`; the
    obstacle's for scenario 1), and ``path_end`` says the ego is about to reach the end of
    its path (its episode must end: a network's edge of the map, long after the junction).
    """

    ego_x: np.ndarray
    ego_y: np.ndarray
    ego_speed: np.ndarray
    ego_heading: np.ndarray
    foe_x: np.ndarray
    foe_y: np.ndarray
    foe_speed: np.ndarray
    foe_heading: np.ndarray
    sumo_collision: np.ndarray
    ego_route_m: np.ndarray
    foe_route_m: np.ndarray
    path_end: np.ndarray

    @classmethod
    def zeros(cls, copies: int) -> Readings:
        return cls(
            *(np.zeros(copies) for _ in range(8)),
            np.zeros(copies, bool),
            np.zeros(copies),
            np.zeros(copies),
            np.zeros(copies, bool),
        )


def _take_over() -> None:
    """Close the simulation a stepper of this process runs (libsumo runs one); that stepper then refuses to go on."""
    previous = _owner
    if previous is not None:
        previous.close()
        previous._taken_over = True


def sumo_version() -> str:
    return (
        ".".join(str(v) for v in libsumo.__version__) if isinstance(libsumo.__version__, tuple) else str(libsumo.__version__)
    )


def _heading_from_sumo(angle_deg):
    """SUMO's angle (degrees, clockwise from north) as radians counter-clockwise from east (floats or arrays)."""
    return (90.0 - angle_deg) * (math.pi / 180.0)


class SumoStepper:
    """One libsumo simulation holding ``network.copies`` independent scenario copies."""

    def __init__(
        self,
        network: Network,
        scenario: Scenario,
        seed: int = 0,
        scalar: bool = False,
        gui: bool = False,
        gui_delay_ms: float = REAL_TIME_DELAY_MS,
    ):
        """``gui``: run in sumo-gui, waiting ``gui_delay_ms`` per simulated second (its ``--delay``; 1000: real time)."""
        self.network, self.scenario, self.seed = network, scenario, seed
        self.gui, self.gui_delay_ms = gui, gui_delay_ms
        self.copies = network.copies
        if scalar and self.copies != 1:
            raise ValueError(f"{network.path}: scalar readings need a single-copy network, not {self.copies} copies")
        self.scalar = scalar
        self._fcd_path: str | None = None
        self._running = self._taken_over = False
        k = self.copies
        self.readings = Readings.zeros(k)
        self._ego = [f"ego.{i}" for i in range(k)]
        other = {"static_obstacle": "obstacle", "lead_vehicle": "lead"}.get(scenario.kind, "foe")
        self._other = [f"{other}.{i}" for i in range(k)]
        self._has_other_vehicle = scenario.kind in ("static_obstacle", "intersection", "lead_vehicle")
        self._walker = scenario.kind == "pedestrian"
        self._persons = [f"pedestrian.{i}" for i in range(k)]
        self._parked = [f"parked.{i}" for i in range(k)]
        self._parked_present = [False] * k
        self._kerb: dict[int, KerbStart] = {}
        """Copies whose pedestrian stands until the ego's time to its walking line reaches the case's step_out_ttc_s."""
        self._placed = [False] * self.copies  # whether the copy's cars are in the simulation
        # Moving objects are read from SUMO; a stop line or a stopped car is a fixed point.
        self._foes = self._other if scenario.kind in ("intersection", "lead_vehicle") else []
        self._leads: dict[int, list] = {}
        """The lead vehicle's copies: [case, steps driven, the speed commanded last] of each car ahead
        (:meth:`_drive_leads`); its readings are its rear bumper's (:func:`abts.world.targets.rear_centre`)."""
        self.sites = [network.sites[min(copy, len(network.sites) - 1)] for copy in range(k)]
        """The site each copy plays at (its current episode's)."""
        self._obstacle_xy = [site.target_xy for site in self.sites]
        self._ego_start_m = np.zeros(k)
        self._foe_start_m = np.array([site.target_m for site in self.sites], float)
        self._ego_end_m = np.full(k, np.inf)
        self._foe_end_m = np.full(k, np.inf)
        self._target_length_m, self._target_offset_m = np.full(k, scenario.vehicle.length_m), np.zeros(k)
        """Each copy's stopped or leading target's length (:mod:`abts.world.targets`; a car: the scenario's) and offset."""
        self._foe_held = [False] * k
        self._foe_accel: dict[int, tuple[Case, float]] = {}
        """Copies whose crossing car has a ``foe_accel``: (case, the speed commanded last); the others hold theirs."""
        self._routes: dict[tuple[str, ...], str] = {}
        self._surface: dict[str, float] = {}  # lane → the μ abts set on it
        self.readings.foe_x[:], self.readings.foe_y[:] = zip(*self._obstacle_xy)

    # -- lifecycle ---------------------------------------------------------------------------

    def _sumo_args(self) -> list[str]:
        args = [
            "-n",
            str(self.network.path),
            "-r",
            str(self.network.route_file),
            "--step-length",
            f"{self.scenario.episode.step_s}",
            "--collision.action",
            "warn",  # report, do not teleport or remove
            "--collision.check-junctions",
            "true",  # the intersection's crash happens on the junction
            "--collision.mingap-factor",
            "0",
            "--time-to-teleport",
            "-1",
            # A fast car close behind the stopped one needs emergency braking by SUMO's own
            # standards; insertionChecks=none alone still refuses it (seen on SUMO 1.28).
            "--emergency-insert",
            "true",
            "--insertion-checks",
            "none",  # on other networks the vehicle parameter alone does not do (SUMO 1.28)
            "--pedestrian.striping.dawdling",
            "0",  # persons walk at exactly their speed (SUMO's default dawdles)
            "--seed",
            str(self.seed),
            "--no-step-log",
            "true",
            "--no-warnings",
            "true",
            "--duration-log.disable",
            "true",
        ]
        if self._fcd_path:
            args += ["--fcd-output", self._fcd_path, "--fcd-output.acceleration", "true"]
        return args

    def _command(self) -> list[str]:
        if not self.gui:
            return ["sumo", *self._sumo_args()]
        # --start: run without waiting for the play button; the view file frames the scenario's cars.
        view = sibling(self.network.path, ".view.xml")
        settings = ["--gui-settings-file", str(view)] if view.is_file() else []
        return [
            sumo_binary("sumo-gui"),
            *self._sumo_args(),
            *settings,
            "--window-size",
            GUI_WINDOW_SIZE,
            "--start",
            "--quit-on-end",
            "--delay",
            f"{self.gui_delay_ms:g}",
        ]

    def _ensure_running(self, resetting_all: bool = False) -> None:
        """Start the simulation if needed, taking libsumo over from another stepper.

        A stepper whose simulation was taken over refuses to go on mid-episode; once
        every copy is reset it may start a fresh simulation.
        """
        global _owner
        if self._taken_over and not resetting_all:
            raise SimulationTakenOver(
                "this abts environment's SUMO simulation was closed because another one started in this process "
                "(libsumo runs one simulation per process: use separate processes for parallel work); reset() to restart"
            )
        if self._running:
            return
        _take_over()
        libsumo.start(self._command())
        _owner, self._running, self._taken_over = self, True, False
        if self.gui:  # sumo-gui has read the route file (the cars' vehicle types) once it steps
            _simulation_step(0.0)
        self._forget_vehicles()

    def restart(self, fcd_path: str | None = None) -> None:
        """Reload the simulation from scratch (time 0, no vehicles), optionally writing FCD."""
        was_running = self._running and not self._taken_over
        if self.gui and fcd_path is not None:
            raise ValueError(
                "FCD output needs a headless simulation (sumo-gui cannot reload one); "
                "record without the GUI and replay the file with abts-view"
            )
        if self.gui and was_running:
            return  # the next episode's cars replace this one's in the running simulation
        self._fcd_path = fcd_path
        self._ensure_running(resetting_all=True)  # a fresh start already uses the new FCD path
        if was_running:
            libsumo.load(self._sumo_args())  # flushes and closes the previous FCD file
            self._forget_vehicles()

    def _forget_vehicles(self) -> None:
        """A fresh simulation holds no vehicles, and no routes added at run time."""
        self._placed = [False] * self.copies
        self._parked_present = [False] * self.copies
        self._kerb = {}
        self._routes = {}
        self._foe_accel = {}
        self._leads = {}
        self._surface = {}

    def close(self) -> None:
        global _owner
        if self._running and _owner is self:
            libsumo.close()
            _owner = None
        self._running = False
        self._fcd_path = None  # a later start must not truncate the finished FCD file

    # -- stepping ----------------------------------------------------------------------------

    def _place(self, copy: int, case: Case, site: Site) -> None:
        ego, other = self._ego[copy], self._other[copy]
        if self._placed[copy]:
            for vehicle in (ego, other) if self._has_other_vehicle else (ego,):
                libsumo.vehicle.remove(vehicle)
        self.sites[copy] = site
        ego_m, foe_m = stop_distances(self.scenario, case, site)
        if self._walker:
            self._place_pedestrian(copy, case, site)
        elif self.scenario.kind == "intersection":
            self._foe_end_m[copy] = self._add(other, site.foe, foe_m, case.foe_speed, type_id=targets.type_id(case.target))
            self._foe_start_m[copy] = site.foe.stop_m - foe_m
            libsumo.vehicle.setSpeed(other, case.foe_speed)  # held every step: it drives through regardless
            self._foe_held[copy] = False
            if case.foe_accel:  # it speeds up or brakes: a new speed every step (advance)
                self._foe_accel[copy] = (case, case.foe_speed)
            else:
                self._foe_accel.pop(copy, None)
            if site.tls:
                self._give_green(site)
        elif self.scenario.follows_lead:
            self._place_lead(copy, case, site)
        else:
            before_m = self._place_target(copy, case)
            self._obstacle_xy[copy] = xy = self._target_xy(site, self._target_offset_m[copy])
            self.readings.foe_x[copy], self.readings.foe_y[copy] = xy
            self._foe_start_m[copy] = site.target_m
            if self._has_other_vehicle:  # the stopped car (or its target), its rear bumper at the site's target
                self._add(other, site.ego, before_m, 0.0, type_id=targets.type_id(case.target))
                libsumo.vehicle.setSpeed(other, 0.0)
        self._ego_start_m[copy] = site.ego.stop_m - ego_m
        self._ego_end_m[copy] = self._add(ego, site.ego, ego_m, case.ego_speed, type_id="ego_type")
        self._set_surface(site.ego, case.friction)
        self._placed[copy] = True

    def _place_target(self, copy: int, case: Case) -> float:
        """Remember the copy's target's length and offset; how far before the stop line its front goes (0: a car's)."""
        length = self._target_length_m[copy] = targets.length_m(self.scenario, case.target)
        self._target_offset_m[copy] = case.target_offset_m or 0.0
        return self.scenario.vehicle.length_m - length

    @staticmethod
    def _target_xy(site: Site, offset_m: float) -> tuple[float, float]:
        """A stopped target's rear centre, ``offset_m`` left of the site's point (the lane's heading from SUMO)."""
        if not offset_m:
            return site.target_xy
        index, pos_m = site.ego.depart(site.ego.stop_m - site.target_m)
        back = pos_m - 1.0 if pos_m >= 1.0 else pos_m  # a rear at the lane's start: its direction from just after
        edge, lane = site.ego.edges[index], site.ego.lanes[index]
        (x0, y0), (x1, y1) = (libsumo.simulation.convert2D(edge, p, lane) for p in (back, back + 1.0))
        return tuple(float(v) for v in targets.rear_centre(*site.target_xy, math.atan2(y1 - y0, x1 - x0), 0.0, offset_m))

    def _place_lead(self, copy: int, case: Case, site: Site) -> None:
        """The car ahead (or its target), its rear bumper at the site's target (a car's front on the path's stop
        line), at its speed; read by its rear bumper, so its route coordinate starts at the target."""
        before_m, kind = self._place_target(copy, case), targets.type_id(case.target)
        end_m = self._add(self._other[copy], site.ego, before_m, case.lead_speed, type_id=kind)
        self._foe_end_m[copy] = end_m - self._target_length_m[copy]
        self._foe_start_m[copy] = site.target_m
        libsumo.vehicle.setSpeed(self._other[copy], case.lead_speed)
        self._foe_held[copy] = False
        self._leads[copy] = [case, 0, case.lead_speed]

    def _drive_leads(self, place: dict) -> None:
        """Each car ahead's speed for this step: its case's profile at the step's end (:func:`abts.world.lead.speed_after_mps`;
        SUMO, speed mode 32, drives exactly it and moves the car by it × step).  A car just placed is inserted this step
        without moving, so its profile's clock starts on the next."""
        step = self.scenario.episode.step_s
        for copy, entry in self._leads.items():
            if copy in place or self._foe_held[copy]:
                continue
            case = entry[0]
            entry[1] += 1
            speed = lead.speed_after_mps(case.lead_speed, case.lead_decel, case.lead_brake_at_s, entry[1], step)
            if speed != entry[2]:
                libsumo.vehicle.setSpeed(self._foes[copy], speed)
                entry[2] = speed

    def _place_pedestrian(self, copy: int, case: Case, site: Site) -> None:
        """The case's pedestrian on its footpath, walking across at its speed; with ``occluded`` the parked car too."""
        person, walk = self._persons[copy], site.walk
        if self._placed[copy] and person in libsumo.person.getIDList():
            libsumo.person.remove(person)
        out_m = pedestrian.start_on_footpath_m(self.scenario, case)
        near, far, length = walk.near_footpath, walk.far_footpath, walk.footpath_length_m
        if case.pedestrian_side == "near":  # the near footpath runs towards the street, the far one away from it
            route, pos_m, arrival_m = [near, far], length - out_m, length
        else:
            route, pos_m, arrival_m = [far, near], out_m, 0.0
        if case.step_out_ttc_s is not None:
            self._place_kerb_start(copy, case, site)
        else:
            self._kerb.pop(copy, None)
            libsumo.person.add(person, route[0], pos_m, depart=-3, typeID=PEDESTRIAN_TYPE)  # -3: now
            # The stage's speed, not person.setSpeed: that gives the person a vType of its own, which FCD replay
            # cannot load.
            libsumo.person.appendWalkingStage(person, route, arrival_m, speed=case.pedestrian_speed)
        if self._parked_present[copy]:
            libsumo.vehicle.remove(self._parked[copy])
            self._parked_present[copy] = False
        if case.occluded:
            front_m = walk.parking_line_m + pedestrian.parked_front_m(self.scenario)
            libsumo.vehicle.add(
                self._parked[copy],
                self._route_for((walk.parking_edge,)),
                typeID="other_type",
                departLane=str(walk.parking_lane),
                departPos=f"{front_m:.6f}",
                departSpeed="0",
            )
            libsumo.vehicle.setSpeedMode(self._parked[copy], SPEED_MODE_NO_CHECKS)
            libsumo.vehicle.setSpeed(self._parked[copy], 0.0)
            self._parked_present[copy] = True

    def _place_kerb_start(self, copy: int, case: Case, site: Site) -> None:
        """A kerb-start pedestrian: added on its footpath with a waiting stage (it never walks by SUMO's model) and
        moved to where it stands (``person.moveToXY``, free placement); :meth:`_walk_kerb_starts` moves it from then on.
        """
        person, walk = self._persons[copy], site.walk
        pos_m = walk.footpath_length_m if case.pedestrian_side == "near" else 0.0  # the footpath's end at the street
        footpath = walk.near_footpath if case.pedestrian_side == "near" else walk.far_footpath
        libsumo.person.add(person, footpath, pos_m, depart=-3, typeID=PEDESTRIAN_TYPE)
        libsumo.person.appendWaitingStage(person, 1e6)
        kerb = self._kerb[copy] = KerbStart.of(self.scenario, case, site)
        libsumo.person.moveToXY(person, "", *kerb.xy(0.0), kerb.sumo_angle_deg, keepRoute=2)

    def _walk_kerb_starts(self) -> None:
        """Every kerb-start pedestrian where it is at the end of this step: standing, or stepping out (its state is
        judged on the readings after each step, :meth:`_check_kerb_starts`)."""
        if not self._kerb:
            return
        end_s = libsumo.simulation.getTime() + self.scenario.episode.step_s
        for copy, kerb in self._kerb.items():
            x, y = kerb.xy(kerb.walked_m(end_s))
            libsumo.person.moveToXY(self._persons[copy], "", x, y, kerb.sumo_angle_deg, keepRoute=2)

    def _check_kerb_starts(self, ego_route_m, ego_speed) -> None:
        """Start the kerb-start pedestrians whose ego's time to the walking line (distance over its current speed) has
        fallen to their ``step_out_ttc_s``, and give each reading its speed and heading (it is moved by hand, so
        SUMO's own speed of it says nothing)."""
        now_s = libsumo.simulation.getTime()
        r = self.readings
        for copy, kerb in self._kerb.items():
            route_m, speed = (ego_route_m, ego_speed) if self.scalar else (ego_route_m[copy], ego_speed[copy])
            if kerb.started_s is None:
                to_line_m = kerb.line_m - route_m
                if to_line_m <= 0.0 or (speed > 0.0 and to_line_m / speed <= kerb.case.step_out_ttc_s):
                    kerb.started_s = now_s
            if not self.scalar:
                r.foe_speed[copy], r.foe_heading[copy] = kerb.speed_mps(now_s), kerb.heading

    def _route_for(self, edges: tuple[str, ...]) -> str:
        route = self._routes.get(edges)
        if route is None:  # one route per distinct edge list, added once per simulation
            route = self._routes[edges] = f"abts_route.{len(self._routes)}"
            libsumo.route.add(route, list(edges))
        return route

    def _add(self, vehicle: str, path: CarPath, to_stop_m: float, speed_mps: float, type_id: str = "other_type") -> float:
        """Insert a car ``to_stop_m`` before its path's stop line; returns the path's end (route coordinate)."""
        index, lane_pos_m = path.depart(to_stop_m)
        route = self._route_for(path.edges[index:])
        libsumo.vehicle.add(
            vehicle,
            route,
            typeID=type_id,
            departLane=str(path.lanes[index]),
            departPos=f"{lane_pos_m:.6f}",
            departSpeed=f"{speed_mps:.6f}",
        )
        libsumo.vehicle.setParameter(vehicle, "insertionChecks", "none")
        libsumo.vehicle.setSpeedMode(vehicle, SPEED_MODE_NO_CHECKS)
        libsumo.vehicle.setLaneChangeMode(vehicle, 0)
        return path.edge_start_m[-1] + path.edge_length_m[-1]

    def _set_surface(self, path: CarPath, friction: float) -> None:
        """The road's μ on the lanes the ego drives, so the network and sumo-gui show the surface.

        SUMO itself brakes no differently for it (abts's vehicle model applies μ); set only when it changes.
        """
        for edge, lane in zip(path.edges, path.lanes):
            lane_id = f"{edge}_{lane}"
            if self._surface.get(lane_id) != friction:
                libsumo.lane.setFriction(lane_id, friction)
                self._surface[lane_id] = friction

    @staticmethod
    def _give_green(site: Site) -> None:
        """The ego's light green, the foe's red (and every other link red): the foe runs its red light."""
        links = len(libsumo.trafficlight.getRedYellowGreenState(site.tls))
        state = ["r"] * links
        if 0 <= site.ego_link < links:
            state[site.ego_link] = "G"
        libsumo.trafficlight.setRedYellowGreenState(site.tls, "".join(state))

    def advance(self, accelerations_mps2=None, place: dict[int, tuple[Case, Site]] | None = None) -> Readings:
        """One simulation step: copies in ``place`` get new cars for (case, site), inserted this step (the case
        names its road's μ); the others apply their acceleration (a sequence, one per copy).  Returns the
        readings after the step: arrays of shape (K,), or plain floats for a ``scalar`` stepper."""
        place = place or {}
        self._ensure_running(resetting_all=len(place) == self.copies)
        for copy, (case, site) in place.items():
            self._place(copy, case, site)
        if accelerations_mps2 is not None:
            step = self.scenario.episode.step_s
            for copy in range(self.copies):
                if copy not in place:
                    _set_acceleration(self._ego[copy], float(accelerations_mps2[copy]), step)
            self._drive_foes(place)
            if self._leads:
                self._drive_leads(place)
        self._walk_kerb_starts()
        _simulation_step(0.0)
        if libsumo.simulation.getArrivedNumber():  # the scenario file's road lengths rule this out
            raise RuntimeError(
                f"{self.network.path}: {list(libsumo.simulation.getArrivedIDList())} reached the end "
                "of the road; lengthen [road] exit_length_m and regenerate the network"
            )
        if place and libsumo.simulation.getPendingVehicles():
            raise RuntimeError(f"{self.network.path}: SUMO did not insert {list(libsumo.simulation.getPendingVehicles())}")
        return self._read()

    def _drive_foes(self, place: dict) -> None:
        """The crossing cars with a ``foe_accel``: this step's speed, v + a·Δt within [0, top speed]
        (:func:`abts.world.case.foe_speed_after`); SUMO (speed mode 32) drives exactly it and moves the car by it × Δt.
        A car just placed is inserted this step without moving, so it starts changing speed on the next."""
        for copy, (case, speed) in self._foe_accel.items():
            if copy in place or self._foe_held[copy]:
                continue
            speed = foe_speed_after(self.scenario, case, speed)
            self._foe_accel[copy] = (case, speed)
            libsumo.vehicle.setSpeed(self._foes[copy], speed)

    def _read(self) -> Readings:
        # Plain getters, batched per variable: in libsumo they cost well under half of what
        # subscriptions do per car (subscription results are rebuilt as dicts every step).
        colliding = (
            set(libsumo.simulation.getCollidingVehiclesIDList()) if libsumo.simulation.getCollidingVehiclesNumber() else ()
        )
        egos = self._ego
        if self.scalar:  # the single environment's path: plain floats, no arrays
            ego = egos[0]
            heading = _heading_from_sumo(_angle(ego))
            speed, ego_m = _speed(ego), float(self._ego_start_m[0]) + _distance(ego)  # plain floats, not NumPy's
            if self._foes:
                foe = self._foes[0]
                other = (*_position(foe), _speed(foe), _heading_from_sumo(_angle(foe)))
                other_m = float(self._foe_start_m[0]) + _distance(foe)
                self._hold_at_end(0, other_m, other[2])
                if self._leads:
                    rear = targets.rear_centre(*other[:2], other[3], self._target_length_m[0], self._target_offset_m[0])
                    other = (*(float(v) for v in rear), *other[2:])
            elif self._walker:
                person = self._persons[0]
                other, other_m = (
                    (*_person_position(person), _person_speed(person), _heading_from_sumo(_person_angle(person))),
                    0.0,
                )
                if self._kerb:
                    self._check_kerb_starts(ego_m, speed)
                    kerb = self._kerb[0]
                    other = (*other[:2], kerb.speed_mps(libsumo.simulation.getTime()), kerb.heading)
            else:
                other, other_m = (*self._obstacle_xy[0], 0.0, heading), float(self._foe_start_m[0])
            return Readings(
                *_position(ego),
                speed,
                heading,
                *other,
                ego in colliding,
                ego_m,
                other_m,
                bool(self._ego_end_m[0] - ego_m < self._end_margin_m(speed)),
            )
        r = self.readings
        r.ego_x[:], r.ego_y[:] = zip(*[_position(v) for v in egos])
        r.ego_speed[:] = [_speed(v) for v in egos]
        r.ego_heading[:] = _heading_from_sumo(np.array([_angle(v) for v in egos]))
        r.ego_route_m[:] = self._ego_start_m + np.array([_distance(v) for v in egos])
        r.path_end[:] = self._ego_end_m - r.ego_route_m < self._end_margin_m(r.ego_speed)
        r.sumo_collision[:] = [v in colliding for v in egos] if colliding else False
        if self._foes:
            r.foe_x[:], r.foe_y[:] = zip(*[_position(v) for v in self._foes])
            r.foe_speed[:] = [_speed(v) for v in self._foes]
            r.foe_heading[:] = _heading_from_sumo(np.array([_angle(v) for v in self._foes]))
            r.foe_route_m[:] = self._foe_start_m + np.array([_distance(v) for v in self._foes])
            if self._leads:
                r.foe_x[:], r.foe_y[:] = targets.rear_centre(
                    r.foe_x, r.foe_y, r.foe_heading, self._target_length_m, self._target_offset_m
                )
            for copy in np.flatnonzero(self._foe_end_m - r.foe_route_m < self._end_margin_m(r.foe_speed)):
                self._hold_at_end(copy, r.foe_route_m[copy], r.foe_speed[copy])
        elif self._walker:
            r.foe_x[:], r.foe_y[:] = zip(*[_person_position(p) for p in self._persons])
            r.foe_speed[:] = [_person_speed(p) for p in self._persons]
            r.foe_heading[:] = _heading_from_sumo(np.array([_person_angle(p) for p in self._persons]))
            if self._kerb:
                self._check_kerb_starts(r.ego_route_m, r.ego_speed)
        else:  # the stop line, or the stopped car's rear bumper: fixed, in the ego's direction
            r.foe_heading[:] = r.ego_heading
            r.foe_route_m[:] = self._foe_start_m
        return r

    def _end_margin_m(self, speed_mps):
        """Room a car needs not to run off its path's end in the next step (m): SUMO would remove it."""
        step = self.scenario.episode.step_s
        return 2.0 * (speed_mps + 10.0 * step) * step + 1.0

    def _hold_at_end(self, copy: int, route_m: float, speed_mps: float) -> None:
        """Stop the foe before its path ends (it left the junction long before: :data:`abts.world.sites.EXIT_BEYOND_BOX_M`)."""
        if not self._foe_held[copy] and self._foe_end_m[copy] - route_m < self._end_margin_m(speed_mps):
            libsumo.vehicle.setSpeed(self._foes[copy], 0.0)
            self._foe_held[copy] = True

    def vehicle_count(self) -> int:
        self._ensure_running()
        return libsumo.vehicle.getIDCount()

    def simulation_time_s(self) -> float:
        self._ensure_running()
        return libsumo.simulation.getTime()


@dataclass(frozen=True, slots=True)
class Mover:
    """One car or person at one recorded time step (an FCD entry): where it is and on which edge."""

    kind: str
    """``vehicle`` or ``person``."""
    id: str
    type_id: str
    edge: str
    pos_m: float
    x: float
    y: float
    angle_deg: float
    """SUMO's angle: degrees clockwise from north."""


def replay(command: list[str], steps, hold: bool) -> None:
    """Replay recorded time steps in the simulation ``command`` starts (sumo-gui): every car and person is moved to
    its recorded place each step (``moveToXY``), appearing and leaving when the recording says.

    For recordings with persons: sumo-gui 1.28 crashes when its replay device moves a person (eclipse-sumo/sumo#17506),
    and moving it from here does not.  ``hold``: after the last step keep the window open, everything standing still,
    until the user closes it.
    """
    _take_over()
    libsumo.start(command)
    present: dict[str, str] = {}
    routes: set[str] = set()
    try:
        for movers in steps:
            seen = set()
            for m in movers:
                seen.add(m.id)
                if m.id not in present:
                    _add_mover(m, routes)
                    present[m.id] = m.kind
                if m.kind == "person":
                    libsumo.person.moveToXY(m.id, "", m.x, m.y, m.angle_deg, keepRoute=2)
                else:
                    libsumo.vehicle.moveToXY(m.id, "", -1, m.x, m.y, m.angle_deg, keepRoute=2)
            for gone in [i for i in present if i not in seen]:
                (libsumo.person if present.pop(gone) == "person" else libsumo.vehicle).remove(gone)
            libsumo.simulationStep()
        if hold:
            for vehicle in [i for i, kind in present.items() if kind == "vehicle"]:
                libsumo.vehicle.setSpeed(vehicle, 0.0)
            while True:  # until the window is closed
                libsumo.simulationStep()
    except (libsumo.TraCIException, libsumo.FatalTraCIError):
        if not hold:  # holding, this is the window being closed
            raise
    finally:
        libsumo.close()


def _add_mover(m: Mover, routes: set[str]) -> None:
    if m.kind == "person":
        libsumo.person.add(m.id, m.edge, m.pos_m, depart=-3, typeID=m.type_id)
        libsumo.person.appendWaitingStage(m.id, 1e6)  # moved by hand; its own plan must not walk it
        return
    route = f"replay.{m.edge}"
    if route not in routes:
        libsumo.route.add(route, [m.edge])
        routes.add(route)
    libsumo.vehicle.add(m.id, route, typeID=m.type_id, departPos="0", departSpeed="0")
    libsumo.vehicle.setSpeedMode(m.id, SPEED_MODE_NO_CHECKS)
