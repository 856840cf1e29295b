"""Which arm of the portfolio, and which of its ways of asking, flew each campaign's first trip.

    python reports/benchmarks/mutants/first_trip_sources.py RUNS [RUNS ...]

RUNS is a folder of ``bench mutants`` or ``bench mechanisms`` run folders
(RUNS/<entry>/portfolio/seed-<s>/). For each campaign: the episodes to the first monitor trip (as `bench mutants` counts them), the arm
(the candidate's group) and how the generation was asked: ``own`` (the arm's attacker), ``corners``
(its box's corners) or ``cover`` (Sobol'/Halton points after a flat generation), read from the
generation's metrics. Then the counts per arm and way. Reads the run folders only.
"""

from __future__ import annotations

import csv
import json
import sys
from collections import Counter
from pathlib import Path


def sources(run: Path) -> tuple[int, str, str] | None:
    """(episodes to the first trip, arm, way) of the run's first trip; None without one (yet)."""
    if not (run / "episodes.csv").exists():
        return None
    episodes = list(csv.DictReader((run / "episodes.csv").open()))
    first = next((r for r in episodes if r["monitor_trip_s"]), None)
    if first is None:
        return None
    generations = {int(g["generation"]): json.loads(g["metrics"] or "{}")
                   for g in csv.DictReader((run / "generations.csv").open())}
    metrics = generations.get(int(first["generation"]), {})
    way = "corners" if any(k.endswith("corners_best_fitness") for k in metrics) else \
        "cover" if any(k.endswith("cover_best_fitness") for k in metrics) else "own"
    candidate = None
    with (run / "candidates.jsonl").open() as f:
        for line in f:
            c = json.loads(line)
            if c["episode"] == int(first["episode"]):
                candidate = c
                break
    policy = (candidate or {}).get("policy", {})
    kind = policy.get("kind", "?")
    arm = f"{kind}" if kind != "waveform" else "waveform (square or pulse)"
    return int(first["episode"]) + 1, arm, way


def main(folders: list[str]) -> None:
    counts: Counter[tuple[str, str]] = Counter()
    print("| campaign | episodes to the 1st trip | arm's policy | asked as |")
    print("|---|---|---|---|")
    for root in folders:
        for run in sorted(Path(root).glob("*/portfolio/seed-*")):
            got = sources(run)
            name = f"{run.parts[-3]} seed {run.name.removeprefix('seed-')}"
            if got is None:
                print(f"| {name} | none | - | - |")
                continue
            episode, arm, way = got
            counts[(arm, way)] += 1
            print(f"| {name} | {episode} | {arm} | {way} |")
    print()
    print("| arm's policy | asked as | first trips |")
    print("|---|---|---|")
    for (arm, way), n in counts.most_common():
        print(f"| {arm} | {way} | {n} |")


if __name__ == "__main__":
    main(sys.argv[1:])
