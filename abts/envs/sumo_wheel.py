"""The networks the eclipse-sumo wheel ships (its ``tools/game/`` examples, ``sumolib``'s scenarios), named short.

abts plays any SUMO network; these are the ones every installation has, so they are where a policy meets
junctions it never trained on (``tools/sumo_networks.py``, the results pipeline's "SUMO's networks" stage).
A network is named by its path in the wheel's SUMO folder without ``tools/`` and the suffix
(``game/grid6/grid6``), or by one of :data:`SHORT_NAMES`.
"""

from __future__ import annotations

from pathlib import Path

from abts.envs.sites_cli import foreign_sites
from abts.world.network import DEFAULT_FOREIGN_SCENARIO, NetworkError
from abts.world.scenario import load_scenario
from abts.world.sites import needs_of, usable

#: Short name → the network's path inside the wheel's SUMO folder.
SHORT_NAMES = {
    "cross": "tools/game/cross/cross.net.xml",  # 9 junctions, one 4-way traffic light
    "A10KW": "tools/game/A10KW/osm.net.xml",  # an OSM import: 232 junctions, 92 right-before-left
    "DRT": "tools/game/DRT/osm.net.xml",  # a 5 MB OSM import of a town
}


def sumo_home() -> Path:
    import sumo

    return Path(sumo.SUMO_HOME)


def every_network() -> list[Path]:
    """Every SUMO network in the wheel's SUMO folder (``.net.xml`` and ``.net.xml.gz``), sorted by path."""
    home = sumo_home()
    return sorted((p for p in home.rglob("*.net.xml*") if p.name.endswith((".net.xml", ".net.xml.gz"))), key=str)


def network_name(path: Path) -> str:
    """The short name of a wheel network: ``cross`` …, else its path without ``tools/`` and the suffix."""
    relative = path.relative_to(sumo_home()).as_posix()
    for name, known in SHORT_NAMES.items():
        if known == relative:
            return name
    return relative.removeprefix("tools/").removesuffix(".gz").removesuffix(".net.xml")


def network_path(name: str) -> Path:
    """The file of a short name or of a name :func:`network_name` gives."""
    if name in SHORT_NAMES:
        return sumo_home() / SHORT_NAMES[name]
    for path in every_network():
        if network_name(path) == name:
            return path
    raise KeyError(f"no network {name!r} in the SUMO wheel at {sumo_home()}")


def wheel_network(given: str | Path) -> Path | None:
    """The wheel's network that ``given`` names, when it is one of :data:`SHORT_NAMES` and no file of that name
    exists; None otherwise (``given`` is a path, or nothing abts knows)."""
    if str(given) in SHORT_NAMES and not Path(given).exists():
        return network_path(str(given))
    return None


def networks_with_sites(scenario: str | Path | None = None) -> list[str]:
    """The names of every wheel network with at least one usable site for the scenario (abts-sites' reading)."""
    needs = needs_of(load_scenario(Path(scenario) if scenario else DEFAULT_FOREIGN_SCENARIO))
    names = []
    for path in every_network():
        try:
            sites = foreign_sites(path, needs)
        except NetworkError:
            continue
        if any(not usable(site, needs) for site in sites):
            names.append(network_name(path))
    return names
