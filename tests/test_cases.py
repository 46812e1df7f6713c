"""Explicit, sampled and CSV cases."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import SCENARIOS

from abts.envs.cases import check_fast_share, read_cases_csv, sample_case, sample_cases, sample_training_case
from abts.world.case import CaseError, case_from_mapping, case_ttc_s
from abts.world.scenario import load_scenario


@pytest.fixture(params=["static_obstacle", "intersection"])
def scenario(request):
    return load_scenario(SCENARIOS / f"{request.param}.toml")


def test_samples_respect_ranges_and_ttc_window(scenario):
    rng = np.random.default_rng(0)
    lo, hi = scenario.cases.ttc_s
    speeds = []
    for _ in range(500):
        case = sample_case(scenario, rng)
        assert all(lo <= t <= hi for t in case_ttc_s(scenario, case))
        assert scenario.cases.ego_speed[0] <= case.ego_speed <= scenario.cases.ego_speed[1]
        speeds.append(case.ego_speed)
    # 60 m at ≤ 5 s needs ≥ 12 m/s; 45 m at ≤ 5 s needs ≥ 9 m/s: the window, not the range, bounds it
    assert min(speeds) >= (12.0 if scenario.is_static else 9.0)
    assert max(speeds) > 26.0


def test_sampling_is_seeded(scenario):
    assert sample_cases(scenario, 5, seed=3) == sample_cases(scenario, 5, seed=3)
    assert sample_cases(scenario, 5, seed=3) != sample_cases(scenario, 5, seed=4)


def test_training_cases_without_fast_share_are_the_uniform_ones(scenario):
    uniform, training = np.random.default_rng(7), np.random.default_rng(7)
    for _ in range(50):
        assert sample_training_case(scenario, training, fast_share=0.0) == sample_case(scenario, uniform)


def test_fast_share_draws_that_share_from_the_top_quarter_of_the_speed_range(scenario):
    lo, hi = scenario.cases.ego_speed
    fast_from = hi - 0.25 * (hi - lo)
    window_lo, window_hi = scenario.cases.ttc_s
    always = [sample_training_case(scenario, np.random.default_rng(i), fast_share=1.0) for i in range(200)]
    assert all(fast_from <= c.ego_speed <= hi for c in always)
    assert all(window_lo <= t <= window_hi for c in always for t in case_ttc_s(scenario, c))
    rng = np.random.default_rng(0)
    half = [sample_training_case(scenario, rng, fast_share=0.5).ego_speed for _ in range(2000)]
    uniform_fast = np.mean([sample_case(scenario, rng).ego_speed >= fast_from for _ in range(2000)])
    # half of the draws are fast by construction, the other half as often as the uniform draws
    assert np.mean(np.array(half) >= fast_from) == pytest.approx(0.5 + 0.5 * uniform_fast, abs=0.04)


def test_a_fast_share_the_ttc_window_cannot_serve_is_refused(scenario):
    import dataclasses

    slow_only = dataclasses.replace(scenario, cases=dataclasses.replace(scenario.cases, ttc_s=(4.5, 5.0)))
    assert check_fast_share(slow_only, 0.0) == 0.0
    with pytest.raises(CaseError, match=r"fast_case_share=0.5: .* has no case with the ego at 22.91–27.77 m/s"):
        check_fast_share(slow_only, 0.5)
    with pytest.raises(ValueError, match="must lie in"):
        check_fast_share(scenario, -0.1)


def test_explicit_case_errors():
    s = load_scenario(SCENARIOS / "static_obstacle.toml")
    assert case_from_mapping(s, {"ego_speed": 10, "obstacle_distance": 30}).obstacle_distance == 30.0
    with pytest.raises(CaseError, match="unknown key 'foe_speed'"):
        case_from_mapping(s, {"ego_speed": 10, "obstacle_distance": 30, "foe_speed": 3})
    with pytest.raises(CaseError, match="missing key 'obstacle_distance'"):
        case_from_mapping(s, {"ego_speed": 10})
    with pytest.raises(CaseError, match=r"ego_speed=-1.0 m/s is outside"):
        case_from_mapping(s, {"ego_speed": -1, "obstacle_distance": 30})
    with pytest.raises(CaseError, match="inside the safety distance"):
        case_from_mapping(s, {"ego_speed": 10, "obstacle_distance": 4})
    with pytest.raises(CaseError, match="'fast' is not a number"):
        case_from_mapping(s, {"ego_speed": "fast", "obstacle_distance": 30})


def test_cases_csv(tmp_path):
    s = load_scenario(SCENARIOS / "intersection.toml")
    good = tmp_path / "cases.csv"
    good.write_text("case,ego_speed,foe_speed,ego_distance,foe_distance\nmatched,15,15,45,45\n,20,10,45,45\n")
    cases = read_cases_csv(s, good)
    assert [c.case for c in cases] == ["matched", "row3"]
    bad = tmp_path / "bad.csv"
    bad.write_text("ego_speed,foe_speed,ego_distance,foe_distance\n15,15,45,45\n15,abc,45,45\n")
    with pytest.raises(CaseError, match=r"bad.csv: row 3: foe_speed='abc' is not a number"):
        read_cases_csv(s, bad)
    bad.write_text("ego_speed,foe_speed,ego_distance\n15,15,45\n")
    with pytest.raises(CaseError, match="missing column 'foe_distance'"):
        read_cases_csv(s, bad)
    bad.write_text("ego_speed,foe_speed,ego_distance,foe_distance,weather\n15,15,45,45,rain\n")
    with pytest.raises(CaseError, match="unknown column 'weather'"):
        read_cases_csv(s, bad)


def test_cases_csv_row_with_too_many_cells(tmp_path):
    s = load_scenario(SCENARIOS / "static_obstacle.toml")
    bad = tmp_path / "wide.csv"
    bad.write_text("ego_speed,obstacle_distance\n15,40\n15,40,7\n")
    with pytest.raises(CaseError, match=r"wide.csv: row 3: 3 cells for 2 columns"):
        read_cases_csv(s, bad)
