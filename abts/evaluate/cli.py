"""``abts-eval``: evaluate policies on the same cases, headless, and write tables, traces and plots.

    abts-eval --policy ttc-aeb --policy idm --policy runs/x/policy.pt \\
        --net sumo_nets/static_obstacle.net.xml --episodes 1000 --seed 7 --fcd --fcd-cases 5 --out eval/
    abts-eval --policy pretrained --net sumo_nets/intersection.net.xml --gui --episodes 3 --out watch/

Every input is checked before any simulation starts; a bad one is a single line
``abts-eval: error: ...`` on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import io
import itertools
import json
import os
import shutil
import sys
import tempfile
import time
from importlib import metadata
from pathlib import Path

from abts import atomic, data
from abts.control import baselines, wrappers
from abts.envs.protocols import (
    ALL_PROTOCOLS,
    EURO_NCAP_2026,
    PROTOCOLS_2026,
    expand_protocols,
    protocol_cases,
    protocol_of,
    protocol_problem,
)
from abts.envs.sumo_wheel import wheel_network
from abts.evaluate.protocol_runs import ncap2026_points, ncap_points, protocol_networks, run_networks
from abts.world.case import scene_keys_set
from abts.world.scenario import COLLISION_AT, MAX_FRICTION, ZONES
from abts.world.sensor import PRESETS as SENSORS

PRETRAINED = "pretrained"
UNIFIED = "unified"
"""``--policy unified``: the shipped ``policies/unified.pt``, one policy trained on every scenario."""
#: The sensor the Euro NCAP 2026 tests play with unless --sensor says otherwise.
NCAP_2026_SENSOR = "production"
#: Where the Euro NCAP 2026 tests judge a collision unless --collision-at says otherwise: where the bodies touch, as
#: Euro NCAP measures an impact speed.
NCAP_2026_COLLISION_AT = "contact"
GUI_MAX_CASES = 10
"""--gui plays every episode in real time: more cases than this is a batch job, not something to watch."""


class InputError(ValueError):
    """Bad command-line input; the message is the whole error line."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, not argparse's usage block
        raise InputError(message)


def get_options(argv=None) -> argparse.Namespace:
    p = _Parser(prog="abts-eval", description="Evaluate braking/throttle policies on SUMO scenarios.")
    p.add_argument(
        "--policy",
        action="append",
        metavar="P",
        help=f"a policy file (.pt), '{PRETRAINED}' (the scenario's shipped policy, the default), or a built-in: "
        f"{', '.join(baselines.BUILTINS)}; repeat to compare",
    )
    p.add_argument(
        "--net",
        help="a SUMO network (.net.xml or .net.xml.gz): abts's own, e.g. "
        "sumo_nets/intersection.net.xml, or any other (an OSM import, a city model; abts-sites lists its sites; "
        "cross, A10KW, DRT: the SUMO wheel's); "
        "required unless --protocol names the network (every protocol given plays on the same one)",
    )
    p.add_argument(
        "--scenario",
        help="scenario file (default: the one an abts network records; scenarios/intersection.toml on any other network)",
    )
    p.add_argument(
        "--junction",
        action="append",
        metavar="ID",
        help="on a network abts did not make: play only at this junction (repeatable)",
    )
    p.add_argument("--episodes", type=int, help="number of cases sampled from the scenario's ranges (default 100)")
    p.add_argument("--seed", type=int, help="seed of the sampled cases (default 0)")
    p.add_argument("--cases", help="CSV of explicit cases (columns: the case keys, SI units; optional 'case' name column)")
    p.add_argument(
        "--protocol",
        action="append",
        choices=sorted([*ALL_PROTOCOLS, EURO_NCAP_2026, *PROTOCOLS_2026]),
        metavar="NAME",
        help=f"a Euro NCAP AEB test's grid of cases, scored in Euro NCAP points ({', '.join(sorted(ALL_PROTOCOLS))}; "
        "repeatable; the pedestrian tests on sumo_nets/pedestrian.net.xml, CCRs on static_obstacle.net.xml, CCRm and "
        "CCRb on lead_vehicle.net.xml, CCCscp on intersection.net.xml, CCFtap on family/x090_l1_pri.net.xml; tests on "
        f"several networks without --net: one run per network in OUT/<network>/, the points together in OUT); "
        f"{EURO_NCAP_2026}: every 2026 Frontal Collisions test abts plays ({', '.join(sorted(PROTOCOLS_2026))}), "
        "scored by Euro NCAP's calculator into OUT/euro-ncap-2026/<policy>.xlsx (needs abts[ncap])",
    )
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="worker processes (default: CPU count)")
    p.add_argument("--fcd", action="store_true", help="write SUMO FCD output per episode to OUT/fcd/<case>__<policy>.fcd.xml")
    p.add_argument(
        "--fcd-cases", type=int, metavar="N", help="FCD for the first N cases only (implies --fcd; default: every case)"
    )
    p.add_argument(
        "--gui",
        action="store_true",
        help=f"play the policies' episodes live in sumo-gui: 1 case unless --episodes or --cases say "
        f"otherwise, at most {GUI_MAX_CASES}; the episodes that decide whether a case is avoidable or drivable "
        "play headless meanwhile (to replay an FCD file: abts-view)",
    )
    p.add_argument(
        "--gui-delay",
        type=float,
        metavar="MS",
        help="with --gui: sumo-gui's --delay, wall-clock ms per simulated second (default 1000: real time)",
    )
    p.add_argument(
        "--ray", action="store_true", help="run batches as Ray tasks (RAY_ADDRESS, else a local Ray); needs abts[ray]"
    )
    p.add_argument(
        "--friction",
        type=float,
        metavar="MU",
        help="road friction μ for every case, e.g. 0.3 (snow), instead of the scenario's or the cases' "
        "(dry asphalt about 0.9, wet 0.5–0.7, ice about 0.1)",
    )
    p.add_argument(
        "--zone",
        choices=ZONES,
        help="the intersection: judge 'both cars at once' on the paper's safety box or on the two paths' conflict "
        "zone (default: the scenario file's)",
    )
    p.add_argument(
        "--sensor",
        metavar="NAME",
        help="the sensor and brake every case plays with, a preset replacing the scenario file's [sensor] and "
        f"[actuator]: {', '.join(SENSORS)} (default: the scenario file's, ideal in the shipped ones; "
        f"{NCAP_2026_SENSOR} with --protocol {EURO_NCAP_2026})",
    )
    p.add_argument(
        "--collision-at",
        choices=COLLISION_AT,
        help="where a collision is judged: within the safety distance (the paper's rule) or at contact, where the "
        f"bodies touch (default: the scenario file's, safety_distance in the shipped ones; {NCAP_2026_COLLISION_AT} "
        f"with --protocol {EURO_NCAP_2026})",
    )
    p.add_argument("--sumo-seed", type=int, default=0, help="SUMO's --seed (default 0)")
    p.add_argument("--plots", type=int, default=3, help="trajectory plots for this many representative cases (0–3, default 3)")
    p.add_argument("--out", required=True, help="output folder")
    options = p.parse_args(argv)
    options.policy = options.policy or [PRETRAINED]
    options.protocol = expand_protocols(options.protocol) if options.protocol else options.protocol
    options.net = options.net or protocol_net(options.protocol)
    if any(name in PROTOCOLS_2026 for name in options.protocol or ()):
        from abts.envs.ncap2026 import CalculatorMissing, calculator

        older = [name for name in options.protocol if name not in PROTOCOLS_2026]
        if older and not (options.sensor and options.collision_at):
            raise InputError(
                f"--protocol {EURO_NCAP_2026} plays with its own defaults (--sensor {NCAP_2026_SENSOR}, --collision-at "
                f"{NCAP_2026_COLLISION_AT}), {older[0]} with the scenario file's: run them apart, or give both flags"
            )

        try:
            calculator()
        except CalculatorMissing as err:
            raise InputError(str(err)) from None
        options.sensor = options.sensor or NCAP_2026_SENSOR  # the protocol's default: a sensor a real car has
        options.collision_at = options.collision_at or NCAP_2026_COLLISION_AT  # Euro NCAP's impact: at contact
    if options.net is not None:  # cross, A10KW, DRT: a network the SUMO wheel ships
        options.net = str(wheel_network(options.net) or options.net)
    if options.cases and (options.episodes is not None or options.seed is not None):
        raise InputError("give either --cases or --episodes/--seed, not both")
    if options.protocol and (options.cases or options.episodes is not None or options.seed is not None):
        raise InputError("give either --protocol or --cases or --episodes/--seed, not two of them")
    if options.episodes is not None and options.episodes < 1:
        raise InputError(f"--episodes must be ≥ 1, got {options.episodes}")
    if options.workers < 1:
        raise InputError(f"--workers must be ≥ 1, got {options.workers}")
    if options.friction is not None and not 0.0 < options.friction <= MAX_FRICTION:
        raise InputError(f"--friction must lie in (0, {MAX_FRICTION}], got {options.friction:g}")
    if not 0 <= options.plots <= 3:
        raise InputError(f"--plots must be in [0, 3], got {options.plots}")
    if options.sensor is not None and options.sensor not in SENSORS:
        raise InputError(f"--sensor {options.sensor!r} is not one of {', '.join(SENSORS)}")
    if options.fcd_cases is not None:
        if options.fcd_cases < 1:
            raise InputError(f"--fcd-cases must be ≥ 1, got {options.fcd_cases}")
        options.fcd = True
    check_gui_options(options)
    return options


def protocol_net(protocols: list[str] | None) -> str | None:
    """The network the --protocol tests play on when --net is not given; None when they play on several
    (:func:`abts.evaluate.protocol_runs.run_networks` then runs each network's tests apart)."""
    if not protocols:
        raise InputError("the following arguments are required: --net")
    nets = list(protocol_networks(protocols))
    return nets[0] if len(nets) == 1 else None


def check_gui_options(options) -> None:
    """--gui's limits and needs; its policies play in one window (``--workers 1``), one case unless told otherwise."""
    from abts.world.generate import REAL_TIME_DELAY_MS

    if not options.gui and options.gui_delay is not None:
        raise InputError("--gui-delay needs --gui")
    options.gui_delay = REAL_TIME_DELAY_MS if options.gui_delay is None else options.gui_delay
    if not options.gui:
        return
    if options.gui_delay < 0:
        raise InputError(f"--gui-delay must be ≥ 0 ms, got {options.gui_delay:g}")
    if options.fcd:
        raise InputError(
            "--gui records no FCD (sumo-gui cannot restart a simulation); record headless with --fcd "
            "and replay a file with abts-view"
        )
    if options.ray:
        raise InputError("--gui plays in this process; it cannot run as --ray tasks")
    if options.episodes is None and not options.cases and not options.protocol:
        options.episodes = 1
    if options.episodes is not None:
        check_gui_case_count(options.episodes)
    options.workers = 1


def check_gui_case_count(count: int) -> None:
    if count > GUI_MAX_CASES:
        raise InputError(
            f"--gui shows at most {GUI_MAX_CASES} cases, got {count} (use --episodes N or a shorter --cases file)"
        )


def check_gui_runs() -> None:
    """sumo-gui is there and can open a window (its toolkit would end the process without a word of ours)."""
    from abts.evaluate.view import display_problem
    from abts.world.sumo_programs import sumo_binary

    if shutil.which(sumo_binary("sumo-gui")) is None:
        raise InputError(f"--gui: sumo-gui not found ({sumo_binary('sumo-gui')}); it comes with the eclipse-sumo package")
    problem = display_problem("abts-eval")
    if problem:
        raise InputError(f"--gui: {problem}")


def _label(text: str) -> str:
    from abts.evaluate.runner import safe_name

    return safe_name(text, fallback="policy")


def shipped_policy(scenario) -> Path | None:
    """``policies/<scenario>.pt``, else the shipped policy of its kind (a variant such as the family's scenario)."""
    for stem in (scenario.name, scenario.kind):
        path = data.policy_file(stem)
        if path.is_file():
            return path
    return None


def resolve_policies(names: list[str], scenario) -> list[tuple[str, str]]:
    """(label, source) per --policy, each checked now: built-ins by name, files loaded and matched to the scenario;
    a spec ending in ``+shield`` is that policy behind the safety filter (label and source keep the suffix)."""
    resolved = []
    for spec in names:
        name, wrapper = wrappers.split_filter(spec)
        suffix = "" if wrapper is None else f"+{wrapper}"
        label, source = _resolve_policy(name, scenario)
        resolved.append((label + suffix, source + suffix))
    resolved = _distinct_labels(resolved)
    labels = [label for label, _ in resolved]
    repeated = sorted({label for label in labels if labels.count(label) > 1})
    if repeated:
        raise InputError(f"--policy: the name(s) {repeated} are given twice (rename a policy file to compare it)")
    return resolved


def _resolve_policy(name: str, scenario) -> tuple[str, str]:
    """(label, source) of one policy without its filter: a built-in, ``pretrained`` or a policy file (checked)."""
    if name in baselines.BUILTINS:
        return name, name
    if name == PRETRAINED:
        path = shipped_policy(scenario)
        if path is None:
            raise InputError(
                f"--policy {PRETRAINED}: no shipped policy for {scenario.name} (expected "
                f"{data.policy_file(scenario.name)} or {scenario.kind}.pt)"
            )
        label = PRETRAINED
    elif name == UNIFIED:
        path = data.policy_file(UNIFIED)
        if not path.is_file():
            raise InputError(f"--policy {UNIFIED}: no shipped unified policy ({path})")
        label = UNIFIED
    else:
        path = Path(name)
        if not path.exists() and path.suffix != ".pt" and os.sep not in name:
            raise InputError(
                f"--policy {name}: unknown built-in policy (built-ins: {', '.join(baselines.BUILTINS)}, "
                f"'{PRETRAINED}', '{UNIFIED}'; or a policy file; any of them may end in "
                f"{', '.join('+' + f for f in wrappers.FILTERS)})"
            )
        label = _label(path.stem)
    from abts.control.policy import PolicyError, load

    try:
        load(path, scenario)
    except PolicyError as err:
        raise InputError(str(err)) from None
    return label, str(path.resolve())


def _distinct_labels(resolved: list[tuple[str, str]]) -> list[tuple[str, str]]:
    """Policy files of the same name (two runs' best.pt) are labelled with their run folder too: ``<run>_best``."""
    labels = [label for label, _ in resolved]

    def run_label(label: str, source: str) -> str:
        path = Path(source)
        run = path.parent.parent if path.parent.name == "evals" else path.parent
        return _label(f"{run.name}_{label}")

    return [
        (
            run_label(label, source)
            if labels.count(label) > 1 and label not in baselines.BUILTINS and label not in (PRETRAINED, UNIFIED)
            else label,
            source,
        )
        for label, source in resolved
    ]


def load_cases(options, scenario, network):
    from abts.envs.cases import read_cases_csv, sample_cases
    from abts.evaluate.runner import safe_name
    from abts.world.case import CaseError, check_fits
    from abts.world.sites import SiteError

    try:
        if options.protocol:
            names = list(dict.fromkeys(options.protocol))
            for name in names:
                problem = protocol_problem(name, scenario, network)
                if problem:
                    raise InputError(problem)
            options.protocol_grids = {
                name: (protocol_of(name).test, protocol_cases(scenario, name, network)) for name in names
            }
            cases = [case for _, grid in options.protocol_grids.values() for case in grid]
            source = "protocol " + ", ".join(names)
            for case in cases:
                site = network.sites[network.site_index(case, 0)]
                check_fits(scenario, site, case, f"--protocol: case {case.case}")
        elif options.cases:
            cases, source = read_cases_csv(scenario, options.cases), str(Path(options.cases).resolve())
            for row, case in enumerate(cases, start=2):  # every row's site, before any episode runs
                where = f"{options.cases}: row {row}"
                try:
                    check_fits(scenario, network.sites[network.site_index(case, 0)], case, where)
                except SiteError as err:
                    raise CaseError(f"{where}: {err}") from None
        else:
            episodes = 100 if options.episodes is None else options.episodes
            seed = 0 if options.seed is None else options.seed
            sites = None if network.generated else network.sites
            cases, source = sample_cases(scenario, episodes, seed, sites), f"sampled: {episodes} cases, seed {seed}"
    except CaseError as err:
        raise InputError(str(err)) from None
    if options.friction is not None:  # the same cases on another road
        cases = [dataclasses.replace(case, friction=options.friction) for case in cases]
        source += f"; friction {options.friction:g} for every case"
    seen = {}
    for case in cases:  # their FCD files would overwrite each other
        other = seen.setdefault(safe_name(case.case), case.case)
        if other != case.case:
            raise InputError(f"{options.cases}: case names '{other}' and '{case.case}' make the same file name")
    return cases, source


def prepare_out(out: str, fcd: bool) -> Path:
    path = Path(out)
    try:
        path.mkdir(parents=True, exist_ok=True)
        if fcd:
            (path / "fcd").mkdir(exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path, prefix=".abts-eval-probe"):
            pass
    except OSError as err:
        raise InputError(f"--out {out}: cannot write to the output folder ({err.strerror or err})") from None
    return path


def _cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value)
    return str(value)


def csv_lines(header: list[str], rows):
    """The CSV's lines one at a time: a long campaign's whole text at once would be a second copy of its rows."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    for values in itertools.chain([header], ([_cell(row.get(column)) for column in header] for row in rows)):
        writer.writerow(values)
        yield buffer.getvalue()
        buffer.seek(0)
        buffer.truncate()


def versions() -> dict:
    import abts
    from abts.world.stepper import sumo_version

    found = {"abts": abts.__version__, "sumo": sumo_version(), "python": sys.version.split()[0]}
    for package in ("torch", "numpy", "gymnasium"):
        try:
            found[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            found[package] = None
    return found


def run_cases(spec, cases, options, progress=None):
    """Every case's result, in case order; with --fcd-cases N only the first N cases record FCD.

    The cases after the N-th run as a second batch without FCD: each case's result depends
    on the case alone, so the split changes no number.
    """
    from dataclasses import replace

    from abts.evaluate.runner import run_all

    recorded = len(cases) if options.fcd_cases is None else min(options.fcd_cases, len(cases))
    parts = [(spec, cases[:recorded], 0), (replace(spec, fcd_dir=None), cases[recorded:], recorded)]
    results = []
    for part_spec, part, offset in parts:
        if part:
            results += [
                (offset + index, rows, traces)
                for index, rows, traces in run_all(part_spec, part, options.workers, use_ray=options.ray, progress=progress)
            ]
    return results


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        return run(argv)
    except InputError as err:
        print(f"abts-eval: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("abts-eval: error: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # stdout closed early (e.g. piped into head): the outputs are already written
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except OSError as err:  # writing the outputs
        print(f"abts-eval: error: {err.filename or ''}: {err.strerror or err}", file=sys.stderr)
        return 1
    except (RuntimeError, ValueError) as err:  # raised in a worker: a policy, the simulation
        print(f"abts-eval: error: {type(err).__name__}: {err}", file=sys.stderr)
        return 1


def run(argv, score_2026: bool = True) -> int:
    """abts-eval's steps in order: every input is checked before the first simulation, the outputs written after
    the last.  ``score_2026``: score the Euro NCAP 2026 tests played here with the calculator (a run over several
    networks scores them once, over every network: :mod:`abts.evaluate.protocol_runs`)."""
    options = get_options(argv)
    options.score_2026 = score_2026
    if options.net is None:  # --protocol tests on several networks
        if options.gui:
            raise InputError("--gui plays one network; the --protocol tests given play on several: run them apart")
        return run_networks(argv, options, run, prepare_out(options.out, False))
    scenario, network = load_world(options)
    cases, source = load_cases(options, scenario, network)
    policies = resolve_policies(options.policy, scenario)
    if options.gui:
        prepare_gui(cases)
    check_ray(options)
    out = prepare_out(options.out, options.fcd)
    shown = traced_cases(cases, options)
    spec = eval_spec(options, policies, out, shown)

    from abts.evaluate.runner import EvalError

    try:
        results, elapsed = play(spec, cases, options, out)
    except EvalError as err:
        print(f"abts-eval: error: {err}", file=sys.stderr)
        return 1
    rows = [row for _, case_rows, _ in results for row in case_rows]
    labels = [label for label, _ in policies]
    compare = write_tables(out, argv, options, scenario, network, spec, source, cases, policies, rows, elapsed)
    write_plots(out, scenario, shown, results, rows, labels)
    print(compare, end="")
    print(
        f"\n{len(cases)} cases × {len(labels)} policies in {elapsed:.1f} s ({len(cases) / elapsed:.0f} cases/s); "
        f"results in {out}"
    )
    return report_errors(rows, labels[0], len(cases))


def report_errors(rows: list[dict], first_label: str, cases: int) -> int:
    """Exit status 1, with one line on stderr, if the simulation raised on some cases (their rows have outcome
    ``error``; the other cases completed and every output is written); 0 otherwise."""
    from abts.evaluate.metrics import ERROR

    failed = [r for r in rows if r["policy"] == first_label and r["outcome"] == ERROR]
    if not failed:
        return 0
    print(
        f"abts-eval: error: the simulation raised on {len(failed)} of {cases} cases (first: case {failed[0]['case']}, "
        f"{failed[0]['error']}); their rows have outcome 'error', summary.json lists them, the rest completed",
        file=sys.stderr,
    )
    return 1


def load_world(options):
    """(scenario, network) of --net and --scenario (and --junction on a foreign network)."""
    from abts.envs.env import load_world as load
    from abts.world.network import NetworkError
    from abts.world.scenario import ScenarioError

    try:
        return load(options.net, options.scenario, junctions=options.junction)
    except (NetworkError, ScenarioError) as err:
        raise InputError(str(err)) from None


def prepare_gui(cases) -> None:
    """--gui: the case count fits and sumo-gui can open a window."""
    check_gui_case_count(len(cases))
    check_gui_runs()


def check_ray(options) -> None:
    """--ray: Ray is installed (it is an extra)."""
    if options.ray:
        try:
            import ray  # noqa: F401
        except ImportError:
            raise InputError("--ray needs Ray: pip install 'abts[ray]'") from None


def traced_cases(cases, options) -> list:
    """The representative cases whose traces are kept for the trajectory plots (--plots of them)."""
    from abts.evaluate import plots

    return plots.representative_cases(cases, options.plots) if options.plots else []


def eval_spec(options, policies, out: Path, shown):
    """What every worker needs to play a case (:class:`abts.evaluate.runner.EvalSpec`)."""
    from abts.evaluate.runner import EvalSpec

    return EvalSpec(
        net=str(Path(options.net).resolve()),
        scenario=None if options.scenario is None else str(Path(options.scenario).resolve()),
        policies=tuple(policies),
        fcd_dir=str((out / "fcd").resolve()) if options.fcd else None,
        trace_cases=frozenset(c.case for c in shown),
        sumo_seed=options.sumo_seed,
        gui=options.gui,
        gui_delay_ms=options.gui_delay,
        junctions=tuple(options.junction or ()),
        zone=options.zone,
        sensor=getattr(options, "sensor", None),
        collision_at=getattr(options, "collision_at", None),
    )


def play(spec, cases, options, out: Path):
    """(results of :func:`run_cases`, seconds taken): every case with every policy, behind a progress bar.

    FCD files a worker left half-written when it died are removed (its case was played again).
    """
    from tqdm import tqdm

    started = time.perf_counter()
    with tqdm(total=len(cases), desc="cases", unit="case", disable=None, file=sys.stderr) as bar:
        results = run_cases(spec, cases, options, progress=bar.update)
    elapsed = time.perf_counter() - started
    if options.fcd:
        for leftover in (out / "fcd").glob(".*.tmp"):  # from a worker that died mid-episode
            leftover.unlink(missing_ok=True)
    return results, elapsed


def write_tables(out: Path, argv, options, scenario, network, spec, source: str, cases, policies, rows, elapsed) -> str:
    """episodes.csv (one row per case and policy), summary.json and compare.md; returns compare.md's text."""
    from abts.evaluate import metrics
    from abts.evaluate.metrics import ERROR

    labels = [label for label, _ in policies]
    header = metrics.episode_columns(scenario, sites=not network.generated, scene=scene_keys_set(cases))
    atomic.write_lines(out / "episodes.csv", csv_lines(header, rows))
    summary = metrics.summarise(rows, labels, scenario.on_gap)
    # whether a case is avoidable or drivable is the case's, not the policy's: read off the first policy's rows
    avoidable, drivable = (sum(bool(r[key]) for r in rows if r["policy"] == labels[0]) for key in ("avoidable", "drivable"))
    errors = [{"case": r["case"], "error": r["error"]} for r in rows if r["policy"] == labels[0] and r["outcome"] == ERROR]
    report = {
        "scenario": scenario.name,
        "kind": scenario.kind,
        "net": spec.net,
        "scenario_file": str(scenario.path) if scenario.path else None,
        "zone": options.zone or scenario.episode.zone if scenario.kind == "intersection" else None,
        "sensor": options.sensor or scenario.sensor.name,
        "collision_at": options.collision_at or scenario.episode.collision_at,
        "cases_source": source,
        "cases": len(cases),
        "avoidable_cases": avoidable,
        "drivable_cases": drivable,
        "seeds": {
            "cases": None if options.cases or options.protocol else (0 if options.seed is None else options.seed),
            "sumo": options.sumo_seed,
        },
        "policies": {label: {"source": src, **summary[label]} for label, src in policies},
        "errors": errors,
        "oracle": list(baselines.ORACLE),
        "workers": options.workers,
        "ray": options.ray,
        "fcd": options.fcd,
        "elapsed_s": round(elapsed, 3),
        "cases_per_s": round(len(cases) / elapsed, 2) if elapsed > 0 else None,
        "versions": versions(),
        "command": ["abts-eval", *argv],
    }
    points = None if errors else ncap_points(options, rows, labels)  # a test point that raised has no colour
    if points:
        report["ncap"] = points
    points_2026 = None if errors or not options.score_2026 else ncap2026_points(out, options.protocol, rows, labels, options)
    if points_2026:
        report["ncap2026"] = points_2026
    atomic.write_text(out / "summary.json", json.dumps(report, indent=2) + "\n")
    compare = (
        f"# {scenario.name}: {len(cases)} cases ({source}), {avoidable} avoidable by a constant policy, "
        f"{drivable} drivable safely\n\n" + metrics.compare_table(summary, labels)
    )
    if points:
        from abts.evaluate import ncap

        compare += "\n## Euro NCAP points\n\n" + ncap.score_table(points["policies"], labels)
    if points_2026:
        from abts.evaluate import workbook2026

        compare += "\n" + workbook2026.compare_section(points_2026, labels)
    atomic.write_text(out / "compare.md", compare)
    return compare


def write_plots(out: Path, scenario, shown, results, rows, labels) -> None:
    """trajectory_<case>.png per traced case, their traces step by step in trajectories.csv, and outcome_map.png."""
    from abts.evaluate import plots

    trajectory_rows = []
    by_case = {case_rows[0]["case"]: (case_rows, traces) for _, case_rows, traces in results if traces}
    for name, case in {case.case: case for case in shown}.items():
        if name not in by_case:  # the simulation raised on it: no trace
            continue
        case_rows, traces = by_case[name]
        plots.trajectory(out / f"trajectory_{_label(name)}.png", case, traces, {r["policy"]: r for r in case_rows}, scenario)
        for label, trace in traces.items():
            for i in range(len(trace["time_s"])):
                trajectory_rows.append({"case": name, "policy": label, **{k: v[i] for k, v in trace.items()}})
    if trajectory_rows:
        header_cols = ["case", "policy", *[k for k in trajectory_rows[0] if k not in ("case", "policy")]]
        atomic.write_lines(out / "trajectories.csv", csv_lines(header_cols, trajectory_rows))
    plots.outcome_map(out / "outcome_map.png", rows, labels, scenario)


if __name__ == "__main__":
    sys.exit(main())
