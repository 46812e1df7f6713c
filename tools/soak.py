"""Soak benchmark: one long abts-eval campaign, its resident memory sampled over time.

    python tools/soak.py                       # 20 000 cases, --workers 2, idm and pretrained+shield
    python tools/soak.py --cases 2000 --json out/soak.json   # a short one; the figures as JSON too

It runs the real command (``abts-eval --episodes N --workers W``) under a pseudo-terminal, so that its
progress bar reports how many cases are done, and samples the resident set size (VmRSS, /proc) of
abts-eval and of each of its worker processes every ``--every`` seconds.  It prints the curve, one row
per ``--rows``-th of the campaign, and the growth of the total after the first 1 000 cases, against
the 50 MB target.  A benchmark, not a test: it prints figures and sets no exit status on them.
"""

from __future__ import annotations

import argparse
import fcntl
import json
import os
import pty
import re
import struct
import subprocess
import sys
import tempfile
import termios
import threading
import time
from pathlib import Path

from abts import atomic

ROOT = Path(__file__).resolve().parent.parent
TARGET_GROWTH_MB = 50.0
WARM_CASES = 1000
_DONE = re.compile(rb"(\d+)/(\d+) \[")


def rss_mb(pid: int) -> float | None:
    """VmRSS of ``pid`` in MB, or None once it has ended."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except (FileNotFoundError, ProcessLookupError):
        return None
    return None


def children(pid: int) -> list[int]:
    """Every descendant of ``pid`` (its pool's workers and their helpers), from /proc."""
    parent_of = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except (FileNotFoundError, ProcessLookupError, IndexError):
                continue
            parent_of[int(entry.name)] = int(fields[1])
    found, frontier = [], [pid]
    while frontier:
        current = frontier.pop()
        kids = [p for p, parent in parent_of.items() if parent == current]
        found += kids
        frontier += kids
    return found


class Progress:
    """The latest case count that abts-eval's progress bar wrote to the pseudo-terminal."""

    def __init__(self, fd: int):
        self.fd, self.done, self.text = fd, 0, b""
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        while True:
            try:
                chunk = os.read(self.fd, 4096)
            except OSError:  # the other end closed
                return
            if not chunk:
                return
            self.text = (self.text + chunk)[-4096:]
            counts = _DONE.findall(self.text)
            if counts:
                self.done = int(counts[-1][0])


def soak(args) -> dict:
    """The campaign's samples and figures; without ``--out`` its outputs go to a temporary folder, removed after."""
    if args.out:
        return _soak(args, Path(args.out))
    with tempfile.TemporaryDirectory(prefix="abts-soak-") as out:
        return _soak(args, Path(out))


def _soak(args, out: Path) -> dict:
    command = [str(Path(sys.executable).with_name("abts-eval")), "--net", args.net, "--episodes", str(args.cases)]
    command += ["--seed", str(args.seed), "--workers", str(args.workers), "--plots", "0", "--out", str(out)]
    for policy in args.policy:
        command += ["--policy", policy]
    leader, follower = pty.openpty()
    fcntl.ioctl(follower, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 160, 0, 0))  # a 0-column bar prints nothing
    process = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=follower)
    os.close(follower)
    progress = Progress(leader)
    start, samples = time.time(), []
    while process.poll() is None:
        main = rss_mb(process.pid)
        workers = [m for m in map(rss_mb, children(process.pid)) if m is not None]
        if main is not None:
            samples.append(
                {"s": round(time.time() - start, 1), "cases": progress.done, "main_mb": main, "workers_mb": sum(workers)}
            )
        time.sleep(args.every)
    if process.returncode != 0:
        raise SystemExit(f"soak: abts-eval failed with exit {process.returncode}: {' '.join(command)}")
    summary = json.loads((out / "summary.json").read_text())
    return {"command": command, "samples": samples, "cases_per_s": summary["cases_per_s"], **growth(samples)}


def growth(samples: list[dict]) -> dict:
    """The total's growth from the first sample at ≥ 1 000 cases to its largest afterwards (MB)."""
    warm = [s for s in samples if s["cases"] >= WARM_CASES and s["workers_mb"] > 0]
    if not warm:
        return {"growth_mb": None, "warm_total_mb": None, "peak_total_mb": None}
    totals = [s["main_mb"] + s["workers_mb"] for s in warm]
    return {
        "warm_total_mb": round(totals[0], 1),
        "peak_total_mb": round(max(totals), 1),
        "growth_mb": round(max(totals) - totals[0], 1),
    }


def _row(sample: dict) -> str:
    total = sample["main_mb"] + sample["workers_mb"]
    return f"{sample['cases']:>7} {sample['s']:>7.0f} {sample['main_mb']:>13.1f} {sample['workers_mb']:>11.1f} {total:>9.1f}"


def print_curve(result: dict, rows: int, cases: int) -> None:
    print(f"{'cases':>7} {'time s':>7} {'abts-eval MB':>13} {'workers MB':>11} {'total MB':>9}")
    marks, shown = [cases * i // rows for i in range(rows + 1)], set()
    for sample in result["samples"]:
        mark = max((m for m in marks if sample["cases"] >= m), default=0)
        if mark not in shown:
            shown.add(mark)
            print(_row(sample))
    print(_row(result["samples"][-1]))
    if result["growth_mb"] is None:
        print(f"growth after the first {WARM_CASES} cases: no sample (too short a campaign)")
        return
    verdict = "within" if result["growth_mb"] < TARGET_GROWTH_MB else "OVER"
    print(
        f"growth after the first {WARM_CASES} cases: {result['growth_mb']:.1f} MB ({result['warm_total_mb']:.1f} → "
        f"peak {result['peak_total_mb']:.1f} MB), {verdict} the {TARGET_GROWTH_MB:.0f} MB target; "
        f"{result['cases_per_s']} cases/s"
    )


def get_options(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cases", type=int, default=20_000)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--net", default=str(ROOT / "sumo_nets" / "intersection.net.xml"))
    parser.add_argument("--policy", action="append", default=None, help="default: idm and pretrained+shield")
    parser.add_argument("--seed", type=int, default=11)
    parser.add_argument("--every", type=float, default=2.0, help="seconds between samples")
    parser.add_argument("--rows", type=int, default=20, help="rows of the printed curve")
    parser.add_argument("--out", help="abts-eval's output folder (default: a new temporary one)")
    parser.add_argument("--json", type=Path, help="also write the figures and every sample here, as JSON")
    args = parser.parse_args(argv)
    args.policy = args.policy or ["idm", "pretrained+shield"]
    return args


def main(argv=None) -> int:
    args = get_options(argv)
    result = soak(args)
    print_curve(result, args.rows, args.cases)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        atomic.write_text(args.json, json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
