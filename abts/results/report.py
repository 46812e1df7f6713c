"""Stage 6, report: ``results.md`` and its figures, from the run and evaluation folders.

The prose lives in ``templates/*.md`` (``$placeholders``, filled with
:class:`string.Template`), the one-line captions below; this module assembles them
with the tables.  Everything is written to ``<work>/report/``, and with ``--publish``
copied into ``docs/``.
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path
from string import Template

from abts.results.bar import SELECTION, SHIELDED, Check, quality_bar
from abts.results.beyond import sections as beyond_sections
from abts.results.evaluation import SPEED_RANGE_MPS
from abts.results.figures import plot_learning, plot_valley
from abts.results.folders import ROOT
from abts.results.runs import Learning, finished_runs, learning, read_csv
from abts.world.scenario import KINDS as SCENARIOS

#: The valley episode's heading in the published report (templates/valley.md).
VALLEY_HEADING = "One intersection episode (the paper's Figure 4)"

REPORT = "results.md"
FRICTION_HEADING = "Road friction"

NOT_TRAINED = Template("Not trained (no finished run in the work folder): $runs.")
VALIDATION_TITLE = Template(
    "Validation ($episodes cases, seed $seed; each run alone and behind the filter, `+shield`; the shipped run is in bold):"
)
EVALUATION_TITLE = Template("### $title ($cases cases, $avoidable avoidable, $drivable safely drivable)")
EVALUATION_KINDS = {"test": "Held-out sampled cases", "grid": "Speed × distance grid"}
#: The pedestrian's grid evaluation is Euro NCAP's crossing tests.
PEDESTRIAN_GRID = "Euro NCAP crossing tests (CPNA-25, CPNA-75, CPFA-50, CPNC-50 at 10–60 km/h)"
PROTOCOL_GRID_TITLES = {
    "pedestrian": PEDESTRIAN_GRID,
    "lead_vehicle": "Euro NCAP car-to-car rear tests (CCRm at 30–80 km/h, CCRb at 50 km/h, 12 and 40 m)",
}
CARRIED = Template(
    "Sections carried over as they were from the published report, with the presets, seeds and shipping they state "
    "(no run of theirs in this work folder): $scenarios."
)
CARRIED_LEARNING = Template(
    "Training and shipping carried over from the published report (no run of $scenarios in this work folder); the "
    "evaluations below are this work folder's, of the shipped policies."
)
FRICTION_HEAD = (
    "| scenario | μ | policy | avoidable cases | coll. (avoidable) | coll. (all) |"
    " impact speed, mean (m/s) | early stop | median peak decel (m/s²) |",
    "|---|---:|---|---:|---:|---:|---:|---:|---:|",
)
SPREAD_TITLE = "Spread over the seeds (lowest – highest):"
BAR_TITLE = Template("Quality bar for the shipped policy (`$policy`):")
CHECK = Template("- $verdict — $name: $value")

#: What the shipped policy was chosen among, by the number of candidates per run.
ONE_CANDIDATE = "the `best.pt`"
SEVERAL_CANDIDATES = Template("the $count best training-time evaluations (policies in `evals/`; `best.pt` is the first)")
MIXED_CANDIDATES = "the candidates in each scenario's validation table"

LEARNING_HEAD = (
    "| run | episodes | mean return, last 100 | training time (s) | best training-time evaluation: safe, mean return |",
    "|---|---:|---:|---:|---:|",
)
VALIDATION_HEAD = (
    "| run | collisions on avoidable cases | early stop | safe | RMS jerk (m/s³) |",
    "|---|---:|---:|---:|---:|",
)

#: The evaluation tables' columns: (summary key, header, format).
METRICS = (
    ("avoidable_collision_rate", "coll. (avoidable)", "{:.1%}"),
    ("collision_rate", "coll. (all)", "{:.1%}"),
    ("early_stop_rate", "early stop", "{:.1%}"),
    ("high_speed_rate", "high speed", "{:.1%}"),
    ("high_speed_rate_drivable", "high speed (drivable)", "{:.1%}"),
    ("success_rate", "safe", "{:.1%}"),
    ("jerk_rms", "RMS jerk (m/s³)", "{:.2f}"),
    ("max_decel_p95", "p95 peak decel (m/s²)", "{:.2f}"),
    ("max_decel_median", "median peak decel (m/s²)", "{:.2f}"),
    ("final_gap_median", "median final gap (m)", "{:.1f}"),
    ("cleared_rate", "cleared the intersection", "{:.1%}"),
    ("impact_speed_mean_mps", "impact speed, mean over collisions (m/s)", "{:.1f}"),
    ("time_to_clear_median", "median time to clear, over cleared (s)", "{:.2f}"),
    ("shield_rate", "steps overridden", "{:.2%}"),
    ("mean_return", "mean return", "{:.1f}"),
)


def fragment(name: str, **values) -> list[str]:
    """The lines of ``templates/<name>.md`` with its ``$placeholders`` filled (a missing value is an error)."""
    text = (resources.files("abts.results") / "templates" / f"{name}.md").read_text(encoding="utf-8")
    return Template(text).substitute(values).rstrip("\n").split("\n")


def check_line(check: Check) -> str:
    return CHECK.substitute(verdict="PASS" if check.passed else "FAIL", name=check.name, value=check.value)


# -- tables --------------------------------------------------------------------------------------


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


def value_range(values: list, fmt: str) -> str:
    """``low – high``, or the one value if they are equal, or ``–`` if there is none."""
    if not values:
        return "–"
    low, high = min(values), max(values)
    return fmt.format(low) + (" – " + fmt.format(high) if high != low else "")


def spread(options, scenario: str, summary: dict) -> list[str]:
    """Per preset, the range over its seeds of each metric (the seeds' policies are labelled ``<preset>-s<seed>``)."""
    columns = scenario_metrics(summary)
    lines = header("preset (seeds)", columns)
    for preset in options.presets:
        labels = [f"{preset}-s{seed}.{scenario}" for seed in options.seeds]
        runs = [summary["policies"][label] for label in labels if label in summary["policies"]]
        if not runs:
            continue
        cells = [value_range([r[key] for r in runs if r.get(key) is not None], fmt) for key, _, fmt in columns]
        lines.append(f"| {preset} ({len(runs)}) | " + " | ".join(cells) + " |")
    return lines if len(lines) > 2 else []


# -- sections ------------------------------------------------------------------------------------


def learning_runs(options, scenario: str) -> dict[str, list[Learning]]:
    """Per preset with a finished run, its finished runs' training logs, in the grid's order."""
    runs: dict[str, list[Learning]] = {}
    for preset, seed, run in finished_runs(options, scenario, quiet=True):
        runs.setdefault(preset, []).append(learning(preset, seed, run))
    return runs


def learning_section(options, scenario: str, runs: dict[str, list[Learning]], figures: list[Path]) -> list[str]:
    """The learning curves and table, and the runs of the grid that are missing."""
    lines = []
    if runs:  # no panel to draw without a finished run
        figure = options.folders.report / f"learning_{scenario}.png"
        plot_learning(scenario, runs, figure)
        figures.append(figure)
        lines += [f"![learning curves]({figure.name})", ""]
    lines += LEARNING_HEAD
    lines += [
        f"| {r.preset} seed {r.seed} | {len(r.returns)} | {r.last_100_mean:.1f} | {r.wall_clock_s:.0f} |"
        f" {r.best_eval[0]:.0%}, {r.best_eval[1]:.1f} |"
        for learned in runs.values()
        for r in learned
    ]
    found = {(r.preset, r.seed) for learned in runs.values() for r in learned}
    missing = [f"{preset} seed {seed}" for preset in options.presets for seed in options.seeds if (preset, seed) not in found]
    return [*lines, "", NOT_TRAINED.substitute(runs=", ".join(missing)) if missing else "", ""]


def shipped_config(options, scenario: str) -> dict | None:
    """What the shipped policy file records about its choice, or None if there is no shipped policy."""
    from abts.control import policy

    path = options.folders.shipped_policy(scenario)
    return policy.load(path).config if path.exists() else None


def validation_lines(options, scenario: str) -> list[str]:
    """Which run was shipped, and the validation figures it was chosen on."""
    path = options.folders.evaluation(scenario, "validation") / "summary.json"
    config = shipped_config(options, scenario)
    if not path.exists() or config is None:
        return []
    chosen = config.get("shipped_label")
    lines = [
        VALIDATION_TITLE.substitute(episodes=options.validation_episodes, seed=options.validation_seed),
        "",
        *VALIDATION_HEAD,
    ]
    for name, s in json.loads(path.read_text())["policies"].items():
        label = f"**{name}**" if name in (chosen, f"{chosen}{SHIELDED}") else name
        lines.append(
            f"| {label} | {s['avoidable_collision_rate'] or 0.0:.1%} | {s['early_stop_rate']:.1%} | {s['success_rate']:.1%} |"
            f" {s['jerk_rms']:.2f} |"
        )
    return [*lines, ""]


def shipped_seeds(options, scenario: str) -> list[str]:
    """The labels of every seed's policy of the shipped preset (``<preset>-s<seed>.<scenario>``) the grid asks for."""
    config = shipped_config(options, scenario) or {}
    label = config.get("shipped_label", "")
    preset = label.split("-s")[0] if "-s" in label else None
    if preset is None:
        return []
    return [f"{preset}-s{seed}.{scenario}" for seed in options.seeds]


def safety_distance_m(scenario: str) -> float:
    from abts.world.scenario import load_scenario

    return load_scenario(ROOT / "scenarios" / f"{scenario}.toml").episode.safety_distance_m


def evaluation_section(options, scenario: str, kind: str) -> list[str]:
    """One evaluation (``test`` or ``grid``): its table, the spread over seeds, the quality bar."""
    path = options.folders.evaluation(scenario, kind) / "summary.json"
    if not path.exists():
        return []
    summary = json.loads(path.read_text())
    name = PROTOCOL_GRID_TITLES.get(scenario, EVALUATION_KINDS[kind]) if kind == "grid" else EVALUATION_KINDS[kind]
    title = EVALUATION_TITLE.substitute(
        title=name, cases=summary["cases"], avoidable=summary["avoidable_cases"], drivable=summary.get("drivable_cases", "–")
    )
    lines = [title, "", *table(summary), ""]
    seeds = []
    if kind == "test":
        seed_rows = spread(options, scenario, summary)
        lines += [SPREAD_TITLE, "", *seed_rows, ""] if seed_rows else []
        seeds = shipped_seeds(options, scenario)
    if scenario + SHIELDED not in summary["policies"]:
        return lines  # an evaluation from before the safety filter: no bar to read from it
    checks = quality_bar(scenario, summary, read_csv(path.with_name("episodes.csv")), safety_distance_m(scenario), seeds)
    return lines + [BAR_TITLE.substitute(policy=scenario), "", *map(check_line, checks), ""]


def candidates_text(options) -> str:
    """Which of each run's policies the ship stage chose among, as recorded in the shipped files."""
    configs = [shipped_config(options, scenario) for scenario in options.scenarios]
    counts = {config.get("shipped_candidates", 1) for config in configs if config is not None}
    if len(counts) > 1:
        return MIXED_CANDIDATES
    count = counts.pop() if counts else options.ship_candidates
    return ONE_CANDIDATE if count == 1 else SEVERAL_CANDIDATES.substitute(count=count)


def intro(options) -> list[str]:
    work = options.folders.work
    return fragment(
        "intro",
        work=work.relative_to(ROOT) if work.is_relative_to(ROOT) else work,
        presets=", ".join(options.presets),
        seeds=", ".join(map(str, options.seeds)),
        candidates=candidates_text(options),
        of_preset=f" of preset {options.ship_preset}" if options.ship_preset else "",
        validation_episodes=options.validation_episodes,
        selection=SELECTION,
        validation_seed=options.validation_seed,
        eval_episodes=options.eval_episodes,
        eval_seed=options.eval_seed,
        speed_range="–".join(f"{v:g}" for v in SPEED_RANGE_MPS),
    )


def friction_section(options, scenarios) -> list[str]:
    """The friction stage's table: each scenario's shipped policy (trained on a dry road) and the baselines at each μ."""
    from abts.results.evaluation import FRICTIONS

    rows = []
    for scenario in scenarios:
        for mu in FRICTIONS:
            path = options.folders.evaluation(scenario, f"friction_{mu:g}") / "summary.json"
            if not path.exists():
                continue
            summary = json.loads(path.read_text())
            for name, s in summary["policies"].items():
                impact = "–" if s.get("impact_speed_mean_mps") is None else f"{s['impact_speed_mean_mps']:.1f}"
                rate = "–" if s["avoidable_collision_rate"] is None else f"{s['avoidable_collision_rate']:.1%}"
                rows.append(
                    f"| {scenario} | {mu:g} | {name} | {summary['avoidable_cases']} | {rate} |"
                    f" {s['collision_rate']:.1%} | {impact} | {s['early_stop_rate']:.1%} | {s['max_decel_median']:.2f} |"
                )
    if not rows:
        return []
    return [
        f"## {FRICTION_HEADING}",
        "",
        *fragment("friction", episodes=options.eval_episodes, seed=options.eval_seed),
        "",
        *FRICTION_HEAD,
        *rows,
        "",
    ]


def published_sections(path: Path) -> dict[str, list[str]]:
    """The ``## `` sections of a published report, by their heading's text (empty if there is none)."""
    if not path.exists():
        return {}
    sections, current = {}, None
    for line in path.read_text(encoding="utf-8").split("\n"):
        if line.startswith("## "):
            current = line[3:].strip()
            sections[current] = []
        if current is not None:
            sections[current].append(line)
    return sections


def evaluations_exist(options, scenario: str) -> bool:
    return all((options.folders.evaluation(scenario, kind) / "summary.json").exists() for kind in EVALUATION_KINDS)


def training_part(section: list[str]) -> list[str]:
    """A published scenario section up to its first evaluation (``### `` heading): its training and shipping."""
    for i, line in enumerate(section):
        if line.startswith("### "):
            return section[:i]
    return section


# -- the stage -----------------------------------------------------------------------------------


def report(options) -> Path:
    """Stage 6: write the report and its figures under ``<work>/report/`` (with --publish, copy them into docs/)."""
    folders = options.folders
    runs = {scenario: learning_runs(options, scenario) for scenario in options.scenarios}
    if not any(runs.values()):
        raise FileNotFoundError(f"nothing to report: no finished run of {', '.join(options.scenarios)} in {folders.runs}")
    folders.report.mkdir(parents=True, exist_ok=True)
    figures: list[Path] = []
    published = published_sections(folders.docs / REPORT)
    unrun = [s for s in SCENARIOS if not runs.get(s) and s in published]
    evaluated = [s for s in unrun if s in options.scenarios and evaluations_exist(options, s)]
    carried = [s for s in unrun if s not in evaluated]
    lines = [*intro(options), ""]
    if carried:
        lines += [CARRIED.substitute(scenarios=", ".join(carried)), ""]
    if evaluated:
        lines += [CARRIED_LEARNING.substitute(scenarios=", ".join(evaluated)), ""]
    for scenario in SCENARIOS:
        if scenario in carried:
            lines += published[scenario]
            continue
        if scenario not in options.scenarios:
            continue
        if scenario in evaluated:  # training and shipping as published, evaluations afresh
            lines += training_part(published[scenario])
        else:
            lines += [f"## {scenario}", "", *learning_section(options, scenario, runs.get(scenario, {}), figures)]
            lines += validation_lines(options, scenario)
        for kind in EVALUATION_KINDS:
            lines += evaluation_section(options, scenario, kind)
    valley = folders.report / "valley_intersection.png"
    if plot_valley(folders.evaluation("intersection", "valley") / "trajectories.csv", "intersection", valley):
        figures.append(valley)
        lines += [*fragment("valley", figure=valley.name), ""]
    elif "intersection" in carried and VALLEY_HEADING in published:
        lines += published[VALLEY_HEADING]
    friction = friction_section(options, SCENARIOS)
    lines += friction or published.get(FRICTION_HEADING, [])  # none in this work folder: as published
    lines += beyond_sections(options, published)
    lines += [*fragment("paper"), ""]
    from abts.atomic import write_text

    path = folders.report / REPORT
    write_text(path, "\n".join(lines) + "\n")
    print(f"report: {path}")
    for written in (path, *figures):
        folders.published(written, folders.docs)
    return path
