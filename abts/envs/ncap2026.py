"""Euro NCAP 2026's Frontal Collisions prediction grids, read from Euro NCAP's own calculator template.

The 2026 rating is computed by Euro NCAP's published calculator, ``euroncap-rating-2026`` (the ``ncap`` extra).  Its
template ``ca_template.xlsx`` holds every Frontal Collisions test as a block of a prediction sheet: one row per test
speed (and target speed), one column per impact location (or target speed), and one cell per test point, which an
OEM colours by its predicted impact speed.  :func:`grid_cells` reads those blocks from the installed template, so
abts plays exactly the cells the calculator scores: a cell is a test point when the template gives it a colour list
(its data validation) inside the block's scored columns (the calculator's ``data_model.MATRIX_INDICES``).

A cell's **impact location** is its column's header (Car & PTW: 1.25 … −0.25; pedestrians and cyclists: 1 … 0).
The 2026 protocol's own definition was not available here; abts reads it as the point across the car's front, from
its left edge (0) to its right edge (1), which is what the calculator's gate implies: it calls the cell under the
header 0.25 of "CPNA day" the "75 % impact location" of a pedestrian from the near (right) side
(``crash_avoidance/compute_score.py``, ``check_general_requirements_rules``).

The calculator is imported only when a grid is read (:func:`calculator` says in one line how to install it); abts
without the ``ncap`` extra runs everything else.
"""

from __future__ import annotations

import dataclasses
import functools
import re
from dataclasses import dataclass

#: The two Frontal Collisions prediction sheets of the calculator's template.
SHEETS = ("FC - Car & PTW pred.", "FC - Ped & Cyc pred.")
#: The extra that installs the calculator.
EXTRA_HINT = "pip install 'abts[ncap]' (Euro NCAP's euroncap-rating-2026 calculator)"


class CalculatorMissing(RuntimeError):
    """The calculator (``euroncap-rating-2026``) is not installed."""


@dataclass(frozen=True)
class Cell:
    """One test point of a 2026 prediction grid."""

    block: str
    """The calculator's name of the block (``CCRs``, ``CPNA night``): its ``MATRIX_INDICES`` key."""
    sheet: str
    coordinate: str
    """The cell in the sheet (``E5``)."""
    row: int
    col: int
    """Position in the block's scored matrix (0-based), as the calculator counts it."""
    vut_kmh: float
    target_kmh: float | None
    impact: float | None
    """The column's impact location (None where the columns are target speeds)."""
    night: bool
    colours: tuple[str, ...]
    """The colours the template allows here (``Green``, ``Red``, ...; without ``N/A``)."""
    tag: str = ""
    """Tells apart two rows of a block with the same speeds (CPLA's warning-choice rows, CPTA's near side)."""
    turn: str | None = None
    """The turning tests (CPTA, CBTA): the side the ego turns to, ``farside`` (across the oncoming lane) or
    ``nearside``."""
    target_direction: str | None = None
    """The turning tests: whether the target travels the ``same`` way as the ego before its turn or the
    ``opposite`` way."""

    @property
    def test(self) -> str:
        """The scenario's name in the calculator's Input parameters (``CPNA`` of ``CPNA night``)."""
        return scenario_of(self.block)

    @property
    def name(self) -> str:
        """The case name abts plays the cell under (unique over both sheets)."""
        slug = re.sub(r"[^a-z0-9]+", "-", self.block.lower()).strip("-")
        text = f"2026-{slug}_{round(self.vut_kmh):03d}kmh"
        if self.target_kmh is not None:
            text += f"_t{round(self.target_kmh):03d}kmh"
        if self.impact is not None:
            text += f"_il{round(self.impact * 100):+04d}"
        return text + self.tag


def scenario_of(block: str) -> str:
    """The calculator's scenario of a block: ``CPNA day`` → ``CPNA``, ``CPTAfs & CPTAns`` → ``CPTA``."""
    head = block.split(" ")[0]
    return head[:4] if head.startswith(("CPTA", "CBTA")) else head


def calculator():
    """The calculator's modules (``data_model``, ``matrix_processing``, ``common``), or :class:`CalculatorMissing`."""
    try:
        from euroncap_rating_2026 import common
        from euroncap_rating_2026.crash_avoidance import data_model, matrix_processing
    except ImportError as err:
        raise CalculatorMissing(f"Euro NCAP 2026 needs its calculator: {EXTRA_HINT}") from err
    return data_model, matrix_processing, common


def template_path():
    """The calculator's own ``ca_template.xlsx`` (where its ``generate-template`` copies it from)."""
    calculator()
    from importlib.resources import files

    return files("data").joinpath("ca_template.xlsx")


def _kmh(text) -> float | None:
    match = re.fullmatch(r"\s*(-?[\d.]+)\s*km/h\s*", str(text)) if text is not None else None
    return float(match.group(1)) if match else None


def _allowed_colours(ws) -> dict[str, tuple[str, ...]]:
    """Every cell of the sheet that has a colour list, with its colours (``N/A`` left out)."""
    from openpyxl.utils.cell import range_boundaries

    allowed = {}
    for validation in ws.data_validations.dataValidation:
        words = tuple(w for w in (validation.formula1 or "").strip('"').split(",") if w and w != "N/A")
        if "Green" not in words:
            continue
        for part in str(validation.sqref).split():
            min_col, min_row, max_col, max_row = range_boundaries(part)
            for r in range(min_row, max_row + 1):
                for c in range(min_col, max_col + 1):
                    allowed[(r, c)] = words
    return allowed


def _word(ws, row: int, col: int | None) -> str | None:
    """A row's label in column ``col`` in lower case (None without the column)."""
    return str(ws.cell(row, col).value).strip().lower() if col else None


def _block_cells(ws, block: str, top: int, start_col: int, n_cols: int, allowed) -> list[Cell]:
    """The test points of one block whose label is in column A of row ``top``."""
    from openpyxl.utils.cell import get_column_letter

    headers = {c: ws.cell(top, c).value for c in range(1, ws.max_column + 1)}
    target_col = next((c for c, h in headers.items() if h == "Target speed" and c < start_col + 1), None)
    night_col = next((c for c, h in headers.items() if h in ("Day/Night",)), None)
    turn_col = next((c for c, h in headers.items() if h == "Turn"), None)
    direction_col = next((c for c, h in headers.items() if h == "Target direction"), None)
    cells, r = [], top + 2
    while _kmh(ws.cell(r, 1).value) is not None:
        vut = _kmh(ws.cell(r, 1).value)
        night = bool(night_col and str(ws.cell(r, night_col).value).strip().lower() == "night") or block.endswith("night")
        turn = _word(ws, r, turn_col)
        direction = _word(ws, r, direction_col)
        for j in range(n_cols):
            c = start_col + 1 + j  # MATRIX_INDICES counts columns from 0
            if (r, c) not in allowed:
                continue
            header = ws.cell(top + 1, c).value
            column_kmh = _kmh(header)
            target = column_kmh if column_kmh is not None else _kmh(ws.cell(r, target_col).value) if target_col else None
            impact = None if column_kmh is not None else float(header)
            where = {"sheet": ws.title, "coordinate": f"{get_column_letter(c)}{r}", "row": r - top - 2, "col": j}
            speeds = {"vut_kmh": vut, "target_kmh": target, "impact": impact, "night": night}
            labels = {"turn": turn, "target_direction": direction}
            cells.append(Cell(block, **where, **speeds, colours=allowed[(r, c)], **labels))
        r += 1
    seen: dict[tuple, int] = {}
    for cell in cells:
        seen[(cell.vut_kmh, cell.target_kmh, cell.impact)] = seen.get((cell.vut_kmh, cell.target_kmh, cell.impact), 0) + 1
    return [dataclasses.replace(c, tag=f"_row{c.row}") if seen[(c.vut_kmh, c.target_kmh, c.impact)] > 1 else c for c in cells]


@functools.cache
def grid_cells() -> tuple[Cell, ...]:
    """Every test point of the template's two Frontal Collisions prediction sheets, block by block."""
    import openpyxl

    data_model, _, _ = calculator()
    workbook = openpyxl.load_workbook(template_path())
    cells = []
    for sheet in SHEETS:
        ws = workbook[sheet]
        allowed = _allowed_colours(ws)
        labels = {str(ws.cell(r, 1).value).strip(): r for r in range(1, ws.max_row + 1) if ws.cell(r, 1).value}
        for block, where in data_model.MATRIX_INDICES.items():
            if block in labels:
                cells += _block_cells(ws, block, labels[block], where["start_col"], where["n_cols"], allowed)
    return tuple(cells)


def blocks() -> dict[str, list[Cell]]:
    """The grid's cells by block, in the template's order."""
    out: dict[str, list[Cell]] = {}
    for cell in grid_cells():
        out.setdefault(cell.block, []).append(cell)
    return out
