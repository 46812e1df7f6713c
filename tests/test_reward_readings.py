"""abts's episode rules make stopping near the obstacle pay; the paper read literally pays creeping.

docs/design.md asks for this to be tested with the returns of constant and rule-based
policies; ``tools/reward_readings.py`` prints the full table.
"""

from __future__ import annotations

import pytest
from conftest import net_path

from tools import reward_readings


@pytest.mark.parametrize("name", ["static_obstacle", "intersection"])
def test_stopping_beats_creeping_only_under_abts_rules(name):
    results = reward_readings.compare(str(net_path(name)), episodes=20, seed=7, policies=("idm", "crawl", "full-brake"))
    ours = {policy: values[0] for policy, values in results.items()}
    literal = {policy: values[2] for policy, values in results.items()}
    assert ours["idm"] > ours["crawl"] + 20 and ours["idm"] > ours["full-brake"] + 20
    assert (
        literal["crawl"] > literal["idm"]
    )  # the literal reading teaches creeping (the kinematic probe's finding, here in SUMO)
