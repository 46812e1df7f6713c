"""The training grid: which abts-train command each run gets."""

from __future__ import annotations

import json

import pytest
import torch

from abts.results import cli, runs


def grid_options(tmp_path, *more):
    return cli.get_options(["--work-dir", str(tmp_path), *more])


def started(run, done, wanted, preset="td3"):
    run.mkdir(parents=True)
    (run / "config.json").write_text(json.dumps({"episodes": wanted, "preset": preset}))
    torch.save({"episodes_done": done}, run / "last.pt")


def command(options, preset="td3", seed=1):
    return runs.train_command(options, options.folders, "intersection", preset, seed)


def test_a_new_run_names_its_preset_and_seed(tmp_path):
    """The trainer's default preset may change; the grid's runs must not change with it."""
    options = grid_options(tmp_path)
    new = command(options, "paper", 2)
    assert new[new.index("--preset") + 1] == "paper" and new[new.index("--seed") + 1] == "2"
    assert new[new.index("--out") + 1] == str(tmp_path / "runs" / "intersection__paper__s2")
    assert "--episodes" not in new
    assert command(grid_options(tmp_path, "--episodes", "300"))[-2:] == ["--episodes", "300"]


def test_a_killed_run_resumes_and_a_finished_one_is_skipped(tmp_path):
    options = grid_options(tmp_path)
    started(options.folders.run("intersection", "td3", 1), done=120, wanted=300)
    assert command(options)[1:] == ["--resume", str(options.folders.run("intersection", "td3", 1))]
    started(options.folders.run("intersection", "td3", 2), done=300, wanted=300)
    assert command(options, seed=2) is None


def test_a_run_folder_of_another_preset_is_refused(tmp_path):
    options = grid_options(tmp_path)
    started(options.folders.run("intersection", "td3", 1), done=10, wanted=300, preset="paper")
    with pytest.raises(runs.RunError, match="holds a run of preset paper, not td3"):
        command(options)


def test_the_grid_is_scenario_by_preset_by_seed(tmp_path):
    options = grid_options(tmp_path, "--scenarios", "stop_sign", "--presets", "td3", "paper", "--seeds", "1", "2")
    assert list(runs.grid(options)) == [
        ("stop_sign", "td3", 1),
        ("stop_sign", "td3", 2),
        ("stop_sign", "paper", 1),
        ("stop_sign", "paper", 2),
    ]
