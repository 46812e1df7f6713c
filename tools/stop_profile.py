#!/usr/bin/env python3
"""The braking profile a training preset's reward pays best for one stop, against constant deceleration.

    python tools/stop_profile.py                                   # td3 preset, 27.5 m/s, 60 m
    python tools/stop_profile.py --reward-comfort-speed-power 0.75
    python tools/stop_profile.py --preset tuned --speed 20 --distance 45

A question about the reward, not about a learner: which stop does it ask for?  The tool
optimises a free brake sequence, one value in [0, 1] per step, for the discounted sum
(γ of the preset) of the per-step reward terms of ``abts/envs/rules.py`` under the preset's
weights, counted while the car moves, subject to stopping before the safety distance.  It
starts from three profiles (constant, front-loaded, back-loaded), since the problem is not
convex, and prints each optimum with the constant deceleration that stops in the whole room.

The car is the scenario's vehicle reduced to its brake: v' = max(v − brake·max_brake·dt, 0),
no rolling resistance, drag or actuator lag; the gap is the distance to the obstacle.  The
learned policies and ``ttc-aeb`` drive the full vehicle model in SUMO, where the resistances
add 0.3 m/s² to the deceleration at 27.5 m/s (0.14 at 10 m/s): compare shapes with their
FCD traces, and peaks to within that.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path
from types import SimpleNamespace

import torch

from abts.envs import rules
from abts.training.config import PRESETS, ConfigError, TrainConfig, flag, preset
from abts.world.scenario import ScenarioError, load_scenario, with_reward

ROOT = Path(__file__).resolve().parent.parent

MOVING_MPS = 0.05
"""Below this speed the car has stopped: later steps are not counted.  A safe stop's episode goes on at rest,
where a policy releases the brake; that release costs jerk·brake², at most 0.5 with the td3 weights, against
about 20 for the stop itself."""
STOP_REWARD_FIELDS = tuple(
    f.name for f in dataclasses.fields(TrainConfig) if f.name.startswith("reward_") and f.name != "reward_progress"
)  # progress: scenario 2
PENALTY = 200.0
"""Weight of the squared constraint violations (metres inside the safety distance, speed left at the horizon)."""


def _as_tensors(*values):
    return [v if torch.is_tensor(v) else torch.tensor(float(v)) for v in values]


TORCH = SimpleNamespace(  # abts.envs.rules' array namespace (abts.xp), in torch, so the terms can be differentiated
    maximum=lambda a, b: torch.maximum(*_as_tensors(a, b)),
    minimum=lambda a, b: torch.minimum(*_as_tensors(a, b)),
    where=lambda c, a, b: torch.where(*_as_tensors(c, a, b)),
    abs=torch.abs,
)


def comfort_return(scenario, brake: torch.Tensor, speed_mps: float, distance_m: float, gamma: float):
    """(discounted sum of the non-outcome terms, final gap m, final speed m/s) of brake sequences (S, T)."""
    step_s, max_brake = scenario.episode.step_s, scenario.vehicle.max_brake_mps2
    copies = brake.shape[0]
    v = torch.full((copies,), speed_mps)
    gap = torch.full((copies,), distance_m)
    total = torch.zeros(copies)
    previous = torch.zeros(copies)
    peak = torch.zeros(copies)
    safe = torch.full((copies,), rules.OUTCOMES.index("safe"))
    for t in range(brake.shape[1]):
        moving = (v > MOVING_MPS).float()
        v_next = torch.clamp(v - brake[:, t] * max_brake * step_s, min=0.0)
        gap = gap - v_next * step_s
        sit = SimpleNamespace(distance_m=gap, gap_m=gap)  # all scenario 1's terms read
        speed = v_next.clamp(min=1e-6)  # (v/ref)^power has no finite slope at rest
        decel = (v - v_next) / step_s
        rise = torch.relu(decel - peak)
        peak = torch.maximum(peak, decel)
        terms = rules.reward_terms(scenario, safe, sit, -brake[:, t], previous, speed, 0.0, rise, TORCH)
        comfort = sum(term for name, term in zip(rules.REWARD_TERMS, terms) if name not in rules.OUTCOMES)
        total = total + gamma**t * comfort * moving
        previous = -brake[:, t] * moving
        v = v_next
    return total, gap, v


def objective(scenario, brake: torch.Tensor, speed_mps: float, distance_m: float, gamma: float) -> torch.Tensor:
    """What the optimiser minimises per sequence: the comfort cost plus the penalties of breaking the constraints."""
    comfort, gap, v = comfort_return(scenario, brake, speed_mps, distance_m, gamma)
    return -comfort + PENALTY * torch.relu(scenario.episode.safety_distance_m - gap) ** 2 + PENALTY * v**2


def starts(scenario, speed_mps: float, distance_m: float, steps: int) -> dict[str, torch.Tensor]:
    room = distance_m - scenario.episode.safety_distance_m
    constant = min(speed_mps**2 / (2 * room) / scenario.vehicle.max_brake_mps2, 0.99)
    t = torch.arange(steps, dtype=torch.float32)
    stop_steps = speed_mps / (constant * scenario.vehicle.max_brake_mps2) / scenario.episode.step_s
    return {
        "constant": torch.full((steps,), constant),
        "front": (2 * constant * (1 - t / (1.3 * stop_steps))).clamp(0.02, 0.99),
        "back": (0.5 * constant + constant * t / stop_steps).clamp(0.02, 0.99),
    }


def optimise(scenario, speed_mps: float, distance_m: float, gamma: float, steps: int, iterations: int):
    """The optimised brake sequences, one row per start, and the starts' names."""
    named = starts(scenario, speed_mps, distance_m, steps)
    logits = torch.logit(torch.stack(list(named.values())).clamp(0.01, 0.99)).requires_grad_()
    optimiser = torch.optim.Adam([logits], lr=0.03)
    for _ in range(iterations):
        loss = objective(scenario, torch.sigmoid(logits), speed_mps, distance_m, gamma).sum()
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    return torch.sigmoid(logits).detach(), list(named)


def report(scenario, brake, names, speed_mps: float, distance_m: float, gamma: float) -> list[dict]:
    comfort, gap, v = comfort_return(scenario, brake, speed_mps, distance_m, gamma)
    max_brake, step_s = scenario.vehicle.max_brake_mps2, scenario.episode.step_s
    rows = []
    for i, name in enumerate(names):
        decel = brake[i] * max_brake
        moving = int((torch.cumsum(decel * step_s, 0) < speed_mps).sum()) + 1
        rows.append(
            {
                "start": name,
                "comfort": float(comfort[i]),
                "final_gap_m": float(gap[i]),
                "final_speed_mps": float(v[i]),
                "peak_decel_mps2": float(decel[:moving].max()),
                "profile_mps2": [float(d) for d in decel[:moving]],
            }
        )
    return rows


def get_options(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument(
        "--scenario",
        default=str(ROOT / "scenarios" / "static_obstacle.toml"),
        help="a scenario-1 file (default: scenarios/static_obstacle.toml)",
    )
    p.add_argument("--preset", default="td3", help=f"training preset whose reward weights and γ count ({', '.join(PRESETS)})")
    p.add_argument("--speed", type=float, default=27.5, help="initial speed (m/s)")
    p.add_argument("--distance", type=float, default=60.0, help="initial gap to the obstacle (m)")
    for name in STOP_REWARD_FIELDS:
        p.add_argument(flag(name), type=float, help=f"override the preset's {name}")
    p.add_argument("--steps", type=int, default=80, help="horizon (steps of the scenario's step_s)")
    p.add_argument("--iterations", type=int, default=1500, help="Adam steps")
    return p.parse_args(argv)


def main(argv=None) -> int:
    o = get_options(argv)
    try:
        overrides = {name: getattr(o, name) for name in STOP_REWARD_FIELDS if getattr(o, name) is not None}
        config = preset(o.preset, **overrides)
        scenario = with_reward(load_scenario(o.scenario), config.reward_overrides())
        if not scenario.is_static:
            raise ScenarioError(f"{o.scenario}: a scenario-1 file is needed (a stop before an obstacle), not {scenario.kind}")
        if not (o.speed > 0 and o.distance > scenario.episode.safety_distance_m):
            raise ScenarioError(
                f"--speed {o.speed} and --distance {o.distance}: need a moving car outside the safety distance"
            )
    except (ConfigError, ScenarioError, OSError) as err:
        print(f"stop_profile: error: {err}", file=sys.stderr)
        return 2
    brake, names = optimise(scenario, o.speed, o.distance, config.gamma, o.steps, o.iterations)
    room = o.distance - scenario.episode.safety_distance_m
    print(
        f"{scenario.name}, preset {o.preset} {config.reward_overrides()}, γ {config.gamma}: stop from "
        f"{o.speed} m/s in {room:.1f} m (constant deceleration {o.speed**2 / (2 * room):.2f} m/s²)"
    )
    for row in report(scenario, brake, names, o.speed, o.distance, config.gamma):
        profile = " ".join(f"{d:.1f}" for d in row["profile_mps2"][::4])
        print(
            f"  from {row['start']:8s}: comfort {row['comfort']:7.2f}, final gap {row['final_gap_m']:5.2f} m, "
            f"peak {row['peak_decel_mps2']:.2f} m/s²; every 0.4 s: {profile}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
