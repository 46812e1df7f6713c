"""--ray on a local Ray gives the same episodes as local workers (skipped without the abts[ray] extra)."""

from __future__ import annotations

import pytest
from conftest import net_path

from abts.evaluate.cli import main

ray = pytest.importorskip("ray")
pytestmark = pytest.mark.slow  # a local Ray starts in seconds


def test_ray_matches_local_workers(tmp_path, monkeypatch):
    monkeypatch.delenv("RAY_ADDRESS", raising=False)  # a local Ray, whatever the machine says
    common = [
        "--policy",
        "ttc-aeb",
        "--policy",
        "full-throttle",
        "--net",
        str(net_path("intersection")),
        "--episodes",
        "8",
        "--seed",
        "2",
        "--plots",
        "0",
        "--workers",
        "2",
    ]
    assert main([*common, "--out", str(tmp_path / "local")]) == 0
    assert main([*common, "--ray", "--fcd", "--out", str(tmp_path / "ray")]) == 0
    assert (tmp_path / "ray" / "episodes.csv").read_text() == (tmp_path / "local" / "episodes.csv").read_text()
    assert len(list((tmp_path / "ray" / "fcd").glob("*.fcd.xml"))) == 8 * 2
    assert not ray.is_initialized()  # the run shut down the Ray it started
