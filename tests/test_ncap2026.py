"""Euro NCAP 2026 Frontal Collisions: the calculator template's grids as abts cases, and the workbook that Euro NCAP's
own calculator scores from abts's runs (real libsumo episodes, the real calculator)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from conftest import net_path

from abts.envs import ncap2026
from abts.envs.env import load_world
from abts.envs.protocols import (
    EURO_NCAP_2026,
    PROTOCOLS_2026,
    T0_S,
    _site_of,
    expand_protocols,
    plays,
    protocol_cases,
    protocol_problem,
)
from abts.evaluate import workbook2026
from abts.evaluate.cli import InputError, get_options, main
from abts.world.case import CaseError, check_fits


def test_the_grids_are_the_calculator_templates_cells():
    blocks = ncap2026.blocks()
    ccrs = blocks["CCRs"]
    assert len(ccrs) == 8 * 7  # 10–80 km/h × impact locations 1.25 … −0.25
    assert sorted({c.vut_kmh for c in ccrs}) == list(range(10, 81, 10))
    assert sorted({c.impact for c in ccrs}) == [-0.25, 0.0, 0.25, 0.5, 0.75, 1.0, 1.25]
    assert ccrs[0].coordinate == "D3" and ccrs[0].colours == ("Green", "Red")  # 10 km/h: avoid, or red
    ccrm = {(c.vut_kmh, c.target_kmh) for c in blocks["CCRm"]}
    assert (130, 70) in ccrm and (80, 20) in ccrm
    # CCFtap's scored target speeds are the template's listed ones only
    assert sorted({c.target_kmh for c in blocks["CCFtap"]}) == [30, 45, 60, 80]
    assert all(c.night for c in blocks["CPNA night"]) and not any(c.night for c in blocks["CPNA day"])
    names = [c.name for c in ncap2026.grid_cells()]
    assert len(names) == len(set(names))
    assert ncap2026.scenario_of("CPTAfs & CPTAns") == "CPTA" and ncap2026.scenario_of("CPNCO night") == "CPNCO"


@pytest.mark.parametrize("name", sorted(PROTOCOLS_2026))
def test_every_2026_part_fits_its_network(name):
    protocol = PROTOCOLS_2026[name]
    scenario, network = load_world(net_path(protocol.network))
    assert protocol_problem(name, scenario, network) is None
    cases = protocol_cases(scenario, name, network)
    assert len(cases) == sum(plays(protocol, c) for b in protocol.blocks for c in ncap2026.blocks()[b])
    for case in cases:
        check_fits(scenario, network.sites[network.site_index(case, 0)], case, case.case)
    if protocol.test == "CCRs":
        assert all(c.obstacle_distance == pytest.approx(c.ego_speed * T0_S, abs=1e-3) for c in cases)
    if protocol.test == "CPNA":  # from the near (right) side: the impact location 0.25 is 75 % in from the kerb
        cell = next(c for c in ncap2026.blocks()["CPNA day"] if c.impact == 0.25)
        assert next(c for c in cases if c.case == cell.name).impact_offset == pytest.approx(0.75)


def test_euro_ncap_2026_expands_into_its_parts_and_plays_with_a_production_sensor():
    assert expand_protocols([EURO_NCAP_2026, "euro-ncap-ccrs"]) == [*PROTOCOLS_2026, "euro-ncap-ccrs"]
    options = get_options(["--protocol", EURO_NCAP_2026, "--out", "unused"])
    assert options.protocol == list(PROTOCOLS_2026) and options.sensor == "production"
    assert options.collision_at == "contact"  # Euro NCAP's impact speed: where the bodies touch
    assert get_options(["--protocol", EURO_NCAP_2026, "--sensor", "ideal", "--out", "unused"]).sensor == "ideal"
    v431 = get_options(["--protocol", "euro-ncap-ccrs", "--out", "unused"])
    assert v431.sensor is None and v431.collision_at is None  # v4.3.1: the scenario file's
    mixed = ["--protocol", EURO_NCAP_2026, "--protocol", "euro-ncap-ccrs", "--out", "unused"]
    with pytest.raises(InputError, match="euro-ncap-ccrs with the scenario file's: run them apart"):
        get_options(mixed)  # neither set's defaults may silently judge the other
    both = get_options([*mixed, "--sensor", "ideal", "--collision-at", "contact"])
    assert (both.sensor, both.collision_at) == ("ideal", "contact")


def test_colours_are_the_calculators_bands():
    cell = next(c for c in ncap2026.blocks()["CCRs"] if c.vut_kmh == 50)
    assert workbook2026.colour(cell, 0.0) == "Green"
    assert workbook2026.colour(cell, 5.0) == "Yellow"
    assert workbook2026.colour(cell, 15.0) == "Orange"
    assert workbook2026.colour(cell, 25.0) == "Brown"
    assert workbook2026.colour(cell, 35.0) == "Red"
    slow = next(c for c in ncap2026.blocks()["CCRs"] if c.vut_kmh == 20)
    assert workbook2026.colour(slow, 1.0) == "Red"  # ≤ 20 km/h: only avoidance is green
    crossing = ncap2026.blocks()["CCCscp"][0]
    assert workbook2026.colour(crossing, 1.0) == "Red"


def test_the_calculator_scores_abts_eval_workbooks(tmp_path):
    out = tmp_path / "out"
    parts = ["--protocol", "euro-ncap-2026-ccrs", "--protocol", "euro-ncap-2026-cbta"]
    argv = [*parts, "--policy", "ttc-aeb", "--policy", "hold-speed", "--plots", "0"]
    assert main([*argv, "--sensor", "ideal", "--workers", "1", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ncap2026"]["sensor"] == "ideal" and len(summary["runs"]) == 2  # two networks, one calculator
    assert summary["ncap2026"]["collision_at"] == "contact"
    for run in summary["runs"].values():  # each network's run says how it saw and judged, as its own summary does
        part = json.loads((out / run["summary"]).read_text())
        assert (run["sensor"], run["collision_at"]) == (part["sensor"], part["collision_at"]) == ("ideal", "contact")
    points = summary["ncap2026"]["policies"]
    assert "ncap" not in summary  # 2026 tests are scored by the calculator only
    aeb, hold = points["ttc-aeb"], points["hold-speed"]
    assert aeb["tests"]["CCRs"]["colours"]["green"] == 56 and aeb["gate"] == "pass"
    assert aeb["tests"]["CCRs"]["layers"]["standard"] == [1.2, 1.2]  # the calculator's CCRs standard-range points
    assert aeb["tests"]["CCFhos"]["played"] is False and aeb["tests"]["CCFhos"]["points"] == 0
    # a turning test played in part: its other rows predicted red, scored by the calculator all the same
    assert aeb["tests"]["CBTA"]["test_points"] == 20 and aeb["tests"]["CBTA"]["unplayed_test_points"] == 13
    assert 0 < aeb["tests"]["CBTA"]["points"] < aeb["tests"]["CBTA"]["max_points"]
    assert hold["tests"]["CBTA"]["colours"]["red"] == 20 and hold["tests"]["CBTA"]["points"] == 0
    assert "CBTA (20 of 33, of 2.5)" in (out / "compare.md").read_text()
    assert hold["car_ptw"] == 0 and hold["gate"].startswith("fail: CCRs ≤ 20 km/h")
    assert hold["tests"]["CCRs"]["colours"]["red"] > 0
    # the workbook is the calculator's: compute-score -i scores it again to the same points
    workbook = out / aeb["workbook"]
    rescored = tmp_path / "rescored"
    rescored.mkdir()
    command = [sys.executable, "-m", "euroncap_rating_2026", "crash_avoidance", "compute-score", "-i", str(workbook)]
    subprocess.run([*command, "-o", str(rescored)], cwd=rescored, check=True, capture_output=True)
    parts, _ = workbook2026._scores(next(rescored.glob("*report*.xlsx")))
    assert parts["car_ptw"][0] == pytest.approx(aeb["car_ptw"])
    assert "Euro NCAP 2026 Frontal Collisions" in (out / "compare.md").read_text()


@pytest.mark.parametrize(
    "env_id, case",
    [
        ("abts/StaticObstacle-v0", {"ego_speed": 13.9, "obstacle_distance": 50.0}),
        (
            "abts/LeadVehicle-v0",
            {"ego_speed": 13.9, "lead_speed": 1.39, "lead_gap": 50.0, "lead_decel": 0.0, "lead_brake_at_s": 0.0},
        ),
    ],
)
def test_a_target_that_is_not_a_car_stands_where_a_cars_rear_would(env_id, case):
    import gymnasium as gym
    import libsumo

    import abts  # noqa: F401  (registers the environments)
    from abts.world.targets import TARGETS

    gaps = {}
    for target in ("car", *TARGETS):
        env = gym.make(env_id)
        _, info = env.reset(seed=0, options={"case": {**case, "target": target}})
        other = next(v for v in libsumo.vehicle.getIDList() if not v.startswith("ego"))
        kind = libsumo.vehicle.getTypeID(other)
        assert kind == ("other_type" if target == "car" else f"target_{target}")
        if target != "car":
            assert libsumo.vehicletype.getVehicleClass(kind) == TARGETS[target].vclass
            assert libsumo.vehicle.getLength(other) == pytest.approx(TARGETS[target].length_m)
        for _ in range(5):
            _, _, _, _, info = env.step([0.0])
        gaps[target] = info["gap_m"]
        env.close()
    assert len({round(g, 6) for g in gaps.values()}) == 1  # the rules read the rear: the same gap for every target


@pytest.mark.parametrize(
    "env_id, case",
    [
        ("abts/StaticObstacle-v0", {"ego_speed": 13.9, "obstacle_distance": 50.0, "target": "motorcycle"}),
        (
            "abts/LeadVehicle-v0",
            {"ego_speed": 13.9, "lead_speed": 5.0, "lead_gap": 50.0, "lead_decel": 0.0, "lead_brake_at_s": 0.0},
        ),
    ],
)
def test_a_target_off_the_lane_centre_is_seen_there_and_judged_along_the_path(env_id, case):
    import gymnasium as gym

    import abts  # noqa: F401  (registers the environments)

    runs = {}
    for offset in (None, 1.2, -0.8):
        env = gym.make(env_id)  # the paper's observation: per step the object's x (forward), y (left), vx, vy
        obs, _ = env.reset(seed=0, options={"case": {**case, "target_offset_m": offset}})
        lateral, gaps = [obs[-3]], []
        for _ in range(20):
            obs, _, _, _, info = env.step([0.2])
            lateral.append(obs[-3])
            gaps.append(info["gap_m"])
        env.close()
        runs[offset] = lateral, gaps
    assert runs[None][0] == pytest.approx([0.0] * 21, abs=1e-6)
    for offset in (1.2, -0.8):
        assert runs[offset][0] == pytest.approx([offset] * 21, abs=1e-6)  # a straight road: the offset, every step
        assert runs[offset][1] == runs[None][1]  # the gap is judged along the path: the same, bit for bit


def test_rear_test_points_stand_at_their_impact_location():
    scenario, network = load_world(net_path("static_obstacle"))
    offsets = {case.case: case.target_offset_m for case in protocol_cases(scenario, "euro-ncap-2026-ccrs", network)}
    cells = {cell.name: cell.impact for cell in ncap2026.blocks()["CCRs"]}
    assert offsets.keys() == cells.keys()
    for name, impact in cells.items():  # from the ego's left edge (0) to its right (1): 0.5 is the centre
        assert (offsets[name] or 0.0) == pytest.approx((0.5 - impact) * scenario.vehicle.width_m)
    assert max(offsets.values(), key=lambda v: abs(v or 0.0)) == pytest.approx(-1.35)  # 1.25: a quarter overlaps


@pytest.mark.parametrize("name, sign", [("euro-ncap-2026-cbna", -1.0), ("euro-ncap-2026-cbfa", 1.0)])
def test_a_crossing_cyclist_reaches_its_impact_location_at_t0(name, sign):
    """At constant speeds, T0 after the start the ego's front touches the cyclist's near side, the cyclist's centre at
    the cell's impact location across the ego's front (0: its left corner, 1: its right), reached from its side."""
    from abts.world.targets import TARGETS

    protocol = PROTOCOLS_2026[name]
    scenario, network = load_world(net_path(protocol.network))
    site = network.target_site(_site_of(network, protocol.site), "bicycle")
    bicycle = TARGETS["bicycle"]
    cells = {cell.name: cell for cell in ncap2026.blocks()[protocol.test]}
    for case in protocol_cases(scenario, name, network):
        ego_front = site.ego.stop_m - case.ego_distance + case.ego_speed * T0_S
        assert ego_front == pytest.approx(site.ego.conflict_m - bicycle.width_m / 2, abs=1e-3)
        centre = site.foe.stop_m - case.foe_distance + case.foe_speed * T0_S - bicycle.length_m / 2
        right_of_ego_centre = (cells[case.case].impact - 0.5) * scenario.vehicle.width_m
        # from the right (CBNA) the cyclist has that far still to ride to the ego's centre line; from the left, past it
        assert centre - site.foe.conflict_m == pytest.approx(sign * right_of_ego_centre, abs=1e-3)


@pytest.mark.parametrize("name, side", [("euro-ncap-2026-cbna", "right"), ("euro-ncap-2026-cbfa", "left")])
def test_the_crossing_cyclist_comes_from_its_tests_side(name, side):
    """A real libsumo episode: CBNA's cyclist starts to the ego's right and rides leftwards, CBFA's the other way."""
    import gymnasium as gym
    import libsumo

    import abts  # noqa: F401  (registers the environments)

    protocol = PROTOCOLS_2026[name]
    scenario, network = load_world(net_path(protocol.network))
    case = protocol_cases(scenario, name, network)[-1]
    env = gym.make("abts/Intersection-v0", net=str(net_path(protocol.network)), sensor="ideal")
    env.reset(seed=0, options={"case": case})
    obs, _, _, _, _ = env.step([0.0])  # the paper's 4 per step: the foe's x (forward), y (left), vx, vy
    classes = {libsumo.vehicle.getVehicleClass(v) for v in libsumo.vehicle.getIDList()}
    env.close()
    y, vy = obs[-3], obs[-1]
    assert (y < 0 and vy > 0) if side == "right" else (y > 0 and vy < 0)
    assert classes == {"passenger", "bicycle"}


def test_a_turning_test_plays_the_rows_of_its_turn_and_predicts_the_rest_red():
    played = workbook2026.played_cells(["euro-ncap-2026-cbta"])
    unplayed = workbook2026.unplayed_cells(["euro-ncap-2026-cbta"])
    assert {(c.turn, c.target_direction) for c in played} == {("farside", "opposite")}
    assert len(played) == 20 and len(unplayed) == 13  # 10–25 km/h × 5 locations; the other rows of both blocks
    assert {c.test for c in unplayed} == {"CBTA"} and all("Red" in c.colours for c in unplayed)
    assert all(workbook2026.colour(c, c.vut_kmh) == "Red" for c in unplayed)  # an impact at the test speed
    assert not workbook2026.unplayed_cells(["euro-ncap-2026-cbna", "euro-ncap-2026-ccrs"])


def test_a_2026_run_replays_from_its_episodes_csv(tmp_path):
    """episodes.csv records a case's target (here a crossing bicycle), so its case columns, as a cases CSV, play the
    same episodes again: real libsumo runs, the calculator in between."""
    import csv

    net = str(net_path("family/x090_l1_pri"))
    common = ["--net", net, "--policy", "idm", "--sensor", "production", "--workers", "1", "--plots", "0"]
    assert main([*common, "--protocol", "euro-ncap-2026-cbfa", "--out", str(tmp_path / "first")]) == 0
    rows = list(csv.DictReader((tmp_path / "first" / "episodes.csv").open(newline="")))
    assert {row["target"] for row in rows} == {"bicycle"}
    keys = list(rows[0])[: list(rows[0]).index("case") + 1]
    assert "night" not in keys and "target_offset_m" not in keys  # only what the run's cases set
    replay = tmp_path / "replay.csv"
    with replay.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=keys)
        writer.writeheader()
        writer.writerows({key: row[key] for key in keys} for row in rows)
    again_argv = [*common, "--collision-at", "contact", "--cases", str(replay), "--out", str(tmp_path / "again")]
    assert main(again_argv) == 0  # the protocol's sensor and judge, which a cases CSV does not imply
    again = list(csv.DictReader((tmp_path / "again" / "episodes.csv").open(newline="")))
    results = ("case", "target", "outcome", "min_gap_m", "impact_speed_mps")
    assert [[row[k] for k in results] for row in again] == [[row[k] for k in results] for row in rows]


def test_a_cases_csv_sets_the_scene_keys(tmp_path):
    from abts.envs.cases import read_cases_csv

    scenario, _ = load_world(net_path("static_obstacle"))
    path = tmp_path / "cases.csv"
    path.write_text("ego_speed,obstacle_distance,night,target,target_offset_m\n10,40,True,motorcycle,-0.72\n10,40,,,\n")
    night, day = read_cases_csv(scenario, path)
    assert (night.night, night.target, night.target_offset_m) == (True, "motorcycle", -0.72)
    assert (day.night, day.target, day.target_offset_m) == (None, None, None)
    path.write_text("ego_speed,obstacle_distance,target\n10,40,tram\n")
    with pytest.raises(CaseError, match="row 2.*target='tram' is not one of"):
        read_cases_csv(scenario, path)


def test_a_target_is_checked_in_one_line():
    from abts.envs.env import load_world as world
    from abts.world.case import case_from_mapping

    scenario, _ = world(net_path("static_obstacle"))
    with pytest.raises(CaseError, match="target='tram' is not one of"):
        case_from_mapping(scenario, {"ego_speed": 10.0, "obstacle_distance": 40.0, "target": "tram"})
    scenario, _ = world(net_path("intersection"))
    case = {"ego_speed": 10.0, "foe_speed": 10.0, "ego_distance": 40.0, "foe_distance": 40.0, "target": "pedestrian"}
    with pytest.raises(CaseError, match=r"target='pedestrian': the intersection kind's targets are \['car', 'motorcycle'"):
        case_from_mapping(scenario, case)
    assert case_from_mapping(scenario, {**case, "target": "Motorcycle"}).target == "motorcycle"  # a crossing one
    walker, _ = world(net_path("pedestrian"))
    with pytest.raises(CaseError, match="only a static_obstacle, lead_vehicle or intersection case has a target"):
        crossing = {"ego_speed": 10.0, "ego_distance": 40.0, "pedestrian_speed": 1.5, "pedestrian_side": "near"}
        case_from_mapping(walker, {**crossing, "impact_offset": 0.5, "target": "bicycle"})
    with pytest.raises(
        CaseError, match="target_offset_m=0.3: only a static_obstacle or lead_vehicle case's target stands off"
    ):
        case_from_mapping(scenario, {**case, "target": "", "target_offset_m": 0.3})
    scenario, _ = world(net_path("static_obstacle"))
    stopped = {"ego_speed": 10.0, "obstacle_distance": 40.0}
    with pytest.raises(CaseError, match=r"target_offset_m='-1.4': the target \(motorcycle\) must overlap .* < 1.35 m"):
        case_from_mapping(scenario, {**stopped, "target": "motorcycle", "target_offset_m": "-1.4"})
    with pytest.raises(CaseError, match="target_offset_m='left' is not a number"):
        case_from_mapping(scenario, {**stopped, "target_offset_m": "left"})
    assert case_from_mapping(scenario, {**stopped, "target_offset_m": "1.7"}).target_offset_m == 1.7  # a car: < 1.8
