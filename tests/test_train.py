"""abts-train: configuration, bad input, and real runs on the simulation (smoke, determinism, kill/resume, Ctrl-C).

Real runs go through subprocesses (one libsumo simulation per process; a SIGKILL
must hit a real process).  They use small networks and few episodes so the file
runs in well under a minute; the paper's networks are covered by the smoke run.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from abts import safe_pt
from abts.training.config import PRESETS, ConfigError, TrainConfig, preset
from abts.training.run_folder import EVAL_COLUMNS, METRICS_COLUMNS, WALL_CLOCK_COLUMNS
from abts.training.train import build_parser, main

ROOT = Path(__file__).resolve().parent.parent
NET = ROOT / "sumo_nets" / "intersection.net.xml"
STATIC_NET = ROOT / "sumo_nets" / "static_obstacle.net.xml"
SMALL = [
    "--net",
    str(NET),
    "--preset",
    "paper",
    "--hidden",
    "32,32",
    "--buffer-size",
    "2000",
    "--eval-every",
    "8",
    "--eval-cases",
    "3",
    "--checkpoint-every",
    "3",
    "--seed",
    "7",
]
EPISODES = 20


def train(args, **kw) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "abts.training.train", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=kw.pop("cwd", ROOT),
        timeout=kw.pop("timeout", 120),
        **kw,
    )


def rows(run: Path, name="metrics.csv") -> list[dict]:
    with open(run / name, newline="") as handle:
        return list(csv.DictReader(handle))


def without_wall_clock(table):
    return [{k: v for k, v in row.items() if k not in WALL_CLOCK_COLUMNS} for row in table]


def weights(path: Path) -> dict:
    agent = safe_pt.load(path)["agent"]
    return {f"{net}.{k}": v for net in ("actor", "critic", "target_actor", "target_critic") for k, v in agent[net].items()}


def assert_same_run(a: Path, b: Path):
    assert without_wall_clock(rows(a)) == without_wall_clock(rows(b))
    assert rows(a, "eval.csv") == rows(b, "eval.csv")
    wa, wb = weights(a / "last.pt"), weights(b / "last.pt")
    assert wa.keys() == wb.keys()
    assert all(torch.equal(wa[k], wb[k]) for k in wa)


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """An uninterrupted short run; the other runs are compared with it."""
    out = tmp_path_factory.mktemp("runs") / "reference"
    done = train([*SMALL, "--episodes", EPISODES, "--out", out])
    assert done.returncode == 0, done.stderr
    return out


# -- configuration ------------------------------------------------------------------------------------


def test_every_reward_setting_names_a_reward_weight():
    import dataclasses

    from abts.world.scenario import RewardWeights

    weights = {f.name for f in dataclasses.fields(RewardWeights)}
    settings = [f.name for f in dataclasses.fields(TrainConfig) if f.name.startswith("reward_")]
    assert settings and {name.removeprefix("reward_") for name in settings} <= weights
    every = TrainConfig(**{name: 0.5 for name in settings})
    assert every.reward_overrides() == {name.removeprefix("reward_"): 0.5 for name in settings}
    assert TrainConfig().reward_overrides() == {}  # the paper's: the scenario file's weights stay
    off = TrainConfig(reward_jerk=0.0)  # 0 switches a term off; it does not mean "keep the scenario's"
    assert off.reward_overrides() == {"jerk": 0.0}


def test_the_agents_defaults_are_the_paper_presets():
    from abts.agent.ddpg import DDPGConfig

    assert TrainConfig().agent_config() == DDPGConfig()  # the two dataclasses cannot drift apart
    assert preset("td3").agent_config().critics == 2


def test_paper_preset_is_the_papers_table():
    c = preset("paper")
    assert c == TrainConfig() and PRESETS["paper"] == {}
    assert c.hidden == (400, 200, 100, 200, 400)
    assert (c.actor_lr, c.critic_lr, c.buffer_size, c.batch_size, c.gamma, c.tau, c.episodes) == (
        5e-5,
        5e-4,
        20_000,
        16,
        0.99,
        0.001,
        2000,
    )
    assert c.updates_per_step == 1 and c.noise_decay == 1.0


def test_the_default_preset_is_td3_and_help_shows_the_papers_values_as_the_papers():
    from abts.training.config import DEFAULT_PRESET, GROUPS, defaults_text

    assert DEFAULT_PRESET == "residual" and build_parser().parse_args(["--net", "x"]).preset == "residual"
    assert sorted(sum(GROUPS.values(), ())) == sorted(TrainConfig.__dataclass_fields__)  # each field in one group
    assert defaults_text("critics") == "default 2 (residual); paper 1"
    assert defaults_text("eval_cases") == "default 200 (residual)"  # the paper gives no evaluation set: no "paper" value
    assert defaults_text("reward_jerk") == "default 0.5 (residual); paper 0"
    text = build_parser().format_help()
    for group in GROUPS:
        assert f"\n{group}:\n" in text


def test_make_train_runs_the_shipped_recipe_on_smaller_networks_and_train_full_the_recipe_itself():
    fast, shipped = preset("residual-fast"), preset("residual")
    assert fast.hidden == (128, 128) and shipped.hidden == (400, 200, 100, 200, 400)
    assert fast.best_by == "collisions" and dataclasses.replace(fast, hidden=shipped.hidden, best_by="success") == shipped
    makefile = (ROOT / "Makefile").read_text()
    assert "abts-train --net $(NET) --preset residual-fast $(ARGS)" in makefile.split("\ntrain-full:")[0]
    assert "abts-train --net $(NET) $(ARGS)" in makefile.split("\ntrain-full:")[1].split("\n\n")[0]


def test_configuration_doc_is_current():
    from abts.training.config import markdown

    assert (ROOT / "docs" / "configuration.md").read_text() == markdown() + "\n", (
        "run: python -m abts.training.config > docs/configuration.md"
    )


def test_every_field_is_a_flag_with_help():
    parser = build_parser()
    flags = {a.dest: a for a in parser._actions}
    for name in TrainConfig.__dataclass_fields__:
        assert name in flags, name
        assert len(flags[name].help) > 20, name
    args = parser.parse_args(["--hidden", "64,32", "--actor-lr", "1e-3", "--episodes", "5"])
    assert (args.hidden, args.actor_lr, args.episodes) == ((64, 32), 1e-3, 5)


@pytest.mark.parametrize(
    "change, message",
    [
        ({"actor_lr": -1.0}, "--actor-lr must be a positive number"),
        ({"batch_size": 64, "buffer_size": 32}, "--batch-size 64 is larger than --buffer-size 32"),
        ({"gamma": 1.5}, "--gamma must lie in [0, 1]"),
        ({"tau": 0.0}, "--tau must lie in (0, 1]"),
        ({"episodes": 0}, "--episodes must be at least 1"),
        ({"hidden": ()}, "--hidden must be positive layer sizes"),
        ({"fast_case_share": 1.5}, "--fast-case-share must lie in [0, 1]"),
    ],
)
def test_config_errors_name_the_flag(change, message):
    with pytest.raises(ConfigError) as err:
        TrainConfig(**change)
    assert message in str(err.value)


def test_config_round_trips_through_json():
    c = TrainConfig(hidden=(8, 4), seed=3)
    assert TrainConfig.from_dict(json.loads(json.dumps(c.to_dict()))) == c
    with pytest.raises(ConfigError, match="unknown setting"):
        TrainConfig.from_dict({"learning_rate": 1})


# -- bad input ----------------------------------------------------------------------------------------


def _error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("abts-train: error: ")
    assert "Traceback" not in err[0]
    return err[0]


@pytest.mark.parametrize(
    "args, words",
    [
        (["--net", "sumo_nets/nope.net.xml"], "network file not found"),
        (["--net", str(NET), "--scenario", "scenarios/nope.toml"], "scenario file not found"),
        (["--net", str(NET), "--scenario", str(ROOT / "scenarios" / "static_obstacle.toml")], "built for kind"),
        (["--net", str(NET), "--actor-lr", "-0.1"], "--actor-lr must be a positive number"),
        (["--net", str(NET), "--batch-size", "64", "--buffer-size", "32"], "larger than --buffer-size"),
        (["--net", str(NET), "--envs", "0"], "--envs must be at least 1"),
        ([], "--net is required"),
    ],
)
def test_bad_input_is_one_line_and_writes_nothing(args, words, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "run"
    assert main([*args, "--out", str(out)]) == 2
    assert words in _error_line(capsys)
    assert not out.exists() and not (tmp_path / "runs").exists()


def test_resume_without_checkpoint(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert main(["--resume", str(tmp_path / "empty")]) == 2
    assert "no checkpoint last.pt" in _error_line(capsys)
    assert main(["--resume", str(tmp_path / "missing")]) == 2
    assert "no such run folder" in _error_line(capsys)
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "last.pt").write_text("not a checkpoint")
    assert main(["--resume", str(tmp_path / "bad")]) == 2
    assert "not a torch archive (not an abts checkpoint)" in _error_line(capsys)


@pytest.mark.slow
def test_out_holding_another_run_is_refused(reference, capsys):
    before = {p.name: p.stat().st_mtime_ns for p in reference.iterdir()}
    assert main(["--net", str(NET), "--out", str(reference), "--episodes", "2"]) == 2
    assert "holds another run" in _error_line(capsys)
    assert {p.name: p.stat().st_mtime_ns for p in reference.iterdir()} == before


@pytest.mark.slow
def test_resume_mends_a_best_pt_a_kill_left_behind_last_pt(reference, tmp_path):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(reference, run)
    state = safe_pt.load(run / "last.pt")
    older = {**state, "episodes_done": 8, "best": {**state["best"], "episode": 8}}
    torch.save(older, run / "best.pt")
    torch.save({**state, "best": older["best"]}, run / "last.pt")
    untouched = (run / "best.pt").read_bytes()
    assert main(["--resume", str(run)]) == 0  # last.pt names an older best: best.pt is consistent, left alone
    assert (run / "best.pt").read_bytes() == untouched
    # Killed after last.pt, before best.pt, at an evaluation that improved the best:
    torch.save({**state, "best": {**state["best"], "episode": state["episodes_done"]}}, run / "last.pt")
    assert main(["--resume", str(run)]) == 0
    assert (run / "best.pt").read_bytes() == (run / "last.pt").read_bytes()
    # Both written: best.pt already holds that episode and is left alone (here: a copy saved apart from last.pt).
    torch.save(safe_pt.load(run / "last.pt"), run / "best.pt")
    untouched = (run / "best.pt").read_bytes()
    assert main(["--resume", str(run)]) == 0
    assert (run / "best.pt").read_bytes() == untouched
    (run / "best.pt").write_text("damaged")  # unreadable: mended from last.pt, not a traceback
    assert main(["--resume", str(run)]) == 0
    assert (run / "best.pt").read_bytes() == (run / "last.pt").read_bytes()


@pytest.mark.slow
def test_resume_refuses_changed_hyperparameters(reference, capsys):
    assert main(["--resume", str(reference), "--actor-lr", "0.1"]) == 2
    assert "cannot change --actor-lr" in _error_line(capsys)
    assert main(["--resume", str(reference), "--episodes", "3"]) == 2
    assert "already has 20 episodes" in _error_line(capsys)


@pytest.mark.slow
def test_init_from_bad_sources_is_one_line_and_writes_nothing(reference, tmp_path, capsys):
    out = tmp_path / "fine"
    policy_only = sorted((reference / "evals").glob("ep*.pt"))[0]
    shorter = tmp_path / "intersection_5_steps.toml"  # the same task, observed over 5 steps instead of 10
    shorter.write_text(
        (ROOT / "scenarios" / "intersection.toml").read_text().replace("history_steps = 10", "history_steps = 5")
    )
    for args, words in (
        (
            [*SMALL, "--scenario", str(shorter), "--init-from", str(reference)],
            "observation layout history_steps=10 does not match intersection's 5",
        ),
        ([*SMALL, "--init-from", str(tmp_path / "missing")], "no such checkpoint"),
        ([*SMALL, "--init-from", str(policy_only)], "holds no critics"),
        (["--net", str(NET), "--init-from", str(reference)], "it has --hidden (32, 32)"),  # the paper's networks
        ([*SMALL, "--obs-scale-position-m", "20", "--init-from", str(reference)], "--obs-scale-position-m 50.0"),
        ([*SMALL, "--obs-scale-velocity-mps", "20", "--init-from", str(reference)], "--obs-scale-velocity-mps 30.0"),
        ([*SMALL, "--critics", "2", "--init-from", str(reference)], "it has --critics 1"),
        ([*SMALL, "--init-from", str(reference / "config.json")], "--init-from " + str(reference / "config.json")),
        (["--resume", str(reference), "--init-from", str(reference)], "give one of them"),
    ):
        assert main([*args, "--out", str(out)]) == 2
        assert words in _error_line(capsys)
        assert not out.exists()


@pytest.mark.slow
def test_init_from_starts_a_new_run_from_the_sources_networks_and_resumes_as_its_own(reference, tmp_path):
    out = tmp_path / "fine"
    # No update in 2 episodes (learning starts later): the networks saved are the source's, unchanged.
    done = train(
        [*SMALL, "--episodes", 2, "--learning-starts", 100_000, "--reward-jerk", 1.0, "--init-from", reference, "--out", out]
    )
    assert done.returncode == 0, done.stderr
    source, fine = weights(reference / "last.pt"), weights(out / "last.pt")
    assert source.keys() == fine.keys() and all(torch.equal(source[k], fine[k]) for k in source)
    state = safe_pt.load(out / "last.pt")
    assert (state["episodes_done"], state["updates"], len(rows(out))) == (2, 0, 2)  # its own counters
    agent = state["agent"]
    assert agent["actor_optimizer"]["state"] == agent["critic_optimizer"]["state"] == {}  # fresh optimisers
    assert agent["updates_done"] == 0
    record = json.loads((out / "config.json").read_text())["init_from"]
    assert record["path"] == str((reference / "last.pt").resolve()) and record["episodes_done"] == EPISODES
    assert record["scenario_name"] == "intersection"
    assert len(record["sha256"]) == 64 and state["run"]["init_from"] == record
    resumed = train(["--resume", out, "--episodes", 4])
    assert resumed.returncode == 0, resumed.stderr
    assert len(rows(out)) == 4


# -- real runs ----------------------------------------------------------------------------------------


@pytest.mark.slow
def test_smoke_run_folder_contents(tmp_path):
    """A few dozen episodes of the paper preset (its networks) on the real simulation."""
    from abts.control.policy import load
    from abts.envs.env import load_world

    done = train(["--net", NET, "--preset", "paper", "--episodes", 24, "--eval-every", 12, "--eval-cases", 5], cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    (run,) = (tmp_path / "runs").iterdir()
    assert run.name == "intersection__paper__s0"  # named after scenario, preset and seed
    assert {"config.json", "metrics.csv", "eval.csv", "last.pt", "best.pt", "reward_curve.png", "tb"} <= {
        p.name for p in run.iterdir()
    }
    config = json.loads((run / "config.json").read_text())
    assert config["hidden"] == [400, 200, 100, 200, 400] and config["episodes"] == 24 and config["preset"] == "paper"
    assert '"actor_lr": 5e-05' in done.stdout  # the resolved configuration is printed at the start
    table = rows(run)
    assert [int(r["episode"]) for r in table] == list(range(1, 25))
    assert list(table[0]) == list(METRICS_COLUMNS)
    assert {r["outcome"] for r in table} <= {"collision", "early_stop", "high_speed", "safe"}
    assert all(int(r["steps"]) >= 1 and float(r["env_steps_per_s"]) > 0 for r in table)
    assert sum(int(r["steps"]) for r in table) > 16  # so updates ran: losses are numbers
    assert all(r["critic_loss"] != "nan" for r in table[5:])
    evals = rows(run, "eval.csv")
    assert [int(r["episode"]) for r in evals] == [12, 24]
    assert all(
        abs(sum(float(r[f"{o}_rate"]) for o in ("collision", "early_stop", "high_speed", "safe")) - 1) < 1e-9 for r in evals
    )
    assert (run / "reward_curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert any(p.name.startswith("events.out.tfevents") for p in (run / "tb").iterdir())
    scenario, _ = load_world(NET)
    policy = load(run / "best.pt", scenario)
    assert policy.config["net"] == str(NET.resolve()) and policy.scenario["name"] == "intersection"  # sumo_nets: a link
    obs = torch.zeros(3, 40).numpy()
    actions = policy(obs)
    assert actions.shape == (3, 1) and (abs(actions) <= 1).all()
    static, _ = load_world(STATIC_NET)
    with pytest.raises(ValueError, match="trained for intersection"):
        load(run / "best.pt", static)
    # the policy of every evaluation is kept; best.pt's is one of them
    assert sorted(p.name for p in (run / "evals").iterdir()) == ["ep00012.pt", "ep00024.pt"]
    best_episode = safe_pt.load(run / "best.pt")["best"]["episode"]
    kept = load(run / "evals" / f"ep{best_episode:05d}.pt", scenario)
    assert (kept(obs) == actions).all()
    assert_eval_matches_abts_eval(run, evals[-1], 5, tmp_path)


def assert_eval_matches_abts_eval(run: Path, row: dict, cases: int, tmp_path: Path):
    """A training-time evaluation equals abts-eval's of the policy kept for it, on the same cases."""
    from abts.evaluate.cli import main as abts_eval

    out = tmp_path / f"check_{row['episode']}"
    policy = run / "evals" / f"ep{int(row['episode']):05d}.pt"
    assert (
        abts_eval(
            [
                "--policy",
                str(policy),
                "--net",
                str(NET),
                "--episodes",
                str(cases),
                "--seed",
                "12345",
                "--workers",
                "1",
                "--plots",
                "0",
                "--zone",  # the judge the run was trained and evaluated with (the paper preset's box)
                json.loads((run / "config.json").read_text())["zone"],
                "--out",
                str(out),
            ]
        )
        == 0
    )
    (summary,) = json.loads((out / "summary.json").read_text())["policies"].values()
    assert float(row["success_rate"]) == pytest.approx(summary["success_rate"])
    assert float(row["jerk_rms_mps3"]) == pytest.approx(summary["jerk_rms"], rel=1e-6)
    assert float(row["peak_decel_p95_mps2"]) == pytest.approx(summary["max_decel_p95"], rel=1e-6)


@pytest.mark.slow
def test_same_seed_same_run(reference, tmp_path):
    again = tmp_path / "again"
    done = train([*SMALL, "--episodes", EPISODES, "--out", again])
    assert done.returncode == 0, done.stderr
    assert_same_run(reference, again)
    other = train([*SMALL[:-1], "8", "--episodes", 3, "--eval-every", 0, "--out", tmp_path / "other"])
    assert other.returncode == 0, other.stderr
    assert without_wall_clock(rows(tmp_path / "other")) != without_wall_clock(rows(reference))[:3]


def _wait_for_rows(run: Path, count: int, process: subprocess.Popen, timeout=60.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if (run / "metrics.csv").exists() and len((run / "metrics.csv").read_text().splitlines()) > count:
            return
        assert process.poll() is None, process.communicate()
        time.sleep(0.02)
    raise AssertionError(f"{run}: fewer than {count} rows after {timeout} s")


@pytest.mark.slow
def test_resume_after_sigkill_matches_an_uninterrupted_run(reference, tmp_path):
    run = tmp_path / "killed"
    cmd = [sys.executable, "-m", "abts.training.train", *map(str, SMALL), "--episodes", str(EPISODES), "--out", str(run)]
    process = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _wait_for_rows(run, 11, process)  # mid-run: past an evaluation, between checkpoints
    process.send_signal(signal.SIGKILL)
    process.wait()
    done_before = safe_pt.load(run / "last.pt")["episodes_done"]
    assert 0 < done_before < EPISODES
    resumed = train(["--resume", run])
    assert resumed.returncode == 0, resumed.stderr
    assert len(rows(run)) == EPISODES
    assert_same_run(reference, run)


@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_stop_signal_saves_and_the_resumed_run_equals_one_never_stopped(reference, tmp_path, signum):
    """Ctrl-C, or a batch system's SIGTERM: the run saves, exits 130, and resumes to the same metrics.csv."""
    run = tmp_path / "interrupted"
    cmd = [sys.executable, "-m", "abts.training.train", *map(str, SMALL), "--episodes", str(EPISODES), "--out", str(run)]
    process = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _wait_for_rows(run, 5, process)
    process.send_signal(signum)
    _, err = process.communicate(timeout=60)
    assert process.returncode == 130, err
    assert "Traceback" not in err and "--resume" in err
    state = safe_pt.load(run / "last.pt")
    assert state["episodes_done"] == len(rows(run)) < EPISODES
    resumed = train(["--resume", run])
    assert resumed.returncode == 0, resumed.stderr
    assert_same_run(reference, run)


@pytest.mark.slow
def test_resume_of_a_finished_run_does_nothing(reference, capsys):
    before = {p.name: p.stat().st_mtime_ns for p in reference.iterdir()}
    assert main(["--resume", str(reference)]) == 0
    assert "nothing to do" in capsys.readouterr().out
    assert {p.name: p.stat().st_mtime_ns for p in reference.iterdir()} == before


@pytest.mark.slow
def test_several_copies_in_one_simulation(tmp_path):
    """--envs K: K scenario copies (abts.envs.vector) feed one agent; one row per finished episode."""
    run = tmp_path / "vector"
    done = train([*SMALL, "--envs", 3, "--episodes", 10, "--eval-every", 5, "--eval-cases", 4, "--out", run])
    assert done.returncode == 0, done.stderr
    table = rows(run)
    assert [int(r["episode"]) for r in table] == list(range(1, 11))
    assert {r["outcome"] for r in table} <= {"collision", "early_stop", "high_speed", "safe"}
    evals = rows(run, "eval.csv")
    assert [int(r["episode"]) for r in evals] == [5, 10]
    assert all(float(r["safe_rate"]) * 4 == round(float(r["safe_rate"]) * 4) for r in evals)  # 4 cases counted, not 6
    assert_eval_matches_abts_eval(run, evals[-1], 4, tmp_path)
    state = safe_pt.load(run / "last.pt")
    assert state["env_steps"] >= sum(int(r["steps"]) for r in table)
    assert state["updates"] == state["env_steps"] - 15  # one update per env step once a minibatch is stored


def test_out_of_a_run_killed_before_its_first_checkpoint_can_be_reused(tmp_path):
    from abts.training.run_folder import TrainError
    from abts.training.run_folder import check_out as _check_out

    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text("{}")
    (run / "metrics.csv").write_text(",".join(METRICS_COLUMNS) + "\n")
    _check_out(run)  # nothing was trained: starting again loses nothing
    (run / "last.pt").write_bytes(b"")
    with pytest.raises(TrainError, match="holds another run"):
        _check_out(run)
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    with pytest.raises(TrainError, match="is not empty"):
        _check_out(other)


@pytest.mark.slow
def test_fresh_start_over_an_older_abts_run_killed_before_its_first_checkpoint(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text("{}")
    old_header = "episode,return,outcome\n"  # an older abts's columns: nothing was trained, nothing to keep
    (run / "metrics.csv").write_text(old_header)
    (run / "eval.csv").write_text(old_header)
    done = train([*SMALL, "--episodes", 3, "--out", run])
    assert done.returncode == 0, done.stderr
    assert [int(r["episode"]) for r in rows(run)] == [1, 2, 3]
    assert (run / "eval.csv").read_text().splitlines()[0] == ",".join(EVAL_COLUMNS)


@pytest.mark.slow
def test_tuned_preset_warms_up_at_random_and_trains_on_the_comfort_reward(tmp_path):
    from abts.training.train import Trainer

    config = preset(
        "tuned", episodes=2, hidden=(16,), buffer_size=500, batch_size=16, random_steps=30, learning_starts=30, eval_every=0
    )
    assert (config.reward_brake_effort, config.reward_jerk, config.batch_size) == (0.2, 1.0, 16)
    run = {"net": str(NET), "scenario": str(ROOT / "scenarios" / "intersection.toml")}
    trainer = Trainer(config, run, tmp_path, progress=False)
    try:
        assert trainer.scenario.reward.brake_effort == 0.2 and trainer.scenario.reward.jerk == 1.0
        greedy = trainer.agent.act(torch.zeros(1, 40).numpy())
        live = torch.ones(1, dtype=torch.bool).numpy()
        warm = [trainer.rollout.explore(greedy, 0.0, live)[0, 0] for _ in range(200)]
        assert min(warm) < -0.8 and max(warm) > 0.8  # uniform over [-1, 1], not the actor's output
        trainer.rollout.env_steps = config.random_steps
        assert trainer.rollout.explore(greedy, 0.0, live)[0, 0] == pytest.approx(
            float(greedy[0, 0])
        )  # after it: μ(s) (no noise at scale 0)
    finally:
        trainer.close()
    assert PRESETS["paper"] == {}  # the paper preset keeps the paper's reward (comfort weights 0)
    assert TrainConfig().reward_brake_effort is None and TrainConfig().reward_jerk is None  # the scenario file's: 0


@pytest.mark.slow
def test_td3_run_resumes_bit_for_bit(tmp_path):
    """TD3's second critic, policy delay and target noise (torch's generator) survive a checkpoint."""
    td3 = [*SMALL, "--critics", "2", "--target-noise", "0.2", "--policy-delay", "2"]
    whole, split = tmp_path / "whole", tmp_path / "split"
    assert train([*td3, "--episodes", "12", "--out", whole]).returncode == 0
    first = train([*td3, "--episodes", "6", "--out", split])
    assert first.returncode == 0, first.stderr
    resumed = train(["--resume", split, "--episodes", "12"])
    assert resumed.returncode == 0, resumed.stderr
    assert without_wall_clock(rows(whole)) == without_wall_clock(rows(split))
    a, b = (safe_pt.load(run / "last.pt")["agent"] for run in (whole, split))
    assert {"critic2", "target_critic2"} <= a.keys() and a["updates_done"] == b["updates_done"] > 0
    for net in ("actor", "critic", "critic2", "target_actor", "target_critic", "target_critic2"):
        assert all(torch.equal(a[net][k], b[net][k]) for k in a[net])
    assert json.loads((whole / "config.json").read_text())["critics"] == 2


def test_td3_preset_is_the_paper_with_td3s_fixes_and_comfort_terms():
    paper, td3 = preset("paper"), preset("td3")
    changed = {name for name in TrainConfig.__dataclass_fields__ if getattr(paper, name) != getattr(td3, name)}
    assert changed == {
        "critics",
        "target_noise",
        "policy_delay",
        "pre_activation_weight",
        "reward_brake_effort",
        "reward_jerk",
        "reward_hard_brake",
        "eval_cases",
        "zone",
        "observation",
    }
    assert (td3.reward_hard_brake, td3.eval_cases, td3.zone, paper.zone) == (2.0, 200, "conflict", "box")
    assert (td3.observation, paper.observation) == ("invariant", "paper")
    assert (td3.critics, td3.target_noise, td3.target_noise_clip, td3.policy_delay) == (2, 0.2, 0.5, 2)


def test_best_checkpoint_rule_puts_collisions_first_only_when_asked():
    from abts.training.train import best_key

    crashes = {"success_rate": 0.95, "collision_rate": 0.045, "mean_return": 40.0}  # safe more often, but crashes
    speeds = {"success_rate": 0.92, "collision_rate": 0.005, "mean_return": 39.0}  # speeds past instead
    assert best_key(crashes, "success") > best_key(speeds, "success")
    assert best_key(speeds, "collisions") > best_key(crashes, "collisions")
    assert best_key({**speeds, "mean_return": 41.0}, "collisions") > best_key(speeds, "collisions")
    with pytest.raises(ConfigError, match="--best-by"):
        TrainConfig(best_by="return")


@pytest.mark.slow
def test_resuming_a_run_from_an_older_abts_is_refused_before_anything_is_written(reference, tmp_path, capsys):
    import shutil

    old = tmp_path / "old"
    shutil.copytree(reference, old)
    shutil.rmtree(old / "evals")
    lines = (old / "eval.csv").read_text().splitlines()
    older = [",".join(line.split(",")[:8]) for line in lines]  # eval.csv before the comfort columns
    (old / "eval.csv").write_text("\n".join(older) + "\n")
    before = {p.name: p.read_bytes() for p in old.iterdir() if p.is_file()}
    assert main(["--resume", str(old), "--episodes", str(EPISODES + 4)]) == 2
    assert "eval.csv: its columns episode,success_rate" in _error_line(capsys)
    assert {p.name: p.read_bytes() for p in old.iterdir() if p.is_file()} == before
    assert not (old / "evals").exists()


def test_a_log_with_other_columns_is_refused_not_overwritten(tmp_path):
    from abts.training.run_folder import EVAL_COLUMNS, CsvLog, TrainError

    older = tmp_path / "eval.csv"
    text = "episode,success_rate,mean_return\n100,0.5,1.0\n"
    older.write_text(text)
    with pytest.raises(TrainError, match="eval.csv: its columns episode,success_rate,mean_return are not this abts's"):
        CsvLog(older, EVAL_COLUMNS)
    assert older.read_text() == text


@pytest.mark.slow
def test_resuming_a_checkpoint_of_another_format_is_refused(reference, tmp_path, capsys):
    import shutil

    other = tmp_path / "other"
    shutil.copytree(reference, other)
    state = safe_pt.load(other / "last.pt")
    torch.save({**state, "format": "abts-train-1"}, other / "last.pt")
    assert main(["--resume", str(other), "--episodes", str(EPISODES + 4)]) == 2
    assert "not an abts-train checkpoint (expected format 'abts-train-2')" in _error_line(capsys)


@pytest.mark.parametrize("envs", [1, 3])
def test_shield_explores_behind_the_filter(tmp_path, envs):
    """--shield (alone, a switch): every tried action passes the safety filter; no collision on the avoidable
    training cases of the intersection, where the first episodes' random actions otherwise hit the crossing car."""
    run = tmp_path / f"shield{envs}"
    done = train(
        [
            "--net",
            "sumo_nets/intersection.net.xml",
            "--preset",
            "td3",
            "--episodes",
            30,
            "--envs",
            envs,
            "--eval-every",
            0,
            "--shield",
            "--out",
            run,
        ]
    )
    assert done.returncode == 0, done.stderr
    assert json.loads((run / "config.json").read_text())["shield"] is True
    table = rows(run)
    assert len(table) == 30
    assert any(float(r["shield_rate"]) > 0 for r in table)
    plain = tmp_path / f"plain{envs}"
    assert (
        train(
            [
                *("--net", "sumo_nets/intersection.net.xml", "--preset", "td3", "--episodes", 30),
                *("--envs", envs, "--eval-every", 0, "--out", plain),
            ]
        ).returncode
        == 0
    )
    assert all(float(r["shield_rate"]) == 0 for r in rows(plain))
    collisions = sum(r["outcome"] == "collision" for r in table)
    assert collisions < sum(r["outcome"] == "collision" for r in rows(plain))


def test_a_mixture_of_scenarios_trains_one_policy_for_all(tmp_path):
    """--net over networks of different scenarios: each plays its own, one policy learns them all ("unified")."""
    from abts.control.policy import load
    from abts.world.scenario import load_scenario

    run = tmp_path / "mixture"
    done = train(
        [
            "--net",
            STATIC_NET,
            "--net",
            NET,
            "--net",
            ROOT / "sumo_nets" / "pedestrian.net.xml",
            "--episodes",
            12,
            "--eval-every",
            12,
            "--eval-cases",
            6,
            "--hidden",
            "32,32",
            "--out",
            run,
        ]
    )
    assert done.returncode == 0, done.stderr
    config = json.loads((run / "config.json").read_text())
    assert config["scenario_name"] == "unified" and config["scenario"] is None
    policy = load(run / "best.pt")
    assert policy.scenario["kind"] == "unified"
    assert policy.scenario["scenarios"] == ["static_obstacle", "intersection", "pedestrian"]
    for name in ("static_obstacle", "intersection", "pedestrian"):  # it drives in every scenario it learned
        load(run / "best.pt", load_scenario(ROOT / "scenarios" / f"{name}.toml"))
    assert len(rows(run, "eval.csv")) == 1


def test_validation_plays_on_networks_it_never_trains_on_and_roads_of_a_stated_range(tmp_path):
    """--val-net: the greedy evaluations (and best.pt) are judged on other networks' sites; --friction-min/max
    draw every training and evaluation case's μ from the range."""
    from abts.training.train import Trainer, prepare

    family = ROOT / "sumo_nets" / "family" / "x090_l1_pri.net.xml"
    args = build_parser().parse_args(
        ["--net", str(NET), "--val-net", str(family), "--friction-min", "0.3", "--friction-max", "0.6"]
        + ["--eval-cases", "8", "--episodes", "2", "--out", str(tmp_path / "val")]
    )
    config, run, out, _, _ = prepare(args)
    assert run["val_net"] == [str(family.resolve())]
    out.mkdir()
    trainer = Trainer(config, run, out, progress=False)
    try:
        assert {case.net for case in trainer.eval_cases} == {str(family.resolve())}
        assert all(0.3 <= case.friction <= 0.6 for case in trainer.eval_cases)
        result = trainer.evaluate()
        assert result["episode"] == 0 and 0.0 <= result["collision_rate"] <= 1.0
    finally:
        trainer.close()


def test_a_friction_range_needs_both_ends():
    with pytest.raises(ConfigError, match="friction-max"):
        TrainConfig(friction_min=0.3)
    with pytest.raises(ConfigError, match="friction-max"):
        TrainConfig(friction_min=0.6, friction_max=0.3)


def test_a_mixture_draws_each_scenario_as_often_however_many_networks_it_has():
    from abts.envs.network_choice import NetworkChoice

    family = sorted((ROOT / "sumo_nets" / "family").glob("*.net.xml"))[:3]
    env = NetworkChoice([*family, ROOT / "sumo_nets" / "pedestrian.net.xml"])
    try:
        env.reset(seed=0)
        draws = [env._draw() for _ in range(400)]
    finally:
        env.close()
    assert 0.4 < draws.count(3) / len(draws) < 0.6  # the one pedestrian street: half the episodes


def test_scenario_weights_make_a_scenario_more_frequent_and_name_what_is_wrong(tmp_path):
    """--scenario-weights intersection=3: three intersection episodes for each pedestrian one; a name the mixture
    does not play, or a weight that is not positive, is refused in one line."""
    from abts.envs.network_choice import NetworkChoice
    from abts.world.network import NetworkError

    family = sorted((ROOT / "sumo_nets" / "family").glob("*.net.xml"))[:3]
    nets = [*family, ROOT / "sumo_nets" / "pedestrian.net.xml"]
    config = TrainConfig(scenario_weights="intersection=3")
    env = NetworkChoice(nets, scenario_weights=config.scenario_weight_map())
    try:
        env.reset(seed=0)
        draws = [env._draw() for _ in range(800)]
    finally:
        env.close()
    assert 0.20 < draws.count(3) / len(draws) < 0.30  # the pedestrian street: a quarter of the episodes
    with pytest.raises(NetworkError, match=r"\['stop_sign'\].*intersection, pedestrian"):
        NetworkChoice(nets, scenario_weights={"stop_sign": 2.0})
    with pytest.raises(NetworkError, match="nothing to weigh"):
        NetworkChoice(family, scenario_weights={"intersection": 2.0})
    lone = train(["--net", NET, "--scenario-weights", "intersection=2", "--episodes", 1, "--out", tmp_path / "lone"])
    assert lone.returncode == 2 and "--scenario-weights" in lone.stderr.strip().splitlines()[-1]
    for text in ("intersection", "intersection=0", "intersection=-1", "intersection=x", "a=1,a=2", ","):
        with pytest.raises(ConfigError, match="--scenario-weights"):
            TrainConfig(scenario_weights=text)


class _FullThrottle:
    """A stand-in for a learned policy that always asks for full throttle (what the filter must overrule)."""

    def inputs(self, obs, friction):
        return obs

    def __call__(self, obs):
        return [1.0]


def test_eval_shield_judges_the_policy_behind_the_filter(tmp_path):
    """--eval-shield: the evaluation's episodes play P+shield; full throttle then collides far less than alone."""
    from abts.envs.env import AbtsEnv
    from abts.evaluate.runner import play_cases
    from abts.training.train import evaluation_cases

    with pytest.raises(ConfigError, match="--envs 1"):
        TrainConfig(eval_shield=True, envs=2)
    env = AbtsEnv(net=NET)
    try:
        cases = evaluation_cases(env, 16, 7)
        alone = [outcome for outcome, _ in play_cases(env, cases, _FullThrottle())]
        behind = [outcome for outcome, _ in play_cases(env, cases, _FullThrottle(), shield=True)]
    finally:
        env.close()
    assert alone.count("collision") >= 5
    assert behind.count("collision") < alone.count("collision") / 3
    run = tmp_path / "judged"
    done = train([*SMALL, "--shield", "--eval-shield", "--episodes", 2, "--eval-every", 2, "--eval-cases", 4, "--out", run])
    assert done.returncode == 0, done.stderr
    assert json.loads((run / "config.json").read_text())["eval_shield"] is True and len(rows(run, "eval.csv")) == 1


def test_caps_weights_are_checked_and_the_paper_has_none():
    assert not preset("paper").caps and not preset("td3").caps
    assert preset("td3", caps_temporal=1.0).agent_config().caps
    with pytest.raises(ConfigError, match="--caps-temporal must be 0 or more"):
        TrainConfig(caps_temporal=-1.0)
    with pytest.raises(ConfigError, match="--caps-spatial-std must be a positive number"):
        TrainConfig(caps_spatial_std=0.0)
