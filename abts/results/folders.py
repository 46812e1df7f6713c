"""Where the pipeline reads and writes: its work folder, and the project folders it publishes to.

Every stage writes under the work folder (``results/`` by default, which git ignores):
runs, evaluations, the policies it shipped and the report.  Only with ``--publish`` does
it also copy the shipped policies into ``policies/`` and the report into ``docs/``: those
are committed files, and a trial run must not overwrite them unasked.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

from abts import atomic

#: The project checkout abts is installed from (editable): sumo_nets/, policies/, docs/, tools/.
ROOT = Path(__file__).resolve().parents[2]


@dataclass(frozen=True)
class Folders:
    """The work folder and the two publish targets; ``publish`` says whether the targets are written."""

    work: Path
    policies: Path
    docs: Path
    publish: bool = False

    @property
    def runs(self) -> Path:
        return self.work / "runs"

    def run(self, scenario: str, preset: str, seed: int) -> Path:
        return self.runs / f"{scenario}__{preset}__s{seed}"

    def evaluation(self, scenario: str, kind: str) -> Path:
        """An abts-eval output folder: ``kind`` is validation, test, grid or valley."""
        return self.work / "eval" / scenario / kind

    @property
    def candidates(self) -> Path:
        """Copies of the runs' policies under the names abts-eval labels them by."""
        return self.work / "policies"

    @property
    def shipped(self) -> Path:
        return self.work / "shipped"

    @property
    def report(self) -> Path:
        return self.work / "report"

    def shipped_policy(self, scenario: str) -> Path:
        """The scenario's shipped policy: the ship stage's copy, else (a work folder it never ran on) the published one."""
        mine = self.shipped / f"{scenario}.pt"
        return self.policies / mine.name if not mine.exists() and (self.policies / mine.name).exists() else mine

    def published(self, source: Path, target: Path) -> Path | None:
        """With ``publish``: copy ``source`` (a file under the work folder) into the folder ``target``."""
        if not self.publish:
            return None
        target.mkdir(parents=True, exist_ok=True)
        copy = target / source.name
        atomic.write_bytes(copy, source.read_bytes())
        print(f"publish: {copy}", flush=True)
        return copy


def net(scenario: str) -> Path:
    return ROOT / "sumo_nets" / f"{scenario}.net.xml"


def bin_path(name: str) -> str:
    """A console script of the environment this Python runs in (abts-train, abts-eval)."""
    return str(Path(sys.executable).with_name(name))
