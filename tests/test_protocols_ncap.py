"""Euro NCAP's car-to-car grids on abts's networks, and the points every test point earns from its impact speed."""

from __future__ import annotations

import json

import pytest
from conftest import net_path

from abts.envs.env import load_world
from abts.envs.protocols import ALL_PROTOCOLS, CCFTAP_SITE, PROTOCOLS, T0_S, protocol_cases, protocol_problem
from abts.evaluate import ncap
from abts.evaluate.cli import main
from abts.world.case import Case, check_fits


def test_the_car_to_car_grids_are_the_protocols_speeds_at_t0():
    scenario, network = load_world(net_path("static_obstacle"))
    ccrs = protocol_cases(scenario, "euro-ncap-ccrs", network)
    assert [round(c.ego_speed * 3.6) for c in ccrs] == list(range(10, 81, 5))
    assert all(c.obstacle_distance == pytest.approx(c.ego_speed * T0_S, abs=1e-3) for c in ccrs)
    scenario, network = load_world(net_path("intersection"))
    cccscp = protocol_cases(scenario, "euro-ncap-cccscp", network)
    assert len(cccscp) == 25 and {round(c.foe_speed * 3.6) for c in cccscp} == {20, 30, 40, 50, 60}
    site = network.sites[0]
    for case in cccscp:  # at constant speeds the ego's front meets the target's side a quarter length behind its front
        ego_front = site.ego.stop_m - case.ego_distance + case.ego_speed * T0_S
        foe_front = site.foe.stop_m - case.foe_distance + case.foe_speed * T0_S
        assert ego_front == pytest.approx(site.ego.conflict_m - scenario.vehicle.width_m / 2, abs=1e-3)
        assert foe_front == pytest.approx(site.foe.conflict_m + 0.25 * scenario.vehicle.length_m, abs=1e-3)
        check_fits(scenario, site, case)
    scenario, network = load_world(net_path("family/x090_l1_pri"))
    ccftap = protocol_cases(scenario, "euro-ncap-ccftap", network)
    pairs = {(round(c.ego_speed * 3.6), round(c.foe_speed * 3.6)) for c in ccftap}
    assert pairs == {(e, f) for e in (10, 15, 20) for f in (30, 45, 60)}
    assert {(c.junction, c.ego_from, c.ego_to, c.foe_from, c.foe_to) for c in ccftap} == {CCFTAP_SITE}
    assert set(PROTOCOLS) == {n for n, p in ALL_PROTOCOLS.items() if p.kind == "pedestrian"}


def test_a_protocol_refuses_a_network_it_was_not_made_for():
    scenario, network = load_world(net_path("intersection"))
    assert protocol_problem("euro-ncap-cccscp", scenario, network) is None
    assert "static_obstacle kind" in protocol_problem("euro-ncap-ccrs", scenario, network)
    assert "left turn across an oncoming straight path" in protocol_problem("euro-ncap-ccftap", scenario, network)
    scenario, network = load_world(net_path("family/x090_l1_pri"))
    assert protocol_problem("euro-ncap-ccftap", scenario, network) is None
    assert "abts's own intersection network" in protocol_problem("euro-ncap-cccscp", scenario, network)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--protocol", "euro-ncap-ccrs", "--net", "pedestrian"], "plays on the static_obstacle kind"),
        (["--protocol", "euro-ncap-ccrs", "--protocol", "euro-ncap-cpna", "--gui"], "play on several: run them apart"),
        (["--policy", "idm"], "required: --net"),
    ],
)
def test_abts_eval_refuses_a_mismatch_in_one_line(tmp_path, capsys, argv, message):
    argv = [a if a != "pedestrian" else str(net_path("pedestrian")) for a in argv]
    assert main([*argv, "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


def _row(case, policy, impact_mps=None):
    return {
        "case": case.case,
        "policy": policy,
        "outcome": "safe" if impact_mps is None else "collision",
        "impact_speed_mps": impact_mps,
    }


def test_points_come_from_the_impact_speed_bands_and_the_speed_weights():
    assert ncap.band(None, ncap.CAR_BANDS_KMH[50]) == "green"
    assert [ncap.band(v, ncap.CAR_BANDS_KMH[50]) for v in (4.9, 5, 14.9, 29.9, 39.9, 40)] == [
        "green",
        "yellow",
        "yellow",
        "orange",
        "brown",
        "red",
    ]
    assert ncap.band(3.0, ncap.CAR_BANDS_KMH[20]) == "red"  # up to 20 km/h only avoidance counts
    cases = [Case(ego_speed=kmh / 3.6, obstacle_distance=kmh / 3.6 * 4, case=f"c{kmh}") for kmh in (10, 50)]
    rows = [_row(cases[0], "a"), _row(cases[1], "a", 20 / 3.6), _row(cases[0], "b", 1.0), _row(cases[1], "b", 50 / 3.6)]
    scores = ncap.score(rows, {"euro-ncap-ccrs": ("CCRs", cases)}, ["a", "b"])
    # a: 10 km/h avoided (weight 1, green), 50 km/h hit at 20 km/h (weight 1, orange): (1 + 0.5) / 2
    assert scores["a"]["protocols"]["euro-ncap-ccrs"]["points"] == pytest.approx(0.75)
    assert scores["a"]["protocols"]["euro-ncap-ccrs"]["contacts"] == 1
    assert scores["b"]["total"] == 0.0 and scores["b"]["max_points"] == 1.0
    assert "| **total** (of 1) | **0.750** | **0.000** |" in ncap.score_table(scores, ["a", "b"])


def test_abts_eval_scores_ccrs_per_policy(tmp_path):
    out = tmp_path / "ncap"
    argv = ["--protocol", "euro-ncap-ccrs", "--policy", "ttc-aeb", "--policy", "hold-speed", "--workers", "1"]
    assert main([*argv, "--plots", "0", "--out", str(out)]) == 0
    points = json.loads((out / "summary.json").read_text())["ncap"]["policies"]
    assert points["hold-speed"]["protocols"]["euro-ncap-ccrs"]["points"] == 0.0
    assert points["ttc-aeb"]["total"] > points["hold-speed"]["total"]
    assert "## Euro NCAP points" in (out / "compare.md").read_text()
