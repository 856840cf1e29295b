"""Golden outputs: what the toolkit writes, recorded before a refactor and compared after it.

A refactor must not change behaviour, bit for bit. This script flies a fixed set of jobs through the
installed ``ast-toolkit`` command only (so it runs unchanged across any reorganisation of the
package) and fingerprints every file they write::

    python tests/golden.py record OUT      # fly the jobs into OUT/, write OUT/golden.json
    python tests/golden.py diff A B        # compare two recordings; exit 1 when they differ

The jobs:

* the main job on the default scenario (``ast-toolkit run``, its whole budget) and its report;
* ``compare`` of every registered attacker, 2 seeds, a small budget, on a short approach;
* an RL run (``ramp_kl``) and a Ray run (``--backend ray``) on the short approach;
* ``bench mutants`` on three entries of the mutation benchmark (the control and two mutants).

What is fingerprinted: every file under OUT/ by its SHA-256, except what records wall-clock time or
the machine (``timing.json``; in ``run.json`` the ``timing`` and ``versions`` keys), which is
compared after those keys are dropped, and the inputs (``OUT/scenarios/``, a copy of the checkout's
``scenarios/``). Each job runs from OUT/ with relative paths, so the paths written into files are
the same in every recording, from any checkout.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

#: A short approach (200 ft, about 15 s to touchdown) keeps the attacker sweep quick.
SHORT_TOML = 'name = "short"\n[aircraft]\nh_agl_ft = 200.0\n[campaign]\nbackend = "serial"\n'
ROOT = Path(__file__).resolve().parents[1]
#: Files whose content is wall-clock time: fingerprinted as absent.
VOLATILE_FILES = {"timing.json"}
#: run.json keys that record wall-clock time or the installed versions.
VOLATILE_RUN_KEYS = ("timing", "versions")


def _command() -> list[str]:
    return [str(Path(sys.executable).with_name("ast-toolkit"))]


def _agents() -> list[str]:
    from ast_toolkit.agents import AGENTS

    return sorted(AGENTS)


def _jobs(short: str) -> list[list[str]]:
    agents = ",".join(a for a in _agents() if a != "portfolio")
    return [
        ["run", "scenarios/a320_landing.toml", "--out", "main", "--workers", "2"],
        ["report", "main", "--out", "main-report"],
        ["compare", short, "--agents", agents, "--seeds", "2", "--budget", "8", "--workers", "1",
         "--out", "compare"],
        ["run", short, "--agent", "portfolio", "--budget", "16", "--out", "portfolio"],
        ["run", short, "--agent", "ramp_kl", "--budget", "3", "--out", "rl"],
        ["run", short, "--agent", "cmaes", "--budget", "12", "--backend", "ray", "--workers", "2", "--out", "ray"],
        ["bench", "mutants", "--agents", "cmaes", "--budget", "12", "--only", "control,mon_kp,mon_rate_limit",
         "--manifest", "scenarios/benchmarks/mutants.toml", "--runs", "mutants",
         "--out", "mutants"],
    ]


def _fingerprint(path: Path) -> str:
    if path.name == "run.json":
        info = json.loads(path.read_text())
        for key in VOLATILE_RUN_KEYS:
            info.pop(key, None)
        return hashlib.sha256(json.dumps(info, sort_keys=True).encode()).hexdigest()
    return hashlib.sha256(path.read_bytes()).hexdigest()


def record(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=False)
    shutil.copytree(ROOT / "scenarios", out / "scenarios")
    (out / "short.toml").write_text(SHORT_TOML)
    # Ray runs with token authentication: one token for the recording's local instance.
    env = {**os.environ, "COLUMNS": "120", "RAY_AUTH_TOKEN": os.environ.get("RAY_AUTH_TOKEN", "golden-" + "0" * 56)}
    for job in _jobs("short.toml"):
        print("golden:", " ".join(job), flush=True)
        subprocess.run(_command() + job, cwd=out, check=True, env=env, stdout=subprocess.DEVNULL)
    prints = {p.relative_to(out).as_posix(): _fingerprint(p) for p in sorted(out.rglob("*"))
              if p.is_file() and p.name not in VOLATILE_FILES and p.name != "golden.json"
              and p.relative_to(out).parts[0] != "scenarios"}
    (out / "golden.json").write_text(json.dumps(prints, indent=1, sort_keys=True) + "\n")
    print(f"golden: {len(prints)} files fingerprinted in {out / 'golden.json'}")


def diff(a: Path, b: Path) -> int:
    pa, pb = (json.loads((d / "golden.json").read_text()) for d in (a, b))
    only_a, only_b = sorted(set(pa) - set(pb)), sorted(set(pb) - set(pa))
    changed = sorted(k for k in set(pa) & set(pb) if pa[k] != pb[k])
    for name, items in (("only in " + str(a), only_a), ("only in " + str(b), only_b), ("differ", changed)):
        for item in items:
            print(f"{name}: {item}")
    same = not (only_a or only_b or changed)
    print(f"golden: {len(pa)} and {len(pb)} files; " + ("identical" if same else
          f"{len(changed)} differ, {len(only_a)} + {len(only_b)} only on one side"))
    return 0 if same else 1


def main(argv: list[str]) -> int:
    if len(argv) == 2 and argv[0] == "record":
        record(Path(argv[1]).resolve())
        return 0
    if len(argv) == 3 and argv[0] == "diff":
        return diff(Path(argv[1]), Path(argv[2]))
    print(__doc__, file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
