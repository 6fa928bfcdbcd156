"""Start-up time: ``import sphjax``, ``sphjax --help`` and the first use of the solver.

    python experiments/startup.py [--repeats 5]

Each command runs in a fresh process, ``--repeats`` times; the fastest wall time is kept
(the others measure the machine's load). ``import sphjax`` and ``sphjax --help`` import
no JAX (the package's names load on first use); ``sphjax.build`` is the first name that
needs the solver, so its time is that of importing JAX, jax-md excluded, and sphjax's
modules. Writes results/startup.json.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import time

from common import ROOT

COMMANDS = {
    "import sphjax": [sys.executable, "-c", "import sphjax"],
    "sphjax --help": [shutil.which("sphjax") or "sphjax", "--help"],
    "sphjax run --help": [shutil.which("sphjax") or "sphjax", "run", "--help"],
    "import sphjax; sphjax.build": [sys.executable, "-c", "import sphjax; sphjax.build"],
    "import jax": [sys.executable, "-c", "import jax"],
}


def fastest(command: list[str], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        subprocess.run(command, check=True, capture_output=True)
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    seconds = {name: round(fastest(cmd, args.repeats), 3) for name, cmd in COMMANDS.items()}
    for name, s in seconds.items():
        print(f"{name:32s} {s:7.3f} s")
    out = {"repeats": args.repeats, "fastest_wall_s": seconds, "python": sys.version.split()[0]}
    (ROOT / "results" / "startup.json").write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
