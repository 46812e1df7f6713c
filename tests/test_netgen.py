"""Generated networks: reproducible from the scenario files, loadable by SUMO, checked on use."""

from __future__ import annotations

import shutil
import subprocess
import sys

import pytest

from abts.netgen import netconvert_binary
from abts.network import NetworkError, read_network, scenario_path_for
from abts.scenario import load_scenario
from conftest import NAMES, NETS, ROOT, SCENARIOS, net_path


def test_committed_networks_match_a_fresh_build():
    result = subprocess.run([sys.executable, "tools/make_nets.py", "--check"], cwd=ROOT, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr


def test_outputs_record_what_made_them():
    text = (NETS / "intersection.net.xml").read_text()
    assert 'abts scenario="scenarios/intersection.toml" kind="intersection"' in text
    assert "generated on" not in text  # netconvert's time stamp is dropped: builds are deterministic
    assert "tools/make_nets.py" in (NETS / "intersection.rou.xml").read_text()
    assert scenario_path_for(NETS / "intersection.net.xml") == SCENARIOS / "intersection.toml"


@pytest.mark.parametrize("name", NAMES)
def test_sumocfg_runs_in_sumo(name):
    sumo = shutil.which("sumo", path=str(netconvert_binary()).rsplit("/", 1)[0]) or "sumo"
    result = subprocess.run([sumo, "-c", str(NETS / f"{name}.sumocfg"), "--end", "1"], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr


@pytest.mark.parametrize("name", NAMES)
def test_geometry_fits_the_scenario(name):
    scenario = load_scenario(SCENARIOS / f"{name}.toml")
    network = read_network(net_path(name), scenario)
    g = network.geometry[0]
    farthest = (scenario.cases.obstacle_distance or scenario.cases.ego_distance)[1]
    assert g.obstacle_lane_pos_m >= farthest + scenario.vehicle.length_m  # the farthest start fits on the road
    if not scenario.is_static:
        xmin, ymin, xmax, ymax = g.junction_box
        assert xmin < 0 < xmax and ymin < 0 < ymax
        assert g.obstacle_xy[1] == pytest.approx(ymin)  # the ego's stop line is the junction's edge


def test_bad_networks_give_one_line_errors(tmp_path):
    scenario = load_scenario(SCENARIOS / "intersection.toml")
    with pytest.raises(NetworkError, match="network file not found"):
        read_network(tmp_path / "nope.net.xml", scenario)
    foreign = tmp_path / "foreign.net.xml"
    foreign.write_text('<?xml version="1.0"?>\n<net/>\n')
    with pytest.raises(NetworkError, match="not an abts network"):
        read_network(foreign, scenario)
    with pytest.raises(NetworkError, match="built for kind 'static_obstacle'"):
        read_network(NETS / "static_obstacle.net.xml", scenario)
    text = (NETS / "intersection.net.xml").read_text()
    broken = tmp_path / "intersection.net.xml"
    broken.write_text(text[: len(text) // 2])
    with pytest.raises(NetworkError, match="malformed network XML"):
        read_network(broken, scenario)
    shutil.copy(NETS / "intersection.rou.xml", tmp_path / "intersection.rou.xml")
    broken.write_text(text.replace('id="foe_in"', 'id="west_in"').replace("foe_in_0", "west_in_0"))
    with pytest.raises(NetworkError, match="lacks lane 'foe_in_0'"):
        read_network(broken, scenario)
    broken.write_text(text.replace("approach_length_m=100.0", "approach_length_m=90.0"))
    with pytest.raises(NetworkError, match="regenerate it with tools/make_nets.py"):
        read_network(broken, scenario)


def test_make_nets_reports_bad_scenarios(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text((SCENARIOS / "intersection.toml").read_text().replace("time_limit_s = 7.5", "time_limit_s = -1"))
    result = subprocess.run([sys.executable, "tools/make_nets.py", "--scenario", str(bad), "--out-dir", str(tmp_path)],
                            cwd=ROOT, capture_output=True, text=True)
    assert result.returncode == 1
    assert result.stderr.strip().splitlines() == [f"Error: {bad}: [episode] time_limit_s: must be > 0, got -1.0"]
    assert not list(tmp_path.glob("*.net.xml"))


def test_cars_of_another_size_are_refused(tmp_path):
    scenario = load_scenario(SCENARIOS / "static_obstacle.toml")
    shutil.copy(NETS / "static_obstacle.net.xml", tmp_path / "static_obstacle.net.xml")
    rou = (NETS / "static_obstacle.rou.xml").read_text().replace('length="5.00"', 'length="4.50"', 1)
    (tmp_path / "static_obstacle.rou.xml").write_text(rou)
    with pytest.raises(NetworkError, match="vType 'ego_type' is 4.5 × 1.8 m, but .* has 5.0 × 1.8 m"):
        read_network(tmp_path / "static_obstacle.net.xml", scenario)
