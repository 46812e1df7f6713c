"""Euro NCAP 2026 Frontal Collisions points, computed by Euro NCAP's own calculator from abts's simulated runs.

For each policy abts fills the calculator's template the way a car maker fills it with its virtual-testing
predictions, and lets the calculator (``euroncap_rating_2026 crash_avoidance``) do all the scoring:

1. ``generate-template`` writes the template.  abts colours every played test point by its simulated impact speed
   (:func:`colour`: the band the calculator's own ``ComputedTestPoint`` puts the speed in), declares the played
   scenarios' prediction method ``VTA`` (virtual testing) and every other scenario ``N/A`` (the calculator scores a
   scenario nobody predicted 0), claims no robustness layer (``NO``: abts plays none of them) and no driver-state
   link (``No``).
2. ``preprocess`` (seeded: it picks the verification test points at random) adds the verification sheets; abts
   writes each verification test's measured value from the same simulated run, and ``PASS`` for the general
   requirements (availability, driver interaction and the like, which a simulation does not judge; the calculator's
   own gate on CCRs ≤ 20 km/h and CPNA-75 at 10 km/h still applies).
3. ``compute-score`` scores that workbook; abts reads its report's test and scenario scores.

The measured value of a test point is its impact speed in km/h (0 without a collision): the relative speed where
the target moves along the ego's path (CCRm, CCRb), else the ego's own (a stopped car, a crossing car or
pedestrian), as :mod:`abts.evaluate.ncap` reads episodes.  ``abts-eval --protocol euro-ncap-2026`` judges a
collision where the bodies touch (``--collision-at contact``, its default), as Euro NCAP measures an impact speed:
an ego that stops 1 m short of the target has avoided it, though it broke abts's 5 m safety distance, which the
controllers still keep.  ``--collision-at safety_distance`` gives the stricter reading of abts's own rules.

Files: ``<out>/euro-ncap-2026/<policy>.xlsx`` (the workbook the calculator scored; ``compute-score -i`` scores it
again) and ``<policy>.report.xlsx`` (the calculator's report).
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from abts import atomic
from abts.envs.ncap2026 import Cell, calculator, grid_cells
from abts.envs.protocols import PROTOCOLS_2026, plays
from abts.evaluate import ncap

#: The calculator's colour words as the template writes them.
COLOURS = ("Green", "Yellow", "Orange", "Brown", "Red")
#: The tests the relative impact speed scores (the target drives along the ego's path).
RELATIVE = ("CCRm", "CCRb")
#: The calculator's two Frontal Collisions subelements abts plays, and their names in summary.json.
PARTS = {"Car & PTW": "car_ptw", "Pedestrian & cyclist": "ped_cyc"}
#: The calculator's Frontal Collisions scenarios abts does not play, and why (scored 0: prediction method N/A).
NOT_PLAYED = {
    "CCFhos": "head-on: abts's roads carry no car driving toward the ego in its lane",
    "CCFhol": "head-on: abts's roads carry no car driving toward the ego in its lane",
    "CPTA": "the ego turning across a pedestrian crossing: abts's crossroads have no footpaths or crossings",
    "CBNAO": "a cyclist crossing from behind an obstruction: abts's crossroads have no parked cars to hide one",
}
#: The scenarios abts plays in part, and why the rest is not played (those test points are predicted red).
PARTLY_PLAYED = {
    "CBTA": "played: the far-side (left) turn across an oncoming cyclist; not played: the far-side turn across a "
    "cyclist riding the ego's way and both near-side turns (they need a cycle lane beside or against the ego's lane, "
    "which abts's one-lane crossroads lack)",
}
_RUN = (
    "import random, sys; random.seed(int(sys.argv[1])); "
    "from euroncap_rating_2026.cli import cli; cli(sys.argv[2:], prog_name='euroncap_rating_2026')"
)


class CalculatorError(RuntimeError):
    """The calculator refused a workbook or failed; the message is its own last line."""


def version() -> str:
    """The installed calculator's version."""
    from importlib.metadata import version as installed

    return installed("euroncap-rating-2026")


def played_tests(protocols) -> set[str]:
    """The calculator's scenarios the ``--protocol`` parts play (``CCRs``, ``CPNA``, ...)."""
    return {PROTOCOLS_2026[name].test for name in protocols if name in PROTOCOLS_2026}


def played_cells(protocols) -> list[Cell]:
    """The test points the parts play, in the template's order."""
    parts = [PROTOCOLS_2026[name] for name in protocols if name in PROTOCOLS_2026]
    return [cell for cell in grid_cells() if any(cell.block in part.blocks and plays(part, cell) for part in parts)]


def unplayed_cells(protocols) -> list[Cell]:
    """The test points of the played scenarios that no part plays (:data:`PARTLY_PLAYED`): predicted red, measured
    as an impact at the test speed, so that they earn nothing."""
    tests, played = played_tests(protocols), {cell.name for cell in played_cells(protocols)}
    return [cell for cell in grid_cells() if cell.test in tests and cell.name not in played]


def impact_kmh(row: dict, cell: Cell) -> float:
    """The measured value of a test point: its impact speed in km/h, 0 without a collision."""
    if row.get("outcome") != "collision":
        return 0.0
    value = ncap.impact_kmh(row, relative=cell.test in RELATIVE)
    if value is None:
        raise CalculatorError(f"case {cell.name}: a collision without an impact speed")
    return max(value, 0.0)


def colour(cell: Cell, value_kmh: float) -> str:
    """The colour band the calculator puts ``value_kmh`` in at this test point (its ``ComputedTestPoint``)."""
    _, matrix, common = calculator()
    point = matrix.TestPoint(
        row=cell.row,
        col=cell.col,
        color=common.PredictionColor.GREEN,
        test_range=matrix.TestRange.STANDARD,
        attributes={"VUT speed": f"{cell.vut_kmh:g} km/h", "Function": "AEB"},
    )
    computed = matrix.ComputedTestPoint(point, test_name=cell.block, value=value_kmh)
    word = computed.measured_color.value.capitalize()
    if word not in cell.colours:
        raise CalculatorError(f"case {cell.name}: {value_kmh:.2f} km/h falls in {word}, not a colour of {cell.coordinate}")
    return word


def _calculator(command: str, args: list[str], cwd: Path, seed: int = 0) -> None:
    """``euroncap_rating_2026 crash_avoidance COMMAND ARGS`` in ``cwd`` (Python's ``random`` seeded first)."""
    done = subprocess.run(
        [sys.executable, "-c", _RUN, str(seed), "crash_avoidance", command, *args],
        cwd=cwd,
        capture_output=True,
        text=True,
    )
    if done.returncode != 0:
        lines = [line for line in (done.stdout + done.stderr).splitlines() if line.strip()]
        raise CalculatorError(f"euroncap_rating_2026 crash_avoidance {command}: {lines[-1] if lines else done.returncode}")


def _listed_cells(ws, words: tuple[str, ...] = ()):
    """The sheet's cells that offer a list of choices holding every one of ``words``."""
    for validation in ws.data_validations.dataValidation:
        if all(word in (validation.formula1 or "") for word in words):
            for ref in str(validation.sqref).split():
                for row in ws[ref] if ":" in ref else ((ws[ref],),):
                    yield from row


def _fill_inputs(workbook, colours: dict[str, str], tests: set[str]) -> None:
    """The template's input cells: the played cells' colours, the prediction methods, no robustness layer."""
    for cell in grid_cells():
        if cell.name in colours:
            workbook[cell.sheet][cell.coordinate] = colours[cell.name]
    for sheet in ("FC - Car & PTW pred.", "FC - Ped & Cyc pred."):
        for c in _listed_cells(workbook[sheet], ("AEB", "FCW")):
            c.value = "AEB"  # abts's controllers brake: no warning-only function
    inputs, scenario = workbook["Input parameters"], None
    for r in range(2, inputs.max_row + 1):
        if r > 2 and inputs.cell(r, 2).value not in (None, "Frontal Collisions"):
            break
        scenario = inputs.cell(r, 5).value or scenario
        if str(inputs.cell(r, 6).value).startswith("Prediction"):
            inputs.cell(r, 7).value = "VTA" if scenario in tests else "N/A"
    claims = {"FC - Car & PTW robust. pred.": "NO", "FC - Ped & Cyc robust. pred.": "NO", "FC - Driver State Link": "No"}
    for sheet, word in claims.items():
        for c in _listed_cells(workbook[sheet]):
            c.value = word


def _fill_verification(workbook, values: dict[tuple[str, int, int], float]) -> None:
    """The verification sheets ``preprocess`` added: each test's measured value, the general requirements PASS."""
    for sheet in ("FC - Car & PTW verif.", "FC - Ped & Cyc verif."):
        ws = workbook[sheet]
        top = {ws.cell(1, c).value: c for c in range(1, ws.max_column + 1)}
        header = None
        for r in range(1, ws.max_row + 1):
            first = ws.cell(r, 1).value
            if first == "General requirements":
                ws.cell(r, top["Value"]).value = "PASS"
            elif first == "Scenario" and r > 1:
                header = {ws.cell(r, c).value: c for c in range(1, ws.max_column + 1)}
            elif header and first:
                where = tuple(int(x) for x in str(ws.cell(r, header["Test point"]).value).strip("()").split(","))
                key = (first, *where)
                if key not in values:
                    raise CalculatorError(f"{sheet} row {r}: verification test {key} of a test abts did not play")
                ws.cell(r, header["Value"]).value = round(values[key], 3)


def _scores(report: Path) -> tuple[dict, dict]:
    """The report's part scores (``car_ptw``, ``ped_cyc``: score, max) and scenario scores (scenario → layer →
    [score, max])."""
    import openpyxl

    workbook = openpyxl.load_workbook(report, data_only=True)
    parts = {}
    for row in workbook["Test Scores"].iter_rows(min_row=2, values_only=True):
        if row[2] in PARTS and row[1] in (None, "Frontal Collisions") and PARTS[row[2]] not in parts:
            parts[PARTS[row[2]]] = (float(row[3]), float(row[4]))
    scenarios: dict[str, dict] = {}
    element = scenario = None
    for row in workbook["Scenario Scores"].iter_rows(min_row=2, values_only=True):
        element, scenario = row[1] or element, row[4] or scenario
        if element == "Frontal Collisions" and row[5]:
            scenarios.setdefault(scenario, {})[row[5].lower()] = [float(row[6]), float(row[7])]
    return parts, scenarios


#: What the calculator's Frontal Collisions gate checks, as its log names each check that failed.
_GATE_CHECKS = {
    "CCRs <=20km/h": "CCRs ≤ 20 km/h not green",
    "CPNA day": "CPNA-75 day at 10 km/h not green",
    "CPNA night": "CPNA-75 night at 10 km/h not green",
    "FC Car&PTW General requirements": "Car & PTW general requirements failed",
    "FC Ped&Cyc General requirements": "Pedestrian & cyclist general requirements failed",
}


def _gate(log: Path) -> str:
    """``pass``, or ``fail: ...`` with the checks for which the calculator zeroed every Frontal Collisions point (read
    from its log)."""
    text = log.read_text(encoding="utf-8", errors="replace") if log.exists() else ""
    fails = [line.split("Reasons:", 1)[1] for line in text.splitlines() if "Frontal Collision FAIL" in line]
    if not fails:
        return "pass"
    return "fail: " + "; ".join(said for check, said in _GATE_CHECKS.items() if check in fails[-1])


def score_policy(rows: dict[str, dict], protocols, workbook_path: Path, seed: int) -> dict:
    """One policy's workbook, scored by the calculator: ``rows`` maps case name → its episode row.  Writes
    ``workbook_path`` and the report beside it; returns the policy's summary.json entry."""
    import openpyxl

    cells = played_cells(protocols)
    missing = [cell.name for cell in cells if cell.name not in rows]
    if missing:
        raise CalculatorError(f"no episode for test point {missing[0]} ({len(missing)} missing)")
    unplayed = unplayed_cells(protocols)
    values = {cell.name: impact_kmh(rows[cell.name], cell) for cell in cells}
    values.update({cell.name: cell.vut_kmh for cell in unplayed})
    colours = {cell.name: colour(cell, values[cell.name]) for cell in (*cells, *unplayed)}
    tests = played_tests(protocols)
    with tempfile.TemporaryDirectory(prefix="abts-ncap2026-") as tmp:
        work = Path(tmp)
        _calculator("generate-template", [], work)
        book = openpyxl.load_workbook(work / "ca_template.xlsx")
        _fill_inputs(book, colours, tests)
        book.save(work / "predicted.xlsx")
        (work / "pre").mkdir()
        _calculator("preprocess", ["-i", "predicted.xlsx", "-o", "pre"], work, seed)
        book = openpyxl.load_workbook(next((work / "pre").glob("*.xlsx")))
        _fill_verification(book, {(cell.block, cell.row, cell.col): values[cell.name] for cell in (*cells, *unplayed)})
        book.save(work / "verified.xlsx")
        (work / "score").mkdir()
        _calculator("compute-score", ["-i", "verified.xlsx", "-o", "score"], work)
        report = next((work / "score").glob("*report*.xlsx"))
        parts, scenarios = _scores(report)
        gate = _gate(work / "euroncap_rating_2026.log")  # the calculator logs into its working folder
        atomic.write_bytes(workbook_path, (work / "verified.xlsx").read_bytes())
        report_path = workbook_path.with_suffix(".report.xlsx")
        atomic.write_bytes(report_path, report.read_bytes())
    entry = {name: round(score, 4) for name, (score, _) in parts.items()}
    entry.update({f"{name}_max": top for name, (_, top) in parts.items()})
    entry["gate"] = gate
    entry["tests"] = {}
    for test, layers in scenarios.items():
        played = [cell for cell in cells if cell.test == test]
        counts = {word.lower(): sum(colours[c.name] == word for c in played) for word in COLOURS}
        entry["tests"][test] = {
            "points": round(sum(score for score, _ in layers.values()), 4),
            "max_points": round(sum(top for _, top in layers.values()), 4),
            "layers": layers,
            "played": bool(played),
            "test_points": len(played),
            "unplayed_test_points": sum(cell.test == test for cell in unplayed),
            "colours": counts if played else None,
        }
    entry["workbook"] = str(workbook_path)
    entry["report"] = str(report_path)
    return entry


def score_table(points: dict, labels: list[str]) -> str:
    """Markdown: every Frontal Collisions scenario's points per policy, then both parts' totals and the gate."""
    entries = points["policies"]
    first = entries[labels[0]]
    lines = [
        "| scenario (test points played) | " + " | ".join(labels) + " |",
        "|---|" + "---:|" * len(labels),
    ]
    for test, info in first["tests"].items():
        played = f"{info['test_points']}" if info["played"] else "not played"
        if info.get("unplayed_test_points"):
            played += f" of {info['test_points'] + info['unplayed_test_points']}"
        cells = [f"{entries[label]['tests'][test]['points']:.3f}" for label in labels]
        lines.append(f"| {test} ({played}, of {info['max_points']:g}) | " + " | ".join(cells) + " |")
    for part, name in (("car_ptw", "Car & PTW"), ("ped_cyc", "Pedestrian & cyclist")):
        cells = [f"**{entries[label][part]:.2f}**" for label in labels]
        lines.append(f"| **{name}** (of {first[part + '_max']:g}) | " + " | ".join(cells) + " |")
    lines.append(
        "| gate (CCRs ≤ 20 km/h, CPNA-75 at 10 km/h green) | " + " | ".join(entries[label]["gate"] for label in labels) + " |"
    )
    return "\n".join(lines) + "\n"


def compare_section(points: dict, labels: list[str]) -> str:
    """compare.md's Euro NCAP 2026 section: the table, the sensor, where the workbooks are."""
    return (
        f"## Euro NCAP 2026 Frontal Collisions ({points['calculator']}, sensor {points['sensor']}, "
        f"collisions at {points.get('collision_at') or 'safety_distance'})\n\n"
        + score_table(points, labels)
        + "\nWorkbooks: `euro-ncap-2026/<policy>.xlsx`, each scored by the calculator; its report beside it.\n"
    )


def clear(folder: Path) -> None:
    """An empty ``folder`` for the workbooks (a previous run's are removed)."""
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
