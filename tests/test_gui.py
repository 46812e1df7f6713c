"""Watching it drive: abts-eval --gui and abts-view in sumo-gui, under a virtual display (xvfb-run).

The GUI tests need Debian's ``xvfb`` package (``.ci/run`` installs it on CI); without
``xvfb-run`` they skip.  The bad-input tests need no display.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys

import pytest
import sumolib
from conftest import NAMES, NETS, SCENARIOS, net_path

from abts.evaluate import view
from abts.evaluate.cli import main as eval_main
from abts.world.network import read_network
from abts.world.scenario import load_scenario
from abts.world.stepper import SumoStepper

XVFB = shutil.which("xvfb-run")
needs_display = pytest.mark.skipif(
    XVFB is None, reason="xvfb-run not found (Debian package xvfb): no virtual display for sumo-gui"
)
EVAL = [sys.executable, "-m", "abts.evaluate.cli"]
VIEW = [sys.executable, "-m", "abts.evaluate.view"]


def under_xvfb(command, timeout_s: float = 240, **kwargs) -> subprocess.CompletedProcess:
    """``command`` under a virtual display; past ``timeout_s`` the test fails, its whole process group (xvfb-run, the
    X server, the command and its children) killed rather than left hanging."""
    # -a: a free display number, so parallel runs do not collide.
    with subprocess.Popen(
        [XVFB, "-a", *command], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True, **kwargs
    ) as process:
        try:
            out, err = process.communicate(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            out, err = process.communicate()
            pytest.fail(f"{' '.join(map(str, command))} did not end within {timeout_s:g} s; stderr: {err[-2000:]}")
    return subprocess.CompletedProcess(process.args, process.returncode, out, err)


def positions(fcd_path):
    """{(time, vehicle or person): (x, y)} of an FCD file, to 2 decimals as SUMO writes them."""
    return {
        (step.time, v.id): (v.x, v.y)
        for step in sumolib.xml.parse(str(fcd_path), "timestep")
        for v in [*(step.vehicle or []), *(step.person or [])]
    }


@needs_display
def test_eval_gui_plays_the_same_episodes_as_headless(tmp_path):
    common = [
        "--policy",
        "pretrained",
        "--policy",
        "ttc-aeb",
        "--net",
        str(net_path("intersection")),
        "--episodes",
        "2",
        "--seed",
        "4",
        "--plots",
        "0",
    ]
    done = under_xvfb([*EVAL, *common, "--gui", "--gui-delay", "100", "--out", str(tmp_path / "gui")], timeout_s=120)
    assert done.returncode == 0, done.stderr[-2000:]
    assert eval_main([*common, "--workers", "1", "--out", str(tmp_path / "headless")]) == 0
    gui_rows = (tmp_path / "gui" / "episodes.csv").read_text()
    assert gui_rows == (tmp_path / "headless" / "episodes.csv").read_text()
    assert len(gui_rows.splitlines()) == 1 + 2 * 2


@needs_display
def test_eval_gui_in_real_time_ends_with_its_episodes(tmp_path):
    """At the default delay (real time) the window plays only the requested policy's episodes (the oracle's and the
    drivability plans' play headless meanwhile) and the command ends after them, with the same rows as headless."""
    common = ["--net", str(net_path("intersection")), "--episodes", "2"]
    done = under_xvfb([*EVAL, *common, "--gui", "--out", str(tmp_path / "gui")], timeout_s=120)
    assert done.returncode == 0, done.stderr[-2000:]
    assert eval_main([*common, "--workers", "1", "--out", str(tmp_path / "headless")]) == 0
    gui_rows = (tmp_path / "gui" / "episodes.csv").read_text()
    assert gui_rows == (tmp_path / "headless" / "episodes.csv").read_text()
    assert len(gui_rows.splitlines()) == 1 + 2


@needs_display
@pytest.mark.parametrize("name", NAMES)
def test_view_replays_what_abts_eval_recorded(tmp_path, name):
    """Persons too: abts-view replays the pedestrian as a pedestrian-shaped vehicle (sumo-gui 1.28 crashes on a
    replayed person)."""
    out = tmp_path / "eval"
    assert (
        eval_main(
            [
                "--policy",
                "ttc-aeb",
                "--net",
                str(net_path(name)),
                "--episodes",
                "3",
                "--fcd-cases",
                "1",
                "--workers",
                "1",
                "--plots",
                "0",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    recorded = out / "fcd" / "s0_0__ttc-aeb.fcd.xml"
    replayed = tmp_path / "replayed.fcd.xml"
    # The network comes from the file's own header; arguments after -- go to sumo-gui.
    done = under_xvfb([*VIEW, str(recorded), "--delay", "0", "--quit-on-end", "--", "--fcd-output", str(replayed)])
    assert done.returncode == 0, done.stderr[-2000:]
    got, wanted = positions(replayed), positions(recorded)
    assert got.keys() == wanted.keys()  # every car and person at every recorded step, and nothing else
    for key, (x, y) in wanted.items():  # cars exactly; a person on a walking area may land up to 0.5 m off its spot
        assert (
            (got[key] == (x, y))
            if not key[1].startswith("pedestrian")
            else abs(float(got[key][0]) - float(x)) + abs(float(got[key][1]) - float(y)) < 0.5
        ), key


def test_view_bad_input_is_one_line(tmp_path, capsys):
    fcd = tmp_path / "x.fcd.xml"
    fcd.write_text(
        '<fcd-export><timestep time="0.00"><vehicle id="ego.0" x="0" y="0" type="ego_type" '
        'lane="road_0"/></timestep></fcd-export>\n'
    )
    not_xml = tmp_path / "notes.txt"
    not_xml.write_text("hello\n")
    problems = {
        "file not found": [str(tmp_path / "missing.fcd.xml")],
        "not an FCD file (root element <net>": [str(net_path("intersection"))],
        "not an FCD file (malformed XML": [str(not_xml)],
        "its header names no network; pass --net": [str(fcd)],
        "has no lane 'road_0'": [str(fcd), "--net", str(net_path("intersection"))],
        "--delay must be ≥ 0": [str(fcd), "--delay", "-5"],
    }
    for expected, argv in problems.items():
        assert view.main(argv) == 2, expected
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("abts-view: error: ") and expected in err, err


@pytest.mark.parametrize("display, expected", [(None, "DISPLAY is not set"), (":4242", "no X server runs on DISPLAY=:4242")])
def test_view_needs_a_display(tmp_path, capsys, monkeypatch, display, expected):
    # sumo-gui's toolkit would end the process itself: the display is checked before it starts.
    fcd = tmp_path / "x.fcd.xml"
    fcd.write_text(
        '<fcd-export><timestep time="0.00"><vehicle id="ego.0" x="0" y="0" type="ego_type" '
        'lane="road_0"/></timestep></fcd-export>\n'
    )
    monkeypatch.setattr(sys, "platform", "linux")
    if display is None:
        monkeypatch.delenv("DISPLAY", raising=False)
    else:
        monkeypatch.setenv("DISPLAY", display)
    assert view.main([str(fcd), "--net", str(net_path("static_obstacle"))]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and expected in err, err


def test_gui_stepper_refuses_fcd_before_starting():
    scenario = load_scenario(SCENARIOS / "static_obstacle.toml")
    stepper = SumoStepper(read_network(NETS / "static_obstacle.net.xml", scenario), scenario, gui=True)
    with pytest.raises(ValueError, match="FCD output needs a headless simulation"):
        stepper.restart(fcd_path="never.fcd.xml")
