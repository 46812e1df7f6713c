"""Residual policies on idm (``abts-train --residual idm``): the file records it, abts-eval drives idm + residual."""

from __future__ import annotations

import csv

import numpy as np
import pytest
import torch
from conftest import SCENARIOS, net_path

from abts.agent.actor_critic import Actor
from abts.control.policy import FORMAT, Policy, PolicyError, describe_scenario, from_dict, load, save
from abts.control.wrappers import Residual, compose, residual_of
from abts.evaluate.cli import main as evaluate
from abts.training.config import ConfigError, preset
from abts.training.train import main as train
from abts.world.scenario import load_scenario

RESIDUAL = {"base": "idm", "scale": 0.5}


def zero_residual_policy(path, scenario_name: str, layout: str = "paper"):
    """A residual policy whose actor outputs exactly 0 (its last layer zeroed): it must drive as idm."""
    scenario = load_scenario(SCENARIOS / f"{scenario_name}.toml")
    described = describe_scenario(scenario, layout=layout)
    actor = Actor(np.ones(scenario.episode.history_steps * described["features"]))
    with torch.no_grad():
        last = [m for m in actor.net if isinstance(m, torch.nn.Linear)][-1]
        last.weight.zero_()
        last.bias.zero_()
    save(Policy(actor, described, {}, residual=RESIDUAL), path)
    return path


def episodes(out) -> dict:
    with open(out / "episodes.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    by_policy = {}
    for row in rows:
        by_policy.setdefault(row.pop("policy"), []).append(row)
    return by_policy


@pytest.mark.parametrize("name", ["intersection", "static_obstacle"])
def test_a_zero_residual_drives_exactly_as_idm_alone_and_behind_the_filter(name, tmp_path):
    policy = str(zero_residual_policy(tmp_path / "zero.pt", name))
    out = tmp_path / "out"
    argv = ["--net", str(net_path(name)), "--episodes", "8", "--seed", "3", "--workers", "1", "--out", str(out)]
    for spec in ("idm", policy, "idm+shield", f"{policy}+shield"):
        argv += ["--policy", spec]
    assert evaluate(argv) == 0
    played = episodes(out)
    assert played["zero"] == played["idm"] and played["zero+shield"] == played["idm+shield"]
    assert {r["outcome"] for r in played["idm"]} <= {"safe", "collision", "early_stop", "high_speed"}


def test_the_residual_is_idm_plus_the_scaled_output_clipped():
    assert compose(0.2, 1.0, 0.5) == pytest.approx(0.7)
    assert compose(-0.9, -1.0, 0.5) == -1.0
    assert residual_of(compose(0.2, 0.4, 0.5), 0.2, 0.5) == pytest.approx(0.4)
    assert residual_of(1.0, -1.0, 0.5) == 1.0  # beyond the residual's reach: its bound


def test_the_residual_round_trips_through_the_policy_file_and_old_files_load_as_before(tmp_path):
    path = zero_residual_policy(tmp_path / "r.pt", "intersection")
    loaded = load(path)
    assert loaded.residual == RESIDUAL and loaded.to_dict()["residual"] == RESIDUAL
    old = {k: v for k, v in loaded.to_dict().items() if k != "residual"}
    assert old["format"] == FORMAT and from_dict(old).residual is None
    assert "residual" not in from_dict(old).to_dict()
    with pytest.raises(PolicyError, match="residual on 'pid'"):
        from_dict(old | {"residual": {"base": "pid", "scale": 0.5}})
    shielded = load(path, shield=True)  # abts.policy.load's P+shield: idm + residual, then the filter
    assert isinstance(shielded.inner, Residual)


def test_paper_preset_has_no_residual_and_bad_settings_name_the_flag():
    assert preset("paper").residual is None and preset("td3").residual is None
    assert preset("td3", residual="idm").residual_spec() == {"base": "idm", "scale": 0.25}
    with pytest.raises(ConfigError, match="--residual must be one of idm"):
        preset("td3", residual="pid")
    with pytest.raises(ConfigError, match="--residual-scale must lie in"):
        preset("td3", residual="idm", residual_scale=0.0)
    with pytest.raises(ConfigError, match="--residual plays its rule one copy at a time: it needs --envs 1"):
        preset("td3", residual="idm", envs=2)


def test_refusal_on_the_command_line_is_one_line(tmp_path, capsys):
    out = tmp_path / "run"
    argv = ["--net", str(net_path("intersection")), "--residual", "idm", "--envs", "2", "--out", str(out)]
    assert train(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [
        "abts-train: error: --residual plays its rule one copy at a time: it needs --envs 1 (--preset td3 runs K copies)"
    ]
    assert not out.exists()


def test_a_residual_run_behind_the_filter_trains_evaluates_and_saves_a_residual_policy(tmp_path, capsys):
    out = tmp_path / "run"
    nets = [str(net_path(n)) for n in ("intersection", "static_obstacle")]
    argv = ["--net", nets[0], "--net", nets[1], "--residual", "idm", "--residual-scale", "0.3", "--shield"]
    argv += ["--eval-shield", "--episodes", "4", "--eval-every", "2", "--eval-cases", "4", "--out", str(out)]
    assert train(argv) == 0
    capsys.readouterr()
    best = load(out / "best.pt")
    assert best.residual == {"base": "idm", "scale": 0.3}
    assert load(out / "evals" / "ep00002.pt").residual == best.residual
    with open(out / "eval.csv", newline="") as handle:
        assert [row["episode"] for row in csv.DictReader(handle)] == ["2", "4"]
    eval_out = tmp_path / "eval"
    argv = ["--net", nets[0], "--policy", f"{out / 'best.pt'}+shield", "--episodes", "3", "--workers", "1"]
    assert evaluate([*argv, "--out", str(eval_out)]) == 0
