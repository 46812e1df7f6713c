"""The files abts ships inside its package: its networks, scenario files and trained policies.

They are found through :mod:`importlib.resources`, so an installed wheel plays as a checkout does (whose
``sumo_nets/``, ``scenarios/`` and ``policies/`` are links to these folders).  A user's own file always
wins: a path that exists is used as given; only a name that is no file is looked up here.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

#: The package's data folder on disk (SUMO reads networks by path, so the package must be installed unzipped).
DATA_DIR = Path(str(files(__name__)))
NETS_DIR = DATA_DIR / "sumo_nets"
SCENARIOS_DIR = DATA_DIR / "scenarios"
POLICIES_DIR = DATA_DIR / "policies"


def _packaged(given: str | Path, folder: Path, suffix: str) -> Path:
    """``given`` if it is a file; else the packaged file it names, as ``sumo_nets/intersection.net.xml``,
    ``intersection.net.xml`` or ``intersection``; else ``given`` unchanged (the caller reports it missing)."""
    path = Path(given)
    if path.exists():
        return path
    parts = path.parts[1:] if path.parts and path.parts[0] == folder.name else path.parts
    if not parts or path.is_absolute():
        return path
    relative = Path(*parts)
    for candidate in (folder / relative, folder / relative.with_name(relative.name + suffix)):
        if candidate.exists():
            return candidate
    return path


def network_file(given: str | Path) -> Path:
    """A network by path, or one of abts's own by name (``intersection``, ``family/x090_l1_pri``)."""
    return _packaged(given, NETS_DIR, ".net.xml")


def scenario_file(given: str | Path) -> Path:
    """A scenario file by path, or one of abts's own by name (``intersection``, ``family/intersection``)."""
    return _packaged(given, SCENARIOS_DIR, ".toml")


def policy_file(name: str) -> Path:
    """The shipped policy ``policies/<name>.pt`` (it may not exist: the caller says so)."""
    return POLICIES_DIR / f"{name}.pt"
