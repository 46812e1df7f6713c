"""The ego's longitudinal model: the agent's action to throttle/brake to acceleration.

This is the one boundary between the agent's [-1, 1] and physical units:

* ``action < 0`` is brake = −action, ``action > 0`` is throttle = action (paper, Sec. 5.2);
* full throttle gives ``min(max_drive, P / (m·v))``: a traction limit at low speed,
  then the engine's power, so the drive acceleration falls with speed;
* full brake gives ``max_brake``;
* rolling resistance ``g·c_rr`` and air drag ``½ρ·c_dA·v²/m`` act while moving;
* the road's friction μ bounds the result, resistances included, to ±μ·g: the tyres
  transmit no more (the brake and the engine are asked for as before, and on a
  slippery road the grip, not the pedal, ends the braking: an ideal ABS).  On dry
  asphalt (μ 0.9, 8.8 m/s²) the 8 m/s² brake and the drive bind first, so nothing
  changes there;
* an optional first-order lag (time constant ``actuator_lag_s``) delays the
  applied acceleration; and the speed never turns negative within a step.
"""

from __future__ import annotations

import math

import numpy as np

from abts.world.scenario import DRY_FRICTION, Vehicle
from abts.xp import array, scalar

GRAVITY_MPS2 = 9.81


def split_action(action, xp=array):
    """Map the agent's value(s) in [-1, 1] to (throttle, brake), each in [0, 1]."""
    a = xp.minimum(1.0, xp.maximum(-1.0, action))
    return xp.maximum(a, 0.0), xp.maximum(-a, 0.0)


def drive_limit_mps2(vehicle: Vehicle, speed_mps, xp=array):
    """Full-throttle acceleration before resistances at this speed."""
    return xp.minimum(vehicle.max_drive_mps2, vehicle.drive_power_w / (vehicle.mass_kg * xp.maximum(speed_mps, 1e-3)))


def resistance_mps2(vehicle: Vehicle, speed_mps, xp=array):
    """Deceleration from rolling resistance and air drag (zero at rest)."""
    drag = 0.5 * vehicle.air_density_kgpm3 * vehicle.drag_area_m2 * speed_mps * speed_mps / vehicle.mass_kg
    return xp.where(speed_mps > 0.0, GRAVITY_MPS2 * vehicle.rolling_resistance + drag, 0.0)


def grip_mps2(friction):
    """The most acceleration or deceleration the tyres transmit on a road of friction μ: μ·g."""
    return friction * GRAVITY_MPS2


def commanded_mps2(vehicle: Vehicle, throttle, brake, speed_mps, xp=array, friction=None):
    """Acceleration the pedals give at this speed, resistances included, within the road's grip (``friction`` μ)."""
    accel = (
        throttle * drive_limit_mps2(vehicle, speed_mps, xp)
        - brake * vehicle.max_brake_mps2
        - resistance_mps2(vehicle, speed_mps, xp)
    )
    if friction is None:
        return accel
    grip = grip_mps2(friction)
    return xp.minimum(grip, xp.maximum(-grip, accel))


def brake_limit_mps2(vehicle: Vehicle, friction=None) -> float:
    """The most the brake gives on this road (resistances aside): the brake's own limit, or the grip if lower."""
    return vehicle.max_brake_mps2 if friction is None else min(vehicle.max_brake_mps2, grip_mps2(friction))


def hold_speed_action(vehicle: Vehicle, speed_mps, xp=array):
    """The action whose acceleration is zero at this speed (throttle against the resistances)."""
    return xp.minimum(1.0, resistance_mps2(vehicle, speed_mps, xp) / drive_limit_mps2(vehicle, speed_mps, xp))


def action_for_acceleration(vehicle: Vehicle, accel_mps2: float, speed_mps: float, friction=None) -> float:
    """The action in [-1, 1] whose acceleration at this speed is ``accel_mps2`` (saturating).

    Inverts :func:`commanded_mps2`: throttle covers the wanted acceleration plus the
    resistances, brake covers the rest.  With an actuator lag this is the steady-state
    command.  Used by controllers that think in accelerations (IDM, AEB).  ``friction``:
    the road's μ; beyond its grip more pedal gives nothing, so the command saturates there.
    """
    if friction is not None:
        grip = grip_mps2(friction)
        accel_mps2 = min(grip, max(-grip, float(accel_mps2)))
    need = float(accel_mps2) + resistance_mps2(vehicle, speed_mps, scalar)
    if not math.isfinite(need):
        return -1.0 if need < 0 else 1.0
    if need >= 0.0:
        return min(1.0, need / drive_limit_mps2(vehicle, speed_mps, scalar))
    return -min(1.0, -need / vehicle.max_brake_mps2)


class LongitudinalModel:
    """Acceleration of one car (``xp=scalar``) or K cars (NumPy) from their actions.

    Remembers the actuator's output for the optional first-order lag.
    """

    def __init__(self, vehicle: Vehicle, step_s: float, xp=array, copies: int = 1, friction: float = DRY_FRICTION):
        self.vehicle, self.step_s, self.xp = vehicle, step_s, xp
        self.applied_mps2 = 0.0 if xp is scalar else np.zeros(copies)
        self.friction = friction if xp is scalar else np.full(copies, friction)
        """The road's μ under each car (set per episode: :meth:`set_friction`)."""
        lag = vehicle.actuator_lag_s
        # Exact discretisation of a first-order lag over one step (0: no lag).
        self._keep = math.exp(-step_s / lag) if lag > 0.0 else 0.0

    def reset(self, fresh) -> None:
        """Forget the actuator state where ``fresh`` is true."""
        self.applied_mps2 = self.xp.where(fresh, 0.0, self.applied_mps2)

    def set_friction(self, copy: int, friction: float) -> None:
        if self.xp is scalar:
            self.friction = float(friction)
        else:
            self.friction[copy] = friction

    def acceleration_mps2(self, action, speed_mps):
        """The acceleration to apply over the next step, given the current speed."""
        xp = self.xp
        throttle, brake = split_action(action, xp)
        target = commanded_mps2(self.vehicle, throttle, brake, speed_mps, xp, self.friction)
        if self._keep:
            # The state is the actuator's output, which persists (brake pressure at rest too).
            target = target + (self.applied_mps2 - target) * self._keep
        self.applied_mps2 = target
        # Speed never turns negative: at most the deceleration that stops the car this step.
        return xp.maximum(target, -speed_mps / self.step_s)
