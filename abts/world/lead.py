"""The car ahead of the ``lead_vehicle`` kind: how it drives, and when a constant-speed ego would reach it.

The car ahead drives in the ego's lane at its case's ``lead_speed`` and, from ``lead_brake_at_s`` after the start, brakes
at ``lead_decel`` down to a stop, where it stays.  Its speed at the end of each step is this speed profile sampled at
that time, and SUMO moves it by that speed × step (the stepper's update, as it moves the ego): :func:`speed_after_mps`.
The continuous profile (:func:`travel_m`) serves the case checks: the time to collision a case starts with
(:func:`time_to_breach_s`), which the sampler keeps inside the scenario's window.
"""

from __future__ import annotations

import math


def speed_at_mps(speed_mps: float, decel_mps2: float, brake_at_s: float, time_s: float) -> float:
    """The car ahead's speed ``time_s`` after the start (continuous profile)."""
    if decel_mps2 <= 0.0 or time_s <= brake_at_s:
        return speed_mps
    return max(0.0, speed_mps - decel_mps2 * (time_s - brake_at_s))


def speed_after_mps(speed_mps: float, decel_mps2: float, brake_at_s: float, step: int, step_s: float) -> float:
    """Its speed over simulation step ``step`` (1, 2, …; the profile at the step's end), as the stepper commands it."""
    return speed_at_mps(speed_mps, decel_mps2, brake_at_s, step * step_s)


def travel_m(speed_mps: float, decel_mps2: float, brake_at_s: float, time_s: float) -> float:
    """How far it has driven ``time_s`` after the start (continuous profile)."""
    if decel_mps2 <= 0.0 or time_s <= brake_at_s:
        return speed_mps * time_s
    braking = min(time_s - brake_at_s, speed_mps / decel_mps2)
    return speed_mps * brake_at_s + speed_mps * braking - 0.5 * decel_mps2 * braking * braking


def time_to_breach_s(
    ego_speed_mps: float, gap_m: float, speed_mps: float, decel_mps2: float, brake_at_s: float, safety_m: float
) -> float:
    """When an ego holding ``ego_speed_mps`` would come within ``safety_m`` of the car ahead's rear bumper (s; inf:
    never), the car ahead starting ``gap_m`` ahead and driving its profile.  0 if the gap starts inside it."""
    room = gap_m - safety_m
    if room <= 0.0:
        return 0.0
    closing = ego_speed_mps - speed_mps
    braking = decel_mps2 > 0.0
    # Phase 1: both at their speeds, until the car ahead brakes (for ever if it never does).
    if closing > 0.0 and (not braking or room / closing <= brake_at_s):
        return room / closing
    if not braking:
        return math.inf
    room -= closing * brake_at_s
    # Phase 2: it brakes; room − closing·τ − decel·τ²/2 reaches 0, before it stops?
    stop_s = speed_mps / decel_mps2
    tau = (-closing + math.sqrt(closing * closing + 2.0 * decel_mps2 * room)) / decel_mps2
    if tau <= stop_s:
        return brake_at_s + tau
    # Phase 3: it stands; the ego closes the rest at its own speed.
    room -= closing * stop_s + 0.5 * decel_mps2 * stop_s * stop_s
    if ego_speed_mps <= 0.0:
        return math.inf
    return brake_at_s + stop_s + max(room, 0.0) / ego_speed_mps
