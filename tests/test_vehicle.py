"""The vehicle model against physics (no SUMO)."""

from __future__ import annotations

import dataclasses

import pytest
from conftest import SCENARIOS

from abts.world.scenario import load_scenario
from abts.world.vehicle import (
    LongitudinalModel,
    action_for_acceleration,
    commanded_mps2,
    drive_limit_mps2,
    hold_speed_action,
    resistance_mps2,
    split_action,
)
from abts.xp import scalar

VEHICLE = load_scenario(SCENARIOS / "static_obstacle.toml").vehicle
STEP = 0.1


def drive(vehicle, action, speed, seconds, xp=scalar):
    """Euler integration as SUMO does it: v += a·dt, then x += v·dt."""
    model = LongitudinalModel(vehicle, STEP, xp)
    distance = 0.0
    for _ in range(int(round(seconds / STEP))):
        speed = speed + model.acceleration_mps2(action, speed) * STEP
        distance += speed * STEP
        assert speed >= 0.0
    return speed, distance


def test_split_action():
    assert split_action(0.3, scalar) == (0.3, 0.0)
    assert split_action(-0.7, scalar) == (0.0, 0.7)
    assert split_action(-2.0, scalar) == (0.0, 1.0)


@pytest.mark.parametrize("v0", [8.33, 15.0, 27.77])
def test_full_brake_stops_within_the_braking_distance(v0):
    speed, distance = drive(VEHICLE, -1.0, v0, 10.0)
    assert speed == 0.0
    ideal = v0**2 / (2 * VEHICLE.max_brake_mps2)
    # Resistances only shorten it; Euler's "new speed × dt" shortens it by at most v0·dt/2.
    assert ideal - v0 * STEP <= distance <= ideal


@pytest.mark.parametrize("lag", [0.2, 0.5])
def test_actuator_lag_adds_what_a_first_order_lag_adds(lag):
    v0, b = 20.0, VEHICLE.max_brake_mps2
    lagged = dataclasses.replace(VEHICLE, actuator_lag_s=lag)
    _, plain = drive(VEHICLE, -1.0, v0, 10.0)
    _, delayed = drive(lagged, -1.0, v0, 10.0)
    # Continuous time: a lag τ adds v0·τ − b·τ²/2; the step applies the lag's end-of-step value,
    # which leads by half a step on average: v0·(τ − dt/2) − b·τ²/2.
    assert delayed - plain == pytest.approx(v0 * (lag - STEP / 2) - b * lag**2 / 2, rel=0.05)
    assert delayed <= v0**2 / (2 * b) + v0 * lag - b * lag**2 / 2


def test_full_throttle_follows_the_drive_limit():
    model = LongitudinalModel(VEHICLE, STEP, scalar)
    for v in (1.0, 10.0, 20.0, 30.0):
        a = model.acceleration_mps2(1.0, v)
        assert a == pytest.approx(drive_limit_mps2(VEHICLE, v, scalar) - resistance_mps2(VEHICLE, v, scalar))
    assert drive_limit_mps2(VEHICLE, 5.0, scalar) == VEHICLE.max_drive_mps2  # traction bound at low speed
    assert drive_limit_mps2(VEHICLE, 30.0, scalar) == pytest.approx(VEHICLE.drive_power_w / (VEHICLE.mass_kg * 30.0))
    speed, _ = drive(VEHICLE, 1.0, 0.0, 60.0)
    assert 40.0 < speed < 70.0  # power and drag bound the top speed


def test_coasting_decelerates_and_hold_speed_holds():
    model = LongitudinalModel(VEHICLE, STEP, scalar)
    assert model.acceleration_mps2(0.0, 20.0) < 0.0
    assert model.acceleration_mps2(0.0, 0.0) == 0.0
    for v in (5.0, 20.0, 27.77):
        assert model.acceleration_mps2(hold_speed_action(VEHICLE, v, scalar), v) == pytest.approx(0.0, abs=1e-12)


def test_speed_never_turns_negative():
    model = LongitudinalModel(VEHICLE, STEP, scalar)
    assert model.acceleration_mps2(-1.0, 0.3) == pytest.approx(-3.0)


@pytest.mark.parametrize("speed", [0.0, 3.0, 12.0, 27.0])
@pytest.mark.parametrize("accel", [-9.0, -8.0, -3.0, -0.05, 0.0, 0.4, 2.0, 5.0])
def test_action_for_acceleration_inverts_the_vehicle_model(speed, accel):
    vehicle = VEHICLE
    action = action_for_acceleration(vehicle, accel, speed)
    assert -1.0 <= action <= 1.0
    throttle, brake = max(action, 0.0), max(-action, 0.0)
    got = float(commanded_mps2(vehicle, throttle, brake, speed))
    if abs(action) < 1.0:
        assert got == pytest.approx(accel, abs=1e-9)
    else:  # saturated: the requested acceleration is beyond the car
        assert (accel <= got + 1e-9) if action == -1.0 else (accel >= got - 1e-9)
