#!/usr/bin/env python3
"""Regenerate abts's results: train, evaluate, ship the policies, write docs/results.md.

    python tools/results.py                                  # everything (`make results`)
    python tools/results.py --stage report                   # rewrite the report from existing runs
    python tools/results.py --scenarios intersection --seeds 1 --episodes 300 --work-dir /tmp/r

Stages, each skipping work that is already complete (a killed run resumes):

1. ``train``: ``abts-train`` for every scenario × preset × seed, ``--jobs`` at a time;
2. ``ship``: per scenario, every finished run's ``best.pt`` (any preset and seed, or
   ``--ship-preset``'s; with ``--ship-candidates K``, its K best training-time
   evaluations, from the policies abts-train keeps in ``evals/``) is evaluated on
   validation cases (``--validation-episodes`` sampled with the trainer's evaluation
   seed, never the test cases); the one with the fewest avoidable collisions, then the
   safest, then the smoothest becomes ``policies/<scenario>.pt`` (:data:`SELECTION`);
3. ``evaluate``: ``abts-eval`` of every seed's policy and the baselines on held-out
   cases (``--eval-episodes`` sampled with ``--eval-seed``, which no training run
   uses) and on a grid over the paper's whole speed range, plus one intersection
   episode for the paper's Figure 4;
4. ``report``: ``docs/results.md`` and its figures, from the run and evaluation folders.
"""

from __future__ import annotations

import argparse
import csv
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

SCENARIOS = ("static_obstacle", "stop_sign", "intersection")
BASELINES = ("full-brake", "hold-speed", "ttc-aeb", "idm")
STAGES = ("train", "ship", "evaluate", "report")
#: The Figure-4 episode: arrival times matched, so the ego must yield and then go.
VALLEY_CASE = {"case": "valley", "ego_speed": 15.0, "foe_speed": 15.0, "ego_distance": 45.0, "foe_distance": 45.0}


def get_options(args=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--stage", choices=(*STAGES, "all"), default="all")
    p.add_argument("--scenarios", nargs="+", choices=SCENARIOS, default=list(SCENARIOS))
    p.add_argument("--presets", nargs="+", default=["paper", "tuned", "td3"],
                   help="presets to train (default: paper tuned td3)")
    p.add_argument("--ship-preset", default=None,
                   help="ship only this preset's runs (default: any preset; the best on the validation cases wins)")
    p.add_argument("--seeds", nargs="+", type=int, default=[1, 2, 3])
    p.add_argument("--episodes", type=int, help="training episodes (default: the preset's, 2000)")
    p.add_argument("--jobs", type=int, default=2, help="training runs at once (default 2: one per core here)")
    # 1000, not the trainer's 200: on 200 cases a run's collision rate is 0, 1 or 2 of them, too few to tell 0.5 %
    # from 2 % (two intersection runs that both scored 0.5 % there, td3 with --reward-progress 0.2, collided on
    # 0.8 % and 2.4 % of the 500 test cases).
    p.add_argument("--validation-episodes", type=int, default=1000,
                   help="cases on which the shipped run is chosen (default 1000; the first 200 are the trainer's"
                        " evaluation cases)")
    p.add_argument("--ship-candidates", type=int, default=1, metavar="K",
                   help="candidates per run for the ship stage: its K best training-time evaluations (1: best.pt"
                        " alone; more read the policies abts-train keeps in the run's evals/)")
    p.add_argument("--validation-seed", type=int, default=12_345,
                   help="their seed: the trainer's evaluation seed, never the test cases' (default 12345)")
    p.add_argument("--eval-episodes", type=int, default=500)
    p.add_argument("--eval-seed", type=int, default=2026, help="seed of the held-out test cases (no training run uses it)")
    p.add_argument("--work-dir", type=Path, default=ROOT / "results", help="runs and evaluations (default: results/)")
    p.add_argument("--policies-dir", type=Path, default=ROOT / "policies")
    p.add_argument("--docs", type=Path, default=ROOT / "docs")
    options = p.parse_args(args)
    if options.ship_candidates < 1:
        p.error(f"--ship-candidates must be at least 1, got {options.ship_candidates}")
    if options.ship_preset is not None and options.ship_preset not in options.presets:
        p.error(f"--ship-preset {options.ship_preset} is not among --presets {options.presets}")
    return options


def net(scenario: str) -> Path:
    return ROOT / "sumo_nets" / f"{scenario}.net.xml"


def bin_path(name: str) -> str:
    return str(Path(sys.executable).with_name(name))


def run_dir(options, scenario: str, preset: str, seed: int) -> Path:
    return options.work_dir / "runs" / f"{scenario}__{preset}__s{seed}"


def read_csv(path: Path) -> list[dict]:
    with path.open(newline="") as handle:
        return list(csv.DictReader(handle))


# -- 1. train ------------------------------------------------------------------------------------

def torch_load(path: Path) -> dict:
    import torch

    return torch.load(path, map_location="cpu", weights_only=False)


def run_state(path: Path) -> str:
    """'done', 'partial' (resume it) or 'new'.

    Done means the final checkpoint holds every episode: metrics rows are written before the
    final evaluation and checkpoints, so a kill in between must still resume.
    """
    if not (path / "last.pt").exists() or not (path / "config.json").exists():
        return "new"
    wanted = json.loads((path / "config.json").read_text())["episodes"]
    done = torch_load(path / "last.pt")["episodes_done"]
    return "done" if done >= wanted else "partial"


def train(options) -> None:
    pending = []
    for scenario in options.scenarios:
        for preset in options.presets:
            for seed in options.seeds:
                out = run_dir(options, scenario, preset, seed)
                state = run_state(out)
                if state == "done":
                    continue
                if state == "partial":
                    cmd = [bin_path("abts-train"), "--resume", str(out)]
                else:
                    cmd = [bin_path("abts-train"), "--net", str(net(scenario)), "--preset", preset, "--seed", str(seed),
                           "--out", str(out)]
                    if options.episodes:
                        cmd += ["--episodes", str(options.episodes)]
                pending.append((out, cmd))
    running: list[tuple[Path, subprocess.Popen, float]] = []
    (options.work_dir / "runs").mkdir(parents=True, exist_ok=True)
    # A plain SIGTERM would end this process without the clean-up below and leave the runs training.
    signal.signal(signal.SIGTERM, lambda signum, frame: sys.exit(128 + signum))
    try:
        while pending or running:
            while pending and len(running) < options.jobs:
                out, cmd = pending.pop(0)
                with out.with_suffix(".log").open("a") as log:  # the child keeps its own copy of the handle
                    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, cwd=ROOT)
                print(f"train: {' '.join(cmd[1:])}", flush=True)
                running.append((out, proc, time.time()))
            time.sleep(2)
            for item in list(running):
                out, proc, start = item
                if proc.poll() is None:
                    continue
                running.remove(item)
                if proc.returncode != 0:
                    raise SystemExit(f"Error: training {out.name} failed (exit {proc.returncode}); see {out.with_suffix('.log')}")
                print(f"train: {out.name} done in {time.time() - start:.0f} s", flush=True)
    finally:  # on failure or Ctrl-C the other runs stop too (they resume from their checkpoints)
        for _, proc, _ in running:
            proc.terminate()


# -- 2. ship -------------------------------------------------------------------------------------

def best_eval(path: Path) -> tuple[float, float]:
    """(success rate, mean return) of a run's best training-time evaluation."""
    rows = read_csv(path / "eval.csv")
    return max(((float(r["success_rate"]), float(r["mean_return"])) for r in rows), default=(-1.0, -float("inf")))


def run_candidates(run: Path, count: int) -> list[tuple[int, Path]]:
    """A finished run's ``count`` best training-time evaluations, best first: (episode, policy file).

    Ranked by the run's own rule for best.pt (TrainConfig.best_by; ties go to the earlier
    evaluation, as for best.pt), so the first is best.pt's.  Only evaluations whose policy
    the run kept count; a run that kept none (trained before abts-train kept ``evals/``,
    or with ``--eval-every 0``) offers best.pt alone.
    """
    from abts.train import best_key, eval_policy_path

    best = [(torch_load(run / "best.pt")["best"]["episode"], run / "best.pt")]
    if count == 1:
        return best
    best_by = json.loads((run / "config.json").read_text()).get("best_by", "success")  # runs before --best-by: success
    rows = [{k: float(v) for k, v in r.items()} for r in read_csv(run / "eval.csv")]
    kept = [r for r in rows if eval_policy_path(run, int(r["episode"])).exists()]
    ranked = sorted(kept, key=lambda r: best_key(r, best_by), reverse=True)  # stable: earlier first among ties
    return [(int(r["episode"]), eval_policy_path(run, int(r["episode"]))) for r in ranked[:count]] or best


def ship_policies(options, scenario: str, presets=None, count: int | None = None) -> dict[tuple[Path, int], Path]:
    """Each finished run's ``count`` (default ``--ship-candidates``) candidates under distinct names, as abts-eval
    labels policies by file name: {(run folder, episode): policy file}.

    With one candidate per run it is the run's best.pt, ``<preset>-s<seed>.<scenario>.pt``;
    more are named ``<preset>-s<seed>-ep<episode>.<scenario>.pt``.
    """
    from abts import policy

    count = options.ship_candidates if count is None else count
    files = {}
    for preset, seed, run in finished_runs(options, scenario, presets):
        for episode, source in run_candidates(run, count):
            tag = "" if count == 1 else f"-ep{episode}"
            files[run, episode] = policy_folder(options) / f"{preset}-s{seed}{tag}.{scenario}.pt"
            policy.save(policy.load(source), files[run, episode])
    return files


def validation(options, scenario: str, files: dict) -> dict:
    """abts-eval of every candidate's policy file on the validation cases: {candidate: its summary}."""
    out = options.work_dir / "eval" / scenario / "validation"
    abts_eval(scenario, [str(p) for p in files.values()], out,
              ["--episodes", str(options.validation_episodes), "--seed", str(options.validation_seed), "--plots", "0"])
    summary = json.loads((out / "summary.json").read_text())["policies"]
    return {run: summary[path.stem] for run, path in files.items()}


SELECTION = "fewest collisions on avoidable cases, then success rate, then RMS jerk"


def selection_key(stats: dict) -> tuple[float, float, float]:
    """The fewest avoidable collisions first (the quality bar's first point, and the worst outcome), then the
    safest (success rate: no collision, early stop or high speed), then the smoothest (RMS jerk).

    The return is no tie-break: presets with comfort terms are paid on another scale.
    """
    # None: no case was avoidable, so none of the collisions counts against the run
    return -(stats["avoidable_collision_rate"] or 0.0), stats["success_rate"], -stats["jerk_rms"]


def ship(options) -> None:
    from abts import policy

    options.policies_dir.mkdir(parents=True, exist_ok=True)
    for scenario in options.scenarios:
        presets = [options.ship_preset] if options.ship_preset else options.presets
        files = ship_policies(options, scenario, presets)
        if not files:
            raise FileNotFoundError(f"no finished {'/'.join(presets)} run of {scenario} in {options.work_dir / 'runs'}")
        scores = validation(options, scenario, files)
        chosen = max(files, key=lambda candidate: selection_key(scores[candidate]))
        (run, episode) = chosen
        shipped = policy.load(files[chosen])
        shipped.config = {**shipped.config, "shipped_from": run.name, "shipped_episode": episode,
                          "shipped_label": files[chosen].stem, "shipped_candidates": options.ship_candidates,
                          "selection": f"validation: {options.validation_episodes} cases, seed {options.validation_seed}; "
                                       + SELECTION}
        policy.save(shipped, options.policies_dir / f"{scenario}.pt")
        best = scores[chosen]
        print(f"ship: {options.policies_dir / (scenario + '.pt')} from {run.name}, episode {episode} (validation:"
              f" avoidable collisions {best['avoidable_collision_rate'] or 0.0:.1%}, safe {best['success_rate']:.1%},"
              f" RMS jerk {best['jerk_rms']:.2f})")


# -- 3. evaluate ---------------------------------------------------------------------------------

def grid_cases(scenario: str, path: Path) -> Path:
    """The paper's whole speed range, 8.33–27.77 m/s, on a regular grid (TTC window ignored)."""
    speeds = np.round(np.linspace(8.33, 27.77, 25 if scenario != "intersection" else 12), 3)
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        if scenario == "intersection":
            writer.writerow(["case", "ego_speed", "foe_speed", "ego_distance", "foe_distance"])
            for i, ego in enumerate(speeds):
                for j, foe in enumerate(speeds):
                    writer.writerow([f"g{i:02d}_{j:02d}", ego, foe, 45.0, 45.0])
        else:
            writer.writerow(["case", "ego_speed", "obstacle_distance"])
            for i, ego in enumerate(speeds):
                writer.writerow([f"g{i:02d}", ego, 60.0])
    return path


def finished_runs(options, scenario: str, presets=None):
    """(preset, seed, run folder) of every finished run; the others are named and left out."""
    for preset in presets or options.presets:
        for seed in options.seeds:
            run = run_dir(options, scenario, preset, seed)
            if run_state(run) != "done":
                print(f"{run.name} is not a finished run; left out")
                continue
            yield preset, seed, run


def policy_folder(options) -> Path:
    folder = options.work_dir / "policies"
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def seed_policies(options, scenario: str, presets=None) -> dict[Path, Path]:
    """Every finished run's best.pt, ``<preset>-s<seed>.<scenario>.pt``: {run folder: policy file}."""
    return {run: path for (run, _), path in ship_policies(options, scenario, presets, count=1).items()}


def abts_eval(scenario: str, policies: list[str], out: Path, extra: list[str]) -> None:
    cmd = [bin_path("abts-eval"), "--net", str(net(scenario)), "--out", str(out)]
    for p in policies:
        cmd += ["--policy", p]
    print(f"evaluate: {scenario} → {out}", flush=True)
    subprocess.run(cmd + extra, check=True, cwd=ROOT, stdout=subprocess.DEVNULL)


def evaluate(options) -> None:
    for scenario in options.scenarios:
        shipped = str(options.policies_dir / f"{scenario}.pt")
        policies = [shipped, *map(str, seed_policies(options, scenario).values()), *BASELINES]
        base = options.work_dir / "eval" / scenario
        abts_eval(scenario, policies, base / "test", ["--episodes", str(options.eval_episodes), "--seed", str(options.eval_seed)])
        grid = grid_cases(scenario, options.work_dir / f"grid_{scenario}.csv")
        abts_eval(scenario, policies, base / "grid", ["--cases", str(grid), "--plots", "0"])
        if scenario == "intersection":
            feasibility(options, base / "feasibility.json")
            valley = options.work_dir / "valley.csv"
            valley.write_text(",".join(VALLEY_CASE) + "\n" + ",".join(str(v) for v in VALLEY_CASE.values()) + "\n")
            abts_eval(scenario, [shipped, "ttc-aeb"], base / "valley", ["--cases", str(valley), "--plots", "1", "--fcd"])


def feasibility(options, path: Path) -> None:
    """tools/feasibility.py on the held-out test cases: which of them any plan drives safely."""
    cmd = [sys.executable, str(ROOT / "tools" / "feasibility.py"), "--net", str(net("intersection")),
           "--episodes", str(options.eval_episodes), "--seed", str(options.eval_seed), "--json", str(path)]
    print(f"evaluate: feasibility → {path}", flush=True)
    subprocess.run(cmd, check=True, cwd=ROOT, stdout=subprocess.DEVNULL)


# -- 4. report -----------------------------------------------------------------------------------

def plot_learning(options, scenario: str, path: Path) -> dict:
    """The paper's Figure 3: accumulated reward per episode, each seed's moving average."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from abts.atomic import save_figure
    from abts.train import moving_average

    presets = [p for p in options.presets
               if any(run_state(run_dir(options, scenario, p, seed)) == "done" for seed in options.seeds)]
    fig, axes = plt.subplots(1, len(presets), figsize=(6 * len(presets), 3.6), sharey=True, squeeze=False)
    finals = {}
    for ax, preset in zip(axes[0], presets):
        finals[preset] = []
        for seed in options.seeds:
            metrics = run_dir(options, scenario, preset, seed) / "metrics.csv"
            if run_state(metrics.parent) != "done":
                continue
            rows = read_csv(metrics)
            returns = np.array([float(r["return"]) for r in rows])
            smooth = moving_average(returns)
            ax.plot(np.arange(len(smooth)) + len(returns) - len(smooth) + 1, smooth, label=f"seed {seed}")
            finals[preset].append((seed, len(returns), float(returns[-100:].mean()),
                                   float(rows[-1]["wall_clock_s"]), best_eval(metrics.parent)))
        ax.set_title(f"{scenario}, preset {preset}")
        ax.set_xlabel("episode")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    axes[0][0].set_ylabel("accumulated reward (50-episode mean)")
    fig.tight_layout()
    save_figure(fig, path)
    return finals


def plot_valley(options, path: Path) -> bool:
    """The paper's Figure 4: speed and throttle/brake of one intersection episode."""
    source = options.work_dir / "eval" / "intersection" / "valley" / "trajectories.csv"
    if not source.exists():
        return False
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from abts.atomic import save_figure

    rows = [r for r in read_csv(source) if r["policy"] == "intersection"]
    t = np.array([float(r["time_s"]) for r in rows])
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    top.plot(t, [float(r["ego_speed"]) for r in rows], color="tab:blue")
    top.set_ylabel("ego speed (m/s)")
    bottom.plot(t, [float(r["throttle"]) for r in rows], label="throttle", color="tab:green")
    bottom.plot(t, [float(r["brake"]) for r in rows], label="brake", color="tab:red")
    bottom.set_ylabel("pedal [0, 1]")
    bottom.set_xlabel("time (s)")
    bottom.legend()
    for ax in (top, bottom):
        ax.grid(alpha=0.3)
    top.set_title("shipped intersection policy, ego and crossing car both 15 m/s, 45 m out")
    fig.tight_layout()
    save_figure(fig, path)
    return True


METRICS = (("avoidable_collision_rate", "coll. (avoidable)", "{:.1%}"), ("collision_rate", "coll. (all)", "{:.1%}"),
           ("early_stop_rate", "early stop", "{:.1%}"), ("high_speed_rate", "high speed", "{:.1%}"),
           ("success_rate", "safe", "{:.1%}"), ("jerk_rms", "RMS jerk (m/s³)", "{:.2f}"),
           ("max_decel_p95", "p95 peak decel (m/s²)", "{:.2f}"),
           ("max_decel_median", "median peak decel (m/s²)", "{:.2f}"), ("final_gap_median", "median final gap (m)", "{:.1f}"),
           ("cleared_rate", "cleared the intersection", "{:.1%}"),
           ("time_to_clear_median", "median time to clear, over cleared (s)", "{:.2f}"), ("mean_return", "mean return", "{:.1f}"))


def scenario_metrics(summary: dict) -> tuple:
    """The rows of :data:`METRICS` that some policy has (final gap in scenario 1, clearing in scenario 2)."""
    return tuple(m for m in METRICS if any(stats.get(m[0]) is not None for stats in summary["policies"].values()))


def header(first: str, columns: tuple) -> list[str]:
    return [f"| {first} | " + " | ".join(label for _, label, _ in columns) + " |", "|---" * (len(columns) + 1) + "|"]


def table(summary: dict) -> list[str]:
    columns = scenario_metrics(summary)
    lines = header("policy", columns)
    for name, stats in summary["policies"].items():
        cells = ["–" if stats.get(key) is None else fmt.format(stats[key]) for key, _, fmt in columns]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return lines


def spread(options, scenario: str, summary: dict) -> list[str]:
    """Per preset, the range over its seeds of each metric (the seeds' policies are labelled ``<preset>-s<seed>``)."""
    columns = scenario_metrics(summary)
    lines = header("preset (seeds)", columns)
    for preset in options.presets:
        runs = [summary["policies"][f"{preset}-s{seed}.{scenario}"] for seed in options.seeds
                if f"{preset}-s{seed}.{scenario}" in summary["policies"]]
        if not runs:
            continue
        cells = []
        for key, _, fmt in columns:
            values = [r[key] for r in runs if r.get(key) is not None]
            cells.append("–" if not values else fmt.format(min(values)) + (" – " + fmt.format(max(values))
                                                                           if max(values) != min(values) else ""))
        lines.append(f"| {preset} ({len(runs)}) | " + " | ".join(cells) + " |")
    return lines if len(lines) > 2 else []


def quality_bar(scenario: str, summary: dict, rows: list[dict]) -> list[tuple[str, bool, str]]:
    """Issue 6's bar for the shipped policy against ttc-aeb on the same cases (``rows``: their episodes.csv)."""
    me, aeb = summary["policies"][scenario], summary["policies"]["ttc-aeb"]
    num = lambda value: "–" if value is None else f"{value:.2f}"  # noqa: E731
    checks = [
        ("no collision on an avoidable case", me["avoidable_collision_rate"] == 0, f"{me['avoidable_collision_rate']:.1%}"),
        ("early stops ≤ 1 %", me["early_stop_rate"] <= 0.01, f"{me['early_stop_rate']:.1%}"),
        ("RMS jerk below ttc-aeb's", me["jerk_rms"] < aeb["jerk_rms"], f"{me['jerk_rms']:.2f} vs {aeb['jerk_rms']:.2f}"),
        ("p95 peak deceleration no harsher than ttc-aeb's", me["max_decel_p95"] <= aeb["max_decel_p95"] + 1e-9,
         f"{me['max_decel_p95']:.2f} vs {aeb['max_decel_p95']:.2f}"),
    ]
    if scenario == "intersection":
        from abts.evaluate.metrics import paired_time_to_clear

        paired = paired_time_to_clear(rows, scenario, "ttc-aeb")
        checks += [
            ("high speed ≤ 1 %", me["high_speed_rate"] <= 0.01, f"{me['high_speed_rate']:.1%}"),
            ("median time to clear no worse than ttc-aeb's, on the cases both cleared",
             paired[scenario] is not None and paired["ttc-aeb"] is not None and paired[scenario] <= paired["ttc-aeb"],
             f"{num(paired[scenario])} vs {num(paired['ttc-aeb'])} s on {paired['cases']} cases"),
        ]
    else:
        gap = me["final_gap_median"]
        checks.append(("median final gap in [5, 15] m", gap is not None and 5.0 <= gap <= 15.0, f"{num(gap)} m"))
    return checks


def validation_lines(options, scenario: str) -> list[str]:
    """Which run was shipped, and the validation figures it was chosen on."""
    path = options.work_dir / "eval" / scenario / "validation" / "summary.json"
    shipped = options.policies_dir / f"{scenario}.pt"
    if not path.exists() or not shipped.exists():
        return []
    from abts import policy

    chosen = policy.load(shipped).config.get("shipped_label")
    scores = json.loads(path.read_text())["policies"]
    lines = [f"Validation ({options.validation_episodes} cases, seed {options.validation_seed}; the shipped run is"
             " in bold):", "", "| run | collisions on avoidable cases | safe | RMS jerk (m/s³) |", "|---|---:|---:|---:|"]
    for name, s in scores.items():
        label = f"**{name}**" if name == chosen else name
        lines.append(f"| {label} | {s['avoidable_collision_rate'] or 0.0:.1%} | {s['success_rate']:.1%} | {s['jerk_rms']:.2f} |")
    return [*lines, ""]


def share(rows: list[dict], classes: dict, outcome: str, kind: str) -> float:
    """Share of ``outcome`` among the rows whose case is of feasibility class ``kind`` (NaN if none is)."""
    group = [r for r in rows if classes[r["case"]] == kind]
    return sum(r["outcome"] == outcome for r in group) / len(group) if group else float("nan")


def feasibility_table(options, scenario: str) -> list[str]:
    """Scenario 2: the test outcomes split by tools/feasibility.py's classes of case."""
    path = options.work_dir / "eval" / scenario / "feasibility.json"
    episodes = options.work_dir / "eval" / scenario / "test" / "episodes.csv"
    if scenario != "intersection" or not path.exists() or not episodes.exists():
        return []
    survey = json.loads(path.read_text())
    classes, counts = survey["classes"], survey["counts"]
    rows = [r for r in read_csv(episodes) if r["case"] in classes]
    lines = ["Which test cases can be driven safely at all (`tools/feasibility.py` tries, in the simulation, the plans"
             " \"hold a target speed until the crossing car has left the box, then go on\" for every target speed up to"
             f" the junction's limit, and the rule-based ttc-aeb and idm): {counts['safe']} can be;"
             f" {counts['only unsafely']} cannot by any such plan, but a constant policy avoids the collision there,"
             " by crossing above the junction's speed limit or by stopping"
             f" far too early; {counts['unavoidable']} cannot at all. On the second kind the bar's conditions (no"
             " collision, ≤ 1 % high speed, ≤ 1 % early stops) pull apart, unless a plan outside the family (the learned"
             " policies find a few) gets through.", "",
             "| policy | collisions on safely drivable cases | high speed on safely drivable cases |"
             " collisions on the others | high speed on the others |", "|---|---:|---:|---:|---:|"]
    for policy in dict.fromkeys(r["policy"] for r in rows):
        mine = [r for r in rows if r["policy"] == policy]
        lines.append(f"| {policy} | {share(mine, classes, 'collision', 'safe'):.1%} | "
                     f"{share(mine, classes, 'high_speed', 'safe'):.1%} | {share(mine, classes, 'collision', 'only unsafely'):.1%}"
                     f" | {share(mine, classes, 'high_speed', 'only unsafely'):.1%} |")
    shipped = [r for r in rows if r["policy"] == scenario]
    if shipped:
        rate = share(shipped, classes, "collision", "safe")
        lines += ["", f"- {'PASS' if rate == 0 else 'FAIL'} — (ours, beside the bar) no collision on a case a plan drives"
                      f" safely: {rate:.1%}"]
    return [*lines, ""]


def candidates_text(options) -> str:
    """Which of each run's policies the ship stage chose among, as recorded in the shipped files."""
    from abts import policy

    counts = {policy.load(path).config.get("shipped_candidates", 1)
              for path in (options.policies_dir / f"{scenario}.pt" for scenario in options.scenarios) if path.exists()}
    if len(counts) > 1:
        return "the candidates in each scenario's validation table"
    count = counts.pop() if counts else options.ship_candidates
    if count == 1:
        return "the `best.pt`"
    return f"the {count} best training-time evaluations (policies in `evals/`; `best.pt` is the first)"


def report(options) -> None:
    docs = options.docs
    docs.mkdir(parents=True, exist_ok=True)
    lines = ["# Results", "",
             "Generated by `python tools/results.py` (`make results`) from the training runs and evaluation folders",
             f"in `{options.work_dir.relative_to(ROOT) if options.work_dir.is_relative_to(ROOT) else options.work_dir}`;"
             " do not edit by hand.", "",
             f"Presets {', '.join(options.presets)}; seeds {', '.join(map(str, options.seeds))} (the runs found are listed"
             " per scenario). The shipped policy is, "
             f"among {candidates_text(options)} of every finished run"
             f"{' of preset ' + options.ship_preset if options.ship_preset else ''}, the one that is best on"
             f" {options.validation_episodes} validation cases ({SELECTION}; seed"
             f" {options.validation_seed}, the trainer's evaluation seed; never the test cases).",
             f"Test cases: {options.eval_episodes} sampled from the paper's distribution with seed {options.eval_seed}"
             " (no training run uses it), and a grid over the paper's whole speed range 8.33–27.77 m/s.", ""]
    for scenario in options.scenarios:
        lines += [f"## {scenario}", ""]
        figure = docs / f"learning_{scenario}.png"
        finals = plot_learning(options, scenario, figure)
        lines += [f"![learning curves]({figure.name})", "", "| run | episodes | mean return, last 100 | training time (s) |"
                  " best training-time evaluation: safe, mean return |", "|---|---:|---:|---:|---:|"]
        lines += [f"| {preset} seed {seed} | {n} | {last:.1f} | {wall:.0f} | {best[0]:.0%}, {best[1]:.1f} |"
                  for preset, values in finals.items() for seed, n, last, wall, best in values]
        missing = [f"{preset} seed {seed}" for preset in options.presets for seed in options.seeds
                   if run_state(run_dir(options, scenario, preset, seed)) != "done"]
        lines += ["", f"Not trained (no finished run in the work folder): {', '.join(missing)}." if missing else "", ""]
        lines += validation_lines(options, scenario)
        for kind in ("test", "grid"):
            summary_path = options.work_dir / "eval" / scenario / kind / "summary.json"
            if not summary_path.exists():
                continue
            summary = json.loads(summary_path.read_text())
            lines += [f"### {'Held-out sampled cases' if kind == 'test' else 'Speed grid'} ({summary['cases']} cases, "
                      f"{summary['avoidable_cases']} avoidable)", "", *table(summary), ""]
            if kind == "test":
                lines += ["Spread over the seeds (lowest – highest):", "", *spread(options, scenario, summary), ""]
            lines += ["Quality bar for the shipped policy (`" + scenario + "`):", ""]
            rows = read_csv(summary_path.with_name("episodes.csv"))
            lines += [f"- {'PASS' if ok else 'FAIL'} — {name}: {value}" for name, ok, value in quality_bar(scenario, summary, rows)]
            lines.append("")
            if kind == "test":
                lines += feasibility_table(options, scenario)
    if plot_valley(options, docs / "valley_intersection.png"):
        lines += ["## One intersection episode (the paper's Figure 4)", "", "![valley](valley_intersection.png)", ""]
    lines += ["## What the paper reports", "",
              "The paper gives no outcome rates: it reports that the accumulated reward rises after about 200 episodes",
              "and levels off after 700–750 (scenario 1), with more spikes in scenario 2, and shows one intersection",
              "episode whose speed falls to zero while the crossing car passes and then rises again (its Figure 4).", ""]
    from abts.atomic import write_text

    write_text(docs / "results.md", "\n".join(lines) + "\n")
    print(f"report: {docs / 'results.md'}")


def main(options) -> int:
    stages = STAGES if options.stage == "all" else (options.stage,)
    start = time.time()
    try:
        for stage in stages:
            {"train": train, "ship": ship, "evaluate": evaluate, "report": report}[stage](options)
    except subprocess.CalledProcessError as err:
        print(f"Error: {' '.join(map(str, err.cmd[:4]))} … failed with exit {err.returncode}", file=sys.stderr)
        return 1
    except (FileNotFoundError, ValueError) as err:
        print(f"Error: {err}", file=sys.stderr)
        return 1
    print(f"results: {', '.join(stages)} in {time.time() - start:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main(get_options()))
