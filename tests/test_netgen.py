"""Generated networks: reproducible from the scenario files, loadable by SUMO, checked on use."""

from __future__ import annotations

import shutil
import subprocess
import sys

import pytest
import sumolib
from conftest import NAMES, NETS, ROOT, SCENARIOS, net_path

from abts.world.network import NetworkError, read_network, scenario_path_for
from abts.world.scenario import load_scenario
from abts.world.sumo_programs import netconvert_binary


def test_committed_networks_match_a_fresh_build():
    result = subprocess.run([sys.executable, "tools/make_nets.py", "--check"], cwd=ROOT, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr


def test_outputs_record_what_made_them():
    text = (NETS / "intersection.net.xml").read_text()
    assert 'abts scenario="scenarios/intersection.toml" kind="intersection"' in text
    assert "generated on" not in text  # netconvert's time stamp is dropped: builds are deterministic
    for generated in ("rou.xml", "scene.rou.xml", "view.xml", "con.xml", "sumocfg"):
        assert "tools/make_nets.py" in (NETS / f"intersection.{generated}").read_text()
    assert scenario_path_for(NETS / "intersection.net.xml").resolve() == (SCENARIOS / "intersection.toml").resolve()


#: The kinds whose scenes hold only cars (the pedestrian street's scene: tests/test_pedestrian.py).
CAR_NAMES = [name for name in NAMES if name != "pedestrian"]


@pytest.mark.parametrize("name", NAMES)
def test_sumocfg_runs_in_sumo(name):
    sumo = shutil.which("sumo", path=str(netconvert_binary()).rsplit("/", 1)[0]) or "sumo"
    result = subprocess.run([sumo, "-c", str(NETS / f"{name}.sumocfg"), "--end", "1"], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr


def net_length(name: str, lane: str) -> float:
    return sumolib.net.readNet(str(net_path(name))).getLane(lane).getLength()


@pytest.mark.parametrize("name", CAR_NAMES)
def test_geometry_fits_the_scenario(name):
    scenario = load_scenario(SCENARIOS / f"{name}.toml")
    network = read_network(net_path(name), scenario)
    site = network.sites[0]
    farthest = (scenario.cases.obstacle_distance or scenario.cases.lead_gap or scenario.cases.ego_distance)[1]
    assert site.ego.run_up_m >= farthest + scenario.vehicle.length_m  # the farthest start fits on the road
    if not scenario.on_gap:
        shape = sumolib.net.readNet(str(net_path(name))).getNode("center").getShape()
        ymin = min(y for _, y in shape)
        assert min(x for x, _ in shape) < 0 < max(x for x, _ in shape) and ymin < 0 < max(y for _, y in shape)
        # The ego's stop line is the junction's edge; its body enters the safety box the safety distance before it.
        assert site.ego.stop_m == pytest.approx(net_length(name, "ego_in_0"))
        assert site.ego.box_m[0] == pytest.approx(site.ego.stop_m - scenario.episode.safety_distance_m, abs=1e-5)
        assert site.ego.crossing_m[0] == pytest.approx(site.ego.stop_m, abs=1e-5)


def test_bad_networks_give_one_line_errors(tmp_path):
    scenario = load_scenario(SCENARIOS / "intersection.toml")
    with pytest.raises(NetworkError, match="network file not found"):
        read_network(tmp_path / "nope.net.xml", scenario)
    foreign = tmp_path / "foreign.net.xml"
    foreign.write_text('<?xml version="1.0"?>\n<net version="1.20"/>\n')
    with pytest.raises(NetworkError, match="no junction fits intersection"):
        read_network(foreign, scenario)
    foreign.write_text('<?xml version="1.0"?>\n<net version="1.20"><edge id="a"\n')
    with pytest.raises(NetworkError, match="cannot read its junctions"):
        read_network(foreign, scenario)
    foreign.write_text('<?xml version="1.0"?>\n<routes/>\n')
    with pytest.raises(NetworkError, match="not a SUMO network"):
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
    result = subprocess.run(
        [sys.executable, "tools/make_nets.py", "--scenario", str(bad), "--out-dir", str(tmp_path)],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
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


# Opens a .sumocfg as a user would (no command line but -c), in a separate process: libsumo
# holds one simulation per process, and this one must not take over the test process's.
_OPEN_SUMOCFG = """
import json, sys, libsumo
libsumo.start(["sumo", "-c", sys.argv[1], "--no-step-log", "true", "--no-warnings", "true"])
libsumo.simulationStep()
first = {v: [*libsumo.vehicle.getPosition(v), libsumo.vehicle.getSpeed(v)] for v in libsumo.vehicle.getIDList()}
min_speed, collisions = {v: s for v, (_, _, s) in first.items()}, set()
while libsumo.simulation.getMinExpectedNumber() > 0 and libsumo.simulation.getTime() < libsumo.simulation.getEndTime():
    libsumo.simulationStep()
    collisions |= {(c.collider, c.victim, c.type) for c in libsumo.simulation.getCollisions()}
    for v in libsumo.vehicle.getIDList():
        min_speed[v] = min(min_speed[v], libsumo.vehicle.getSpeed(v))
last = {v: list(libsumo.vehicle.getPosition(v)) for v in libsumo.vehicle.getIDList()}
print(json.dumps({"step_s": libsumo.simulation.getDeltaT(), "end_s": libsumo.simulation.getTime(), "first": first,
                  "last": last, "min_speed": min_speed, "collisions": sorted(collisions)}))
libsumo.close()
"""


def open_sumocfg(name: str) -> dict:
    import json

    done = subprocess.run(
        [sys.executable, "-c", _OPEN_SUMOCFG, str(NETS / f"{name}.sumocfg")], capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


@pytest.mark.parametrize("name", CAR_NAMES)
def test_sumocfg_opens_with_the_representative_case(name):
    from abts.world.generate import representative_case

    scenario = load_scenario(SCENARIOS / f"{name}.toml")
    site = read_network(net_path(name), scenario).sites[0]
    case, run = representative_case(scenario), open_sumocfg(name)
    assert run["step_s"] == scenario.episode.step_s and run["end_s"] == pytest.approx(scenario.episode.time_limit_s)
    first = run["first"]
    # The cars stand where abts's stepper would put them for this case (front bumpers, SUMO coordinates).
    if name == "static_obstacle":
        assert set(first) == {"ego.0", "obstacle.0"}
        assert first["obstacle.0"] == pytest.approx([site.target_xy[0] + scenario.vehicle.length_m, 0.0, 0.0], abs=0.01)
        assert first["ego.0"] == pytest.approx(
            [site.target_xy[0] - case["obstacle_distance"], 0.0, case["ego_speed"]], abs=0.01
        )
    elif name == "lead_vehicle":  # the car ahead's rear bumper at the site's target, the ego its gap behind
        assert set(first) == {"ego.0", "lead.0"}
        length = scenario.vehicle.length_m
        assert first["lead.0"] == pytest.approx([site.target_xy[0] + length, 0.0, case["lead_speed"]], abs=0.01)
        assert first["ego.0"] == pytest.approx([site.target_xy[0] - case["lead_gap"], 0.0, case["ego_speed"]], abs=0.01)
    elif name == "stop_sign":
        assert set(first) == {"ego.0"}
        assert first["ego.0"] == pytest.approx(
            [0.0, site.target_xy[1] - case["obstacle_distance"], case["ego_speed"]], abs=0.01
        )
    else:
        assert set(first) == {"ego.0", "foe.0"}
        net = sumolib.net.readNet(str(net_path(name)))
        ego_stop, foe_stop = net.getLane("ego_in_0").getShape()[-1], net.getLane("foe_in_0").getShape()[-1]
        assert first["ego.0"] == pytest.approx([0.0, ego_stop[1] - case["ego_distance"], case["ego_speed"]], abs=0.01)
        assert first["foe.0"] == pytest.approx([foe_stop[0] - case["foe_distance"], 0.0, case["foe_speed"]], abs=0.01)


def test_sumocfg_cars_behave_as_in_the_scenario():
    from abts.world.generate import representative_case

    scenario = load_scenario(SCENARIOS / "static_obstacle.toml")
    static = open_sumocfg("static_obstacle")  # SUMO's driver stops behind the stopped car, at the safety distance
    gap_m = static["last"]["obstacle.0"][0] - scenario.vehicle.length_m - static["last"]["ego.0"][0]
    assert not static["collisions"] and static["min_speed"]["ego.0"] < scenario.episode.stopped_speed_mps
    assert gap_m == pytest.approx(scenario.episode.safety_distance_m, abs=0.5)
    follow = open_sumocfg("lead_vehicle")  # the car ahead brakes to a stop; SUMO's driver stops behind it
    assert not follow["collisions"] and follow["min_speed"]["lead.0"] < 0.1 and follow["min_speed"]["ego.0"] < 0.5
    assert follow["last"]["lead.0"][0] - scenario.vehicle.length_m - follow["last"]["ego.0"][0] >= 4.5
    stop = open_sumocfg("stop_sign")  # it stops at the stop sign, then goes on
    assert stop["min_speed"]["ego.0"] < 0.1 and stop["last"]["ego.0"][1] > 0
    cross = open_sumocfg("intersection")  # the crossing car ignores the ego's right of way and runs into it
    foe_speed = representative_case(load_scenario(SCENARIOS / "intersection.toml"))["foe_speed"]
    assert cross["min_speed"]["foe.0"] == pytest.approx(foe_speed)  # it never slowed for the junction
    assert [kind for *_, kind in cross["collisions"]] == ["junction"]


def test_the_stepper_loads_no_representative_cars(make_env):
    env = make_env("intersection")
    env.reset(options={"case": {"ego_speed": 15.0, "foe_speed": 15.0, "ego_distance": 45.0, "foe_distance": 45.0}})
    assert env.core.stepper.vehicle_count() == 2
    assert {"intersection.scene.rou.xml", "intersection.view.xml"} <= {p.name for p in NETS.iterdir()}
