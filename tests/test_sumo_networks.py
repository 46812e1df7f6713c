"""Every network the eclipse-sumo wheel ships is read by ``abts-sites``: it lists sites, or says in one line why none.

Also the two ways reading used to end in a traceback: a junction SUMO wrote no ``<request>`` for
(``tools/game/grid6``'s unregulated junctions, where sumolib's ``areFoes`` raised KeyError), and a
truncated network file (lxml's parse error, or gzip's end of stream).
"""

from __future__ import annotations

import gzip
import re
from pathlib import Path

import libsumo
import pytest
import sumo
import sumolib
from conftest import SCENARIOS
from lxml import etree

from abts.envs import sites_cli
from abts.world.scenario import load_scenario
from abts.world.sites import _centre_line, _passenger_connections, _polyline_gap, derive_sites, needs_of
from tools import sumo_networks

HOME = Path(sumo.SUMO_HOME)
NETWORKS = sumo_networks.every_network()
GRID6 = HOME / "tools" / "game" / "grid6" / "grid6.net.xml"
CROSS = HOME / "tools" / "game" / "cross" / "cross.net.xml"
INGOLSTADT = HOME / "tools" / "game" / "fkk_in" / "ingolstadt.net.xml.gz"
SUMMARY = re.compile(r"^\d+ of \d+ sites usable for \S+ at \d+ junctions \(read in [\d.]+ s")


@pytest.fixture(autouse=True)
def own_cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("ABTS_CACHE", str(tmp_path_factory.getbasetemp() / "abts-cache"))


def abts_sites(capsys, *argv) -> tuple[int, list[str], list[str]]:
    status = sites_cli.main([str(a) for a in argv])
    captured = capsys.readouterr()
    return status, captured.out.splitlines(), captured.err.splitlines()


def test_the_wheel_ships_the_networks_walked_here():
    assert len(NETWORKS) >= 28, NETWORKS  # 28 in eclipse-sumo 1.x when this was written
    assert GRID6 in NETWORKS and INGOLSTADT in NETWORKS


@pytest.mark.slow  # about 90 s in all: DRT's 1 033 junctions alone take about 50 s to derive
@pytest.mark.parametrize("path", NETWORKS, ids=[str(p.relative_to(HOME)) for p in NETWORKS])
def test_every_network_lists_its_sites_or_says_in_one_line_why_none(capsys, path):
    status, out, err = abts_sites(capsys, "--net", path)
    assert status == 0 and not err, err
    if len(out) == 1:
        assert out[0].startswith(f"{path}: no intersection site: "), out
        assert len(out[0]) > len(f"{path}: no intersection site: ") + 10  # a reason follows
    else:
        assert out[0].split()[:5] == ["junction", "ego_from", "ego_to", "foe_from", "foe_to"], out[0]
        assert len(out) >= 3 and SUMMARY.match(out[-1]), out[-1]


def test_a_network_without_sites_says_why_in_one_line(capsys):
    rail = HOME / "tools" / "game" / "rail" / "net.net.xml"
    assert abts_sites(capsys, "--net", rail) == (
        0,
        [f"{rail}: no intersection site: passenger cars may drive through none of its 24 junctions"],
        [],
    )
    highway = HOME / "tools" / "game" / "highway" / "highway.net.xml"
    status, out, err = abts_sites(capsys, "--net", highway)
    assert status == 0 and not err and len(out) == 1
    assert out[0].startswith(f"{highway}: no intersection site: ") and "merges and forks only" in out[0]
    status, out, err = abts_sites(capsys, "--net", GRID6, "--junction", "gneJ17", "--usable")
    assert status == 0 and not err
    assert out == [f"{GRID6}: no usable intersection site: none of its 6 sites is usable (e.g. ego run-up 42.9 m < 50.0 m)"]


# -- a junction without <request> ------------------------------------------------------------------


def test_grid6s_unregulated_junctions_have_no_request_and_no_internal_foes():
    """Why the sites there come from geometry: neither the file nor libsumo says which connections conflict."""
    net = sumolib.net.readNet(str(GRID6), withInternal=True)
    unregulated = sorted(n.getID() for n in net.getNodes() if n.getType() == "unregulated")
    assert unregulated == ["gneJ10", "gneJ12", "gneJ14", "gneJ17"]
    junctions = {j.get("id"): j for j in etree.parse(str(GRID6)).getroot().iter("junction")}
    assert all(not junctions[j].findall("request") for j in unregulated)
    assert junctions["0/0"].findall("request")  # the traffic lights do have theirs
    with pytest.raises(KeyError):
        net.getNode("gneJ14").areFoes(0, 1)
    libsumo.start(["sumo", "-n", str(GRID6), "--no-step-log", "true", "--no-warnings", "true"])
    try:
        assert all(libsumo.lane.getInternalFoes(f":gneJ14_{k}_0") == () for k in range(6))
        assert libsumo.lane.getInternalFoes(":0/0_1_0")  # a traffic light's connections do have foes
    finally:
        libsumo.close()


def test_sites_at_a_junction_without_request_are_the_crossing_connections(capsys):
    needs = needs_of(load_scenario(SCENARIOS / "intersection.toml"))
    sites = derive_sites(GRID6, needs, junctions=["gneJ14"])
    # bottom_in's three lanes go right (gneE31), straight (gneE28) and left (gneE27); gneE26, gneE29 and gneE30
    # merge into bottom_out's three lanes.  The straight one crosses gneE30's path, the left turn gneE29's and
    # gneE30's; every other pair runs a lane apart (3.2 m or more between centre lines).
    assert {s.key[1:] for s in sites} == {
        ("bottom_in", "gneE28", "gneE30", "bottom_out"),
        ("bottom_in", "gneE27", "gneE29", "bottom_out"),
        ("bottom_in", "gneE27", "gneE30", "bottom_out"),
        ("gneE30", "bottom_out", "bottom_in", "gneE28"),
        ("gneE29", "bottom_out", "bottom_in", "gneE27"),
        ("gneE30", "bottom_out", "bottom_in", "gneE27"),
    }
    assert all(s.junction_type == "unregulated" and s.tls is None for s in sites)
    assert all(s.ego.stop_m < s.ego.conflict_m < s.ego.edge_start_m[s.ego.approach + 1] for s in sites)
    status, out, err = abts_sites(capsys, "--net", GRID6)
    assert status == 0 and not err
    rows = [line.split() for line in out[1:-1]]
    assert {r[0] for r in rows if r[5] == "unregulated"} == {"gneJ10", "gneJ12", "gneJ14", "gneJ17"}
    assert {r[5] for r in rows} == {"unregulated", "traffic_light"} and SUMMARY.match(out[-1])


def test_the_geometric_rule_gives_the_request_bits_at_a_junction_that_has_them():
    """On cross.net.xml's traffic light every candidate pair's ``areFoes`` is what the centre lines say."""
    needs = needs_of(load_scenario(SCENARIOS / "intersection.toml"))
    net = sumolib.net.readNet(str(CROSS), withInternal=True)
    node = net.getNode("0")
    connections = _passenger_connections(node)
    index = {id(c): node.getLinkIndex(c) for c in connections}
    compared = foes = 0
    for a in connections:
        for b in connections:
            if a.getFrom() == b.getFrom() or a.getTo() == b.getTo():
                continue
            geometric = _polyline_gap(_centre_line(net, a), _centre_line(net, b)) < needs.width_m
            assert geometric == node.areFoes(index[id(a)], index[id(b)]), (a, b)
            compared, foes = compared + 1, foes + geometric
    assert (compared, foes) == (84, 32)  # the 32 sites abts-sites lists there


# -- truncated files -----------------------------------------------------------------------------


@pytest.mark.parametrize("fraction", [0.1, 0.5, 0.97])
def test_a_truncated_network_is_one_error_line(tmp_path, capsys, fraction):
    data = CROSS.read_bytes()
    truncated = tmp_path / "cross.net.xml"
    truncated.write_bytes(data[: int(len(data) * fraction)])
    status, out, err = abts_sites(capsys, "--net", truncated)
    assert status == 2 and not out and len(err) == 1, err
    assert err[0].startswith(f"abts-sites: error: {truncated}: malformed network XML ("), err


def test_a_truncated_gzipped_network_is_one_error_line(tmp_path, capsys):
    data = INGOLSTADT.read_bytes()
    cut = tmp_path / "ingolstadt.net.xml.gz"
    cut.write_bytes(data[: len(data) // 2])
    status, out, err = abts_sites(capsys, "--net", cut)
    assert (status, out, err) == (
        2,
        [],
        [f"abts-sites: error: {cut}: damaged gzip file (Compressed file ended before the end-of-stream marker was reached)"],
    )
    # Whole gzip, truncated XML inside it.
    whole = tmp_path / "inner.net.xml.gz"
    text = gzip.decompress(data)
    whole.write_bytes(gzip.compress(text[: len(text) // 2]))
    status, out, err = abts_sites(capsys, "--net", whole)
    assert status == 2 and not out and len(err) == 1
    assert err[0].startswith(f"abts-sites: error: {whole}: malformed network XML ("), err


# -- the survey -----------------------------------------------------------------------------------


def test_the_survey_is_one_table_with_a_reason_where_there_is_no_site(tmp_path):
    rail = HOME / "tools" / "game" / "rail" / "net.net.xml"
    broken = tmp_path / "broken.net.xml"
    broken.write_bytes(CROSS.read_bytes()[:20000])
    lines = sumo_networks.survey([CROSS, rail, broken]).splitlines()
    assert lines[0].startswith("| network") and lines[1].startswith("|---")
    cells = [[c.strip() for c in line.strip("|").split("|")] for line in lines[2:]]
    assert cells[0][:6] == ["tools/game/cross/cross.net.xml", "9", "32", "32", "1", cells[0][5]] and not cells[0][7]
    assert cells[1][:5] == ["tools/game/rail/net.net.xml", "24", "0", "0", "0"]
    assert cells[1][7] == "passenger cars may drive through none of its 24 junctions"
    assert cells[2][0] == str(broken) and cells[2][7].startswith("error: malformed network XML (")
