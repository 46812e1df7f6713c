"""Stage 3, evaluate: the shipped policy, every seed's policy and the baselines on cases no run has seen.

Per scenario: ``--eval-episodes`` cases sampled with ``--eval-seed`` (which no training
run uses) and a grid over the paper's whole speed range and over distances from 0.7× to
1.3× the paper's (the pedestrian and the car ahead: Euro NCAP's test grids); at the intersection also
one episode for the paper's Figure 4.  The shipped policy plays alone and behind the safety
filter (``+shield``), beside every seed's policy and the baselines.  Everything is written
under ``<work>/eval/<scenario>/``.

The friction stage plays the shipped policy (trained on a dry road) and the baselines on
the same test cases on wet, snowy and icy roads (``abts-eval --friction``), under
``<work>/eval/<scenario>/friction_<μ>/``.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from abts.envs.protocols import ALL_PROTOCOLS, PROTOCOLS
from abts.results.shipping import abts_eval, seed_policies

#: The rule-based controllers beside the shipped policy; idm+shield is one of the two rules the bar judges it against.
BASELINES = ("full-brake", "hold-speed", "ttc-aeb", "idm", "idm+shield", "rss")
#: The Figure-4 episode: arrival times matched, so the ego must yield and then go.
VALLEY_CASE = {"case": "valley", "ego_speed": 15.0, "foe_speed": 15.0, "ego_distance": 45.0, "foe_distance": 45.0}
#: The paper's speed range, m/s.
SPEED_RANGE_MPS = (8.33, 27.77)
#: The grid's distances, as shares of the paper's (45 m to the intersection; 60 m to the obstacle, ours).
DISTANCE_SHARES = (0.7, 1.0, 1.3)
PAPER_DISTANCE_M = {"intersection": 45.0, "static_obstacle": 60.0, "stop_sign": 60.0}
#: Scenarios whose grid is Euro NCAP's tests of their kind: the pedestrian's crossing tests, the car ahead's CCRm, CCRb.
PROTOCOL_GRIDS = {
    "pedestrian": tuple(PROTOCOLS),
    "lead_vehicle": tuple(name for name, p in ALL_PROTOCOLS.items() if p.kind == "lead_vehicle"),
}


def grid_cases(scenario: str, path: Path) -> Path:
    """The paper's whole speed range on a regular grid, at 0.7, 1 and 1.3 times the paper's distances (both cars'
    at once at the intersection; TTC window ignored), as an abts-eval cases CSV."""
    speeds = np.round(np.linspace(*SPEED_RANGE_MPS, 25 if scenario != "intersection" else 12), 3)
    distances = [round(share * PAPER_DISTANCE_M[scenario], 1) for share in DISTANCE_SHARES]
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        if scenario == "intersection":
            writer.writerow(["case", "ego_speed", "foe_speed", "ego_distance", "foe_distance"])
            for k, distance in enumerate(distances):
                for i, ego in enumerate(speeds):
                    for j, foe in enumerate(speeds):
                        writer.writerow([f"g{k}_{i:02d}_{j:02d}", ego, foe, distance, distance])
        else:
            writer.writerow(["case", "ego_speed", "obstacle_distance"])
            for k, distance in enumerate(distances):
                for i, ego in enumerate(speeds):
                    writer.writerow([f"g{k}_{i:02d}", ego, distance])
    return path


#: Road friction μ the friction stage plays: wet asphalt, packed snow, loose snow or ice on the way.
FRICTIONS = (0.7, 0.5, 0.3)
FRICTION_POLICIES = ("ttc-aeb", "idm")


def shipped_policies(options, scenario: str) -> list[str]:
    """The scenario's shipped policy, alone and behind the safety filter, and the unified policy if one is shipped."""
    shipped = str(options.folders.shipped_policy(scenario))
    unified = options.folders.policies / "unified.pt"
    return [shipped, shipped + "+shield", *([str(unified)] if unified.exists() else [])]


def friction(options) -> None:
    """The friction stage: every scenario's shipped policy (alone and behind the filter) and the baselines on its
    test cases at each μ."""
    folders = options.folders
    for scenario in options.scenarios:
        for mu in FRICTIONS:
            abts_eval(
                scenario,
                [*shipped_policies(options, scenario), *FRICTION_POLICIES],
                folders.evaluation(scenario, f"friction_{mu:g}"),
                [
                    "--episodes",
                    str(options.eval_episodes),
                    "--seed",
                    str(options.eval_seed),
                    "--friction",
                    f"{mu:g}",
                    "--plots",
                    "0",
                ],
            )


def valley_case(path: Path) -> Path:
    path.write_text(",".join(VALLEY_CASE) + "\n" + ",".join(str(v) for v in VALLEY_CASE.values()) + "\n")
    return path


def evaluate(options) -> None:
    """Stage 3 for every scenario of the options."""
    folders = options.folders
    folders.work.mkdir(parents=True, exist_ok=True)
    for scenario in options.scenarios:
        shipped = str(folders.shipped_policy(scenario))
        policies = [*shipped_policies(options, scenario), *map(str, seed_policies(options, scenario).values()), *BASELINES]
        abts_eval(
            scenario,
            policies,
            folders.evaluation(scenario, "test"),
            ["--episodes", str(options.eval_episodes), "--seed", str(options.eval_seed)],
        )
        if scenario in PROTOCOL_GRIDS:  # its speed grids are Euro NCAP's tests
            protocols = [arg for name in PROTOCOL_GRIDS[scenario] for arg in ("--protocol", name)]
            abts_eval(scenario, policies, folders.evaluation(scenario, "grid"), [*protocols, "--plots", "0"])
        else:
            grid = grid_cases(scenario, folders.work / f"grid_{scenario}.csv")
            abts_eval(scenario, policies, folders.evaluation(scenario, "grid"), ["--cases", str(grid), "--plots", "0"])
        if scenario == "intersection":
            valley = valley_case(folders.work / "valley.csv")
            abts_eval(
                scenario,
                [shipped, "ttc-aeb"],
                folders.evaluation(scenario, "valley"),
                ["--cases", str(valley), "--plots", "1", "--fcd"],
            )
