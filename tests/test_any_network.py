"""The commands on networks abts did not make: abts-sites, abts-eval, abts-train, and K copies on one network.

SUMO's own ``tools/game/cross/cross.net.xml`` (from the eclipse-sumo wheel) and the generated
junction family in ``sumo_nets/family/`` stand in for a user's network.
"""

from __future__ import annotations

import csv
import gzip
import json
import shutil
from pathlib import Path

import gymnasium as gym
import libsumo
import numpy as np
import pytest
import sumo
import sumolib
from conftest import ROOT

import abts  # noqa: F401  (registers the environments)
from abts.envs import sites_cli
from abts.evaluate import cli as eval_cli

CROSS = Path(sumo.SUMO_HOME) / "tools" / "game" / "cross" / "cross.net.xml"
A10KW = Path(sumo.SUMO_HOME) / "tools" / "game" / "A10KW" / "osm.net.xml"  # an OSM import, 232 junctions
FAMILY = ROOT / "sumo_nets" / "family"


@pytest.fixture(autouse=True)
def own_cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("ABTS_CACHE", str(tmp_path_factory.getbasetemp() / "abts-cache"))


def test_abts_sites_lists_the_traffic_light_crossing(tmp_path, capsys):
    assert sites_cli.main(["--net", str(CROSS), "--csv", str(tmp_path / "sites.csv")]) == 0
    rows = list(csv.DictReader((tmp_path / "sites.csv").open()))
    assert list(rows[0]) == list(sites_cli.COLUMNS)
    assert {r["junction"] for r in rows} == {"0"} and all(r["traffic_light"] == "0" for r in rows)
    pairs = {(r["ego_from"], r["ego_to"], r["foe_from"], r["foe_to"]) for r in rows}
    assert ("1si", "2o", "2si", "3o") in pairs  # straight across straight
    assert all(r["ego_to"] != r["foe_to"] for r in rows)  # no merges
    assert all(r["usable"] == "yes" for r in rows)
    assert "32 of 32 sites usable" in capsys.readouterr().out


def test_abts_sites_errors_are_one_line(tmp_path, capsys):
    assert sites_cli.main(["--net", str(CROSS), "--junction", "nope"]) == 2
    assert capsys.readouterr().err.strip() == f"abts-sites: error: --junction nope: {CROSS} has no intersection site there"
    assert sites_cli.main(["--net", str(tmp_path / "missing.net.xml")]) == 2
    assert "network file not found" in capsys.readouterr().err


def test_abts_sites_sumocfg_opens_with_the_two_cars(tmp_path):
    assert sites_cli.main(["--net", str(CROSS), "--sumocfg", str(tmp_path / "look")]) == 0
    config = tmp_path / "look" / "cross.sumocfg"
    libsumo.start(["sumo", "-c", str(config), "--no-step-log", "true", "--no-warnings", "true"])
    try:
        libsumo.simulationStep()
        assert set(libsumo.vehicle.getIDList()) == {"ego.0", "foe.0"}
        assert libsumo.trafficlight.getRedYellowGreenState("0").count("G") == 1  # the ego's green only
    finally:
        libsumo.close()


def test_abts_eval_on_a_foreign_network_names_each_site(tmp_path):
    out = tmp_path / "eval"
    assert (
        eval_cli.main(
            [
                "--net",
                str(CROSS),
                "--policy",
                "pretrained",
                "--policy",
                "ttc-aeb",
                "--episodes",
                "4",
                "--workers",
                "1",
                "--fcd-cases",
                "1",
                "--plots",
                "1",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    rows = list(csv.DictReader((out / "episodes.csv").open()))
    assert list(rows[0])[:9] == [
        "junction",
        "ego_from",
        "ego_to",
        "foe_from",
        "foe_to",
        "ego_speed",
        "foe_speed",
        "ego_distance",
        "foe_distance",
    ]
    assert len(rows) == 8 and all(r["junction"] == "0" for r in rows)
    # A row replays: its case columns as a cases CSV give the same outcome.
    replay = tmp_path / "replay.csv"
    keys = list(rows[0])[:9] + ["case"]
    with replay.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=keys)
        writer.writeheader()
        writer.writerows({k: r[k] for k in keys} for r in rows if r["policy"] == "ttc-aeb")
    assert (
        eval_cli.main(
            [
                "--net",
                str(CROSS),
                "--policy",
                "ttc-aeb",
                "--cases",
                str(replay),
                "--workers",
                "1",
                "--plots",
                "0",
                "--out",
                str(tmp_path / "again"),
            ]
        )
        == 0
    )
    again = list(csv.DictReader((tmp_path / "again" / "episodes.csv").open()))
    assert [r["outcome"] for r in again] == [r["outcome"] for r in rows if r["policy"] == "ttc-aeb"]
    fcd = sorted((out / "fcd").glob("*.fcd.xml"))
    assert len(fcd) == 2
    cars = {v.id for v in sumolib.xml.parse_fast(str(fcd[0]), "vehicle", ["id", "x", "y"])}  # sumolib reads it
    assert cars == {"ego.0", "foe.0"}
    assert json.loads((out / "summary.json").read_text())["cases"] == 4


def test_abts_eval_refuses_a_case_at_an_unknown_site(tmp_path, capsys):
    cases = tmp_path / "cases.csv"
    cases.write_text(
        "junction,ego_from,ego_to,foe_from,foe_to,ego_speed,foe_speed,ego_distance,foe_distance\n"
        "0,1si,2o,nope,3o,15,15,45,45\n"
    )
    assert (
        eval_cli.main(["--net", str(CROSS), "--policy", "ttc-aeb", "--cases", str(cases), "--out", str(tmp_path / "o")]) == 2
    )
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"abts-eval: error: {cases}: row 2:") and "foe_from='nope'" in err
    cases.write_text("ego_speed,foe_speed,ego_distance,foe_distance\n15,15,45,45\n")
    assert (
        eval_cli.main(["--net", str(CROSS), "--policy", "ttc-aeb", "--cases", str(cases), "--out", str(tmp_path / "o")]) == 2
    )
    assert "must name its site" in capsys.readouterr().err


def test_gz_network_loads_like_the_plain_one(tmp_path):
    packed = tmp_path / "cross.net.xml.gz"
    packed.write_bytes(gzip.compress(CROSS.read_bytes()))
    case = {
        "junction": "0",
        "ego_from": "1si",
        "ego_to": "2o",
        "foe_from": "2si",
        "foe_to": "3o",
        "ego_speed": 15.0,
        "foe_speed": 12.0,
        "ego_distance": 45.0,
        "foe_distance": 45.0,
    }
    first = []
    for net in (CROSS, packed):
        env = gym.make("abts/Intersection-v0", net=str(net))
        obs, _ = env.reset(options={"case": case})
        first.append(obs)
        env.close()
    np.testing.assert_array_equal(first[0], first[1])


def test_k_copies_on_one_network_play_at_sites_apart():
    env = gym.make_vec("abts/Intersection-v0", num_envs=3, net=str(A10KW))
    try:
        env.reset(seed=0)
        sites = env.unwrapped.core.stepper.sites
        for a in range(3):
            for b in range(a + 1, 3):
                assert not sites[a].footprint & sites[b].footprint
        for _ in range(100):
            env.step(np.full(3, 0.3))
            sites = env.unwrapped.core.stepper.sites
            assert all(not sites[a].footprint & sites[b].footprint for a in range(3) for b in range(a + 1, 3))
    finally:
        env.close()
    with pytest.raises(ValueError, match="only 1 of its sites lie far enough apart for 2 copies"):
        gym.make_vec("abts/Intersection-v0", num_envs=2, net=str(CROSS))


@pytest.mark.slow
def test_train_over_a_folder_of_networks(tmp_path):
    from abts.training import train

    folder = tmp_path / "nets"
    folder.mkdir()
    for name in ("x045_l1_pri", "x120_l1_tls"):
        shutil.copy(FAMILY / f"{name}.net.xml", folder)
    out = tmp_path / "run"
    assert (
        train.main(
            [
                "--net",
                str(folder),
                "--scenario",
                str(ROOT / "scenarios" / "family" / "intersection.toml"),
                "--episodes",
                "6",
                "--eval-every",
                "3",
                "--eval-cases",
                "4",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    config = json.loads((out / "config.json").read_text())
    assert config["net"] == [str((folder / f"{n}.net.xml").resolve()) for n in ("x045_l1_pri", "x120_l1_tls")]
    assert (out / "last.pt").is_file() and len((out / "eval.csv").read_text().splitlines()) == 3
    assert len((out / "metrics.csv").read_text().splitlines()) == 7


def test_each_site_drives_its_own_route():
    """Sites whose paths share their first edges (the run-up, then straight on or a turn) each get their own route."""
    env = gym.make("abts/Intersection-v0", net=str(FAMILY / "x045_l1_pri.net.xml"))  # run-ups span two edges
    try:
        sites = env.unwrapped.core.network.sites
        ego_from = sites[0].ego_from
        exits = sorted({s.ego_to for s in sites if s.ego_from == ego_from})
        assert len(exits) > 1
        for ego_to in [*exits, exits[0]]:
            site = next(s for s in sites if (s.ego_from, s.ego_to) == (ego_from, ego_to))
            case = dict(zip(("junction", "ego_from", "ego_to", "foe_from", "foe_to"), site.key))
            env.reset(
                options={"case": {**case, "ego_speed": 15.0, "foe_speed": 12.0, "ego_distance": 45.0, "foe_distance": 45.0}}
            )
            route = tuple(libsumo.vehicle.getRoute("ego.0"))
            assert route == site.ego.edges[-len(route) :] and route[0] != ego_from and ego_to in route
    finally:
        env.close()


def test_abts_sites_on_abts_own_network_shows_its_one_site_and_box(tmp_path):
    assert sites_cli.main(["--net", str(ROOT / "sumo_nets" / "intersection.net.xml"), "--csv", str(tmp_path / "s.csv")]) == 0
    (row,) = list(csv.DictReader((tmp_path / "s.csv").open()))
    assert (row["junction"], row["ego_from"], row["foe_from"], row["usable"]) == ("center", "ego_in", "foe_in", "yes")
    # 5 m before the 3.2 m junction, 5 m after it, and a car's length: the rear has left.
    assert float(row["ego_box_m"]) == pytest.approx(5.0 + 3.2 + 5.0 + 5.0)
