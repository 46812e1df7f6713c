"""Euro NCAP's protocols in abts-eval: the networks their tests play on, a run per network, and the points.

``--protocol`` names tests that may play on several of abts's networks (:func:`protocol_networks`);
:func:`run_networks` runs abts-eval once per network and merges the points.  :func:`ncap_points` scores the v4.3.1
and v4.5.1 grids by :mod:`abts.evaluate.ncap`; :func:`ncap2026_points` has Euro NCAP's calculator score the 2026
tests (:mod:`abts.evaluate.workbook2026`).
"""

from __future__ import annotations

import json
from pathlib import Path

from abts import atomic
from abts.envs.protocols import ALL_PROTOCOLS, PROTOCOLS_2026, protocol_of


def protocol_networks(protocols: list[str]) -> dict[str, list[str]]:
    """The networks the --protocol tests play on, each with its tests, in the order given."""
    groups: dict[str, list[str]] = {}
    for name in dict.fromkeys(protocols):
        groups.setdefault(f"sumo_nets/{protocol_of(name).network}.net.xml", []).append(name)
    return groups


def _without(argv, names: tuple[str, ...]) -> list[str]:
    """``argv`` without the options ``names`` (``--name VALUE`` or ``--name=VALUE``)."""
    kept, skip = [], False
    for token in argv:
        if skip:
            skip = False
        elif token in names:
            skip = True
        elif not any(token.startswith(f"{name}=") for name in names):
            kept.append(token)
    return kept


def run_networks(argv, options, run, out: Path) -> int:
    """--protocol tests on several networks: one abts-eval ``run`` per network into ``out/<network>/`` (its own
    episodes.csv, summary.json, compare.md, plots), then the Euro NCAP points of all of them in ``out/summary.json``
    and ``out/compare.md`` (the 2026 tests scored once, by the calculator, over every network's episodes)."""
    from abts.evaluate.runner import safe_name

    common = _without(argv, ("--protocol", "--out"))
    parts = {}
    for net, names in protocol_networks(options.protocol).items():
        stem = safe_name(Path(net).name.removesuffix(".net.xml"), fallback="net")
        print(f"## {', '.join(names)} on {net} → {out / stem}")
        args = [*common, *(t for name in names for t in ("--protocol", name)), "--net", net, "--out", str(out / stem)]
        code = run(args, score_2026=False)
        if code:
            return code
        parts[stem] = (net, names, json.loads((out / stem / "summary.json").read_text(encoding="utf-8")))
    report = {
        "runs": {
            stem: {"net": net, "protocols": names, "summary": f"{stem}/summary.json", **_judged(summary)}
            for stem, (net, names, summary) in parts.items()
        },
        "command": ["abts-eval", *argv],
    }
    labels = list(next(iter(parts.values()))[2]["policies"])
    runs = "".join(f"- {', '.join(names)}: `{stem}/` ({net})\n" for stem, (net, names, _) in parts.items())
    compare = f"# Euro NCAP points over {len(parts)} networks\n\n{runs}\n"
    older = {stem: part for stem, part in parts.items() if "ncap" in part[2]}
    if older:
        from abts.evaluate import ncap

        report["ncap"] = _merged_points(older, labels)
        compare += ncap.score_table(report["ncap"]["policies"], labels)
    rows = [row for stem in parts for row in _episode_rows(out / stem / "episodes.csv")]
    points_2026 = ncap2026_points(out, options.protocol, rows, labels, options)
    if points_2026:
        from abts.evaluate import workbook2026

        report["ncap2026"] = points_2026
        compare += ("\n" if older else "") + workbook2026.compare_section(points_2026, labels)
    atomic.write_text(out / "summary.json", json.dumps(report, indent=2) + "\n")
    atomic.write_text(out / "compare.md", compare)
    print("\n" + compare, end="")
    return 0


def _judged(summary: dict) -> dict:
    """How a network's run saw and judged (its summary's ``sensor`` and ``collision_at``)."""
    return {key: summary.get(key) for key in ("sensor", "collision_at")}


def _merged_points(parts: dict, labels: list[str]) -> dict:
    """The v4.3.1 / v4.5.1 points of several networks' runs, per policy and in total."""
    from abts.evaluate import ncap

    merged = {}
    for label in labels:
        protocols = {k: v for _, _, part in parts.values() for k, v in part["ncap"]["policies"][label]["protocols"].items()}
        merged[label] = {
            "protocols": protocols,
            "total": round(sum(p["points"] for p in protocols.values()), 4),
            "max_points": sum(p["max_points"] for p in protocols.values()),
        }
    tests = [ALL_PROTOCOLS[n].test for _, names, _ in parts.values() for n in names if n in ALL_PROTOCOLS]
    return {"policies": merged, "scoring": ncap.scoring_sources(tests)}


def _episode_rows(path: Path) -> list[dict]:
    """An episodes.csv's rows (values as text; empty cells empty)."""
    import csv

    with open(path, newline="", encoding="utf-8") as handle:
        return list(csv.DictReader(handle))


def ncap_points(options, rows, labels) -> dict | None:
    """With --protocol: every policy's Euro NCAP points per protocol and in total, and what they rest on
    (:mod:`abts.evaluate.ncap`); None otherwise."""
    grids = {name: grid for name, grid in getattr(options, "protocol_grids", {}).items() if name not in PROTOCOLS_2026}
    if not grids:
        return None
    from abts.evaluate import ncap

    return {
        "policies": ncap.score(rows, grids, labels),
        "scoring": ncap.scoring_sources(test for test, _ in grids.values()),
    }


def ncap2026_points(out: Path, protocols, rows, labels, options) -> dict | None:
    """With Euro NCAP 2026 tests among the protocols: every policy's workbook in ``OUT/euro-ncap-2026/``, scored by
    Euro NCAP's calculator (:mod:`abts.evaluate.workbook2026`); None otherwise."""
    names = [name for name in protocols or () if name in PROTOCOLS_2026]
    if not names:
        return None
    from abts.evaluate import workbook2026
    from abts.evaluate.runner import safe_name

    folder = out / "euro-ncap-2026"
    workbook2026.clear(folder)
    policies = {}
    for label in labels:
        mine = {row["case"]: row for row in rows if row["policy"] == label}
        workbook = folder / f"{safe_name(label, fallback='policy')}.xlsx"
        entry = workbook2026.score_policy(mine, names, workbook, options.sumo_seed)
        entry["workbook"], entry["report"] = (str(Path(entry[k]).relative_to(out)) for k in ("workbook", "report"))
        policies[label] = entry
    return {
        "calculator": f"euroncap-rating-2026 {workbook2026.version()}",
        "sensor": options.sensor,
        "collision_at": options.collision_at,
        "protocols": names,
        "not_played": workbook2026.NOT_PLAYED,
        "partly_played": workbook2026.PARTLY_PLAYED,
        "verification_seed": options.sumo_seed,
        "policies": policies,
    }
