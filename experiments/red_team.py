"""Bad input, tried as a careless user would: every case must be refused with one line
naming what to change (exit 2), or stopped with where it happened (exit 3), never run
silently, never end in a traceback, never delete a file sphjax did not write.

    python experiments/red_team.py            # every case, each in its own process
    python experiments/red_team.py --fast     # without the cases that run a simulation
    python experiments/red_team.py --fuzz N   # N generated inputs instead (fuzz.py)

Each case runs the real command line in a fresh process (or, for the Python API, a short
script) inside a directory that holds foreign files (a user's ``thesis.tmp``,
``snapshots/mine.h5``, ``notes.txt``); what is there before and after is compared. Writes
``results/bad_inputs.json``: case, exit code, the message, whether a traceback was printed,
files lost, and the verdict. With ``--fuzz N``, N generated inputs (``fuzz.py``) are
judged instead and their counts written to the block ``fuzzer`` of the same file (the
cases' rows kept): inputs, traceback, silent, user_files_changed, unbounded, and every
input that was not ok under ``fuzzer_cases``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import textwrap
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
FOREIGN = ("thesis.tmp", "notes.txt", "snapshots/mine.h5")
GOOD_TOML = "good.toml"  # a valid quick vessel scene, written into every case directory


@dataclass(frozen=True)
class Case:
    """One bad input: a command line (``{dir}`` is the case directory, ``{toml}`` a scene
    file edited by ``toml``: (old line, new line) pairs, or None to drop a table), or a
    Python snippet; the exit code it must give and words its message must contain."""

    name: str
    argv: tuple[str, ...] = ()
    rc: int = 2
    words: str = ""
    toml: tuple = ()
    python: str = ""
    targets: dict | None = None
    runs: bool = False  # simulates before it is stopped (slower)


def _targets(**series) -> dict:
    return {"series": [series], "fit": {"K_ad": 9e9}, "scene": {"dx": 2e-6}}


OUT = ("--out", "{dir}/run")


def _edited(name: str, words: str, old: str, new: str | None) -> Case:
    """A run of the scene file with its line ``old`` made ``new`` (None: its table dropped)."""
    return Case(name, ("run", "--config", "{toml}", *OUT), words=words, toml=((old, new),))


CASES = (
    Case("re zero", ("run", "vessel", "--re", "0"), words="--re"),
    Case("re nan", ("run", "vessel", "--re", "nan"), words="--re"),
    Case("re negative", ("run", "vessel", "--re", "-1"), words="--re"),
    Case(
        "the paper's dt above the acoustic limit",
        ("run", "vessel", "--dt", "5e-7", *OUT),
        words="dt <=",
    ),
    Case("t-end zero", ("run", "vessel", "--t-end", "0"), words="--t-end"),
    Case("t-end negative", ("run", "vessel", "--t-end", "-0.001"), words="--t-end"),
    Case("t-end nan", ("run", "vessel", "--t-end", "nan"), words="--t-end"),
    Case("t-end inf", ("run", "vessel", "--t-end", "inf"), words="--t-end"),
    Case("every negative", ("run", "vessel", "--every", "-1"), words="--every"),
    Case("resolution zero", ("run", "poiseuille", "--resolution", "0"), words="--resolution"),
    Case("seed not whole", ("run", "vessel", "--seed", "1.5"), words="--seed"),
    Case("tau-act negative", ("run", "vessel", "--tau-act", "-0.01"), words="--tau-act"),
    Case("tau-act on couette", ("run", "couette", "--tau-act", "0.01", *OUT), words="--tau"),
    Case("stenosis of 1", ("run", "vessel", "--stenosis", "1"), words="--stenosis"),
    Case(
        "stenosis throat under 4 particles",
        ("run", "vessel", "--quick", "--stenosis", "0.7", *OUT),
        words="severity <=",
    ),
    Case("stenosis on couette", ("run", "couette", "--stenosis", "0.3", *OUT), words="--sten"),
    Case(
        "eccentricity beyond 1",
        ("run", "vessel", "--stenosis", "0.5", "--eccentricity", "2"),
        words="--eccentricity",
    ),
    Case(
        "eccentricity without a stenosis",
        ("run", "vessel", "--quick", "--eccentricity", "1", *OUT),
        words="--stenosis",
    ),
    Case("re on poiseuille", ("run", "poiseuille", "--re", "0.02", *OUT), words="--re"),
    Case("dx on couette", ("run", "couette", "--dx", "1e-6", *OUT), words="--dx"),
    Case("resolution on vessel", ("run", "vessel", "--resolution", "10", *OUT), words="--res"),
    Case("out is a file", ("run", "vessel", "--quick", "--out", "{dir}/notes.txt"), words="file"),
    Case("out not writable", ("run", "vessel", "--quick", "--out", "/proc/run"), words="writ"),
    Case("out is a foreign folder", ("run", "vessel", "--quick", "--out", "{dir}"), words="not"),
    Case(
        "restart and overwrite",
        ("run", "vessel", "--quick", "--restart", "--overwrite", *OUT),
        words="pick one",
    ),
    Case(
        "config and a scene option",
        ("run", "--config", "{toml}", "--re", "0.02", *OUT),
        words="--re",
    ),
    _edited("toml dx a string", "dx", "dx = 2e-06", 'dx = "2e-06"'),
    _edited("toml K_ad a word", "K_ad", "K_ad = 9000000000.0", 'K_ad = "high"'),
    _edited("toml seed not whole", "seed", "seed = 0", "seed = 1.5"),
    _edited(
        "toml injury of three",
        "injury",
        "injury = [4e-05, 3e-05]",
        "injury = [4e-05, 3e-05, 1e-05]",
    ),
    _edited("toml wall layers 4.5", "wall_layers", "wall_layers = 4", "wall_layers = 4.5"),
    _edited("toml correction no", "correction", "correction = true", 'correction = "no"'),
    _edited("toml reserve columns -2", "reserve", "reserve_columns = 3", "reserve_columns = -2"),
    _edited("toml without params", "params", "[params]", None),
    _edited("toml t_end zero", "t_end", "t_end = 0.001", "t_end = 0.0"),
    Case(
        "validate json not writable",
        ("validate", "poiseuille", "--json", "/proc/v.json"),
        words="writ",
    ),
    Case("sweep re nan", ("sweep", "vessel", "--re", "nan"), words="--re"),
    Case(
        "sweep fraction 1.5",
        ("sweep", "vessel", "--re", "0.01", "--platelet-fraction", "1.5"),
        words="--platelet-fraction",
    ),
    Case(
        "sweep into a foreign folder",
        ("sweep", "vessel", "--re", "0.01", "--quick", "--out", "{dir}"),
        words="not",
    ),
    Case("fit targets missing", ("fit", "--targets", "{dir}/none.json"), words="--targets"),
    Case(
        "fit series without re",
        ("fit", "--targets", "{targets}"),
        words="series 0",
        targets={"series": [{"times": [1e-3], "heights": [1e-6]}], "fit": {"K_ad": 9e9}},
    ),
    Case(
        "fit empty times",
        ("fit", "--targets", "{targets}"),
        words="non-empty",
        targets=_targets(re=0.01, times=[], heights=[]),
    ),
    Case(
        "fit nan height",
        ("fit", "--targets", "{targets}"),
        words="height",
        targets=_targets(re=0.01, times=[1e-3], heights=[float("nan")]),
    ),
    Case(
        "fit nan start",
        ("fit", "--targets", "{targets}"),
        words="K_ad",
        targets={**_targets(re=0.01, times=[1e-3], heights=[1e-6]), "fit": {"K_ad": "nan"}},
    ),
    Case("api scene a string", python="sphjax.simulate('vessel', 0.01)", words="Scene"),
    Case(
        "api params a dict", python="sphjax.simulate(S, 0.01, params={'K_ad': 1.0})", words="Params"
    ),
    Case(
        "api d_ad beyond the list",
        python="sphjax.simulate(S, 0.01, params=P._replace(d_ad=1e-3))",
        words="list",
    ),
    Case(
        "api K_ad negative",
        python="sphjax.simulate(S, 0.01, params=P._replace(K_ad=-1.0))",
        words="K_ad",
    ),
    Case(
        "api inlet 100x",
        python="sphjax.simulate(S, 0.01, params=P._replace(inlet_velocity=100 * P.inlet_velocity))",
        words="speed",
    ),
    Case("api t_end zero", python="sphjax.simulate(S, 0.0)", words="t_end"),
    Case("api every negative", python="sphjax.simulate(S, 0.01, every=-1.0)", words="every"),
    Case("t-end of 10^9 steps", ("run", "vessel", "--t-end", "1e3", *OUT), words="--max-steps"),
    Case(
        "resolution 10^11",
        ("run", "poiseuille", "--resolution", "100000000000", *OUT),
        words="--max-",
    ),
    Case(
        "seeds 10^11",
        ("sweep", "vessel", "--re", "0.01", "--seeds", "100000000000"),
        words="--max-members",
    ),
    Case("dt beyond t-end", ("run", "vessel", "--t-end", "1e-7", *OUT), words="one time step"),
    Case(
        "tau-act without platelets",
        ("run", "vessel", "--no-platelets", "--tau-act", "0.01", *OUT),
        words="tau_act",
    ),
    Case(
        "process-id without distributed",
        ("sweep", "vessel", "--re", "0.01", "--process-id", "1"),
        words="--distributed",
    ),
    Case("re twice", ("sweep", "vessel", "--re", "0.01", "0.01"), words="twice"),
    Case("animate a user's file", ("animate", "{dir}/notes.txt"), words="trajectory"),
    Case(
        "validate json a user's file",
        ("validate", "poiseuille", "--json", "{dir}/notes.txt", "--overwrite"),
        words="not written by sphjax",
    ),
    Case(
        "fit out a user's file",
        ("fit", "--targets", "{targets}", "--out", "{dir}/notes.txt", "--overwrite"),
        words="not written by sphjax",
        targets=_targets(re=0.01, times=[1e-3], heights=[1e-6]),
    ),
    Case(
        "fit lr for cma",
        ("fit", "--targets", "{targets}", "--optimizer", "cma", "--lr", "0.1"),
        words="--lr",
        targets=_targets(re=0.01, times=[1e-3], heights=[1e-6]),
    ),
    Case(
        "fit times unsorted",
        ("fit", "--targets", "{targets}"),
        words="strictly increasing",
        targets=_targets(re=0.01, times=[2e-3, 1e-3], heights=[1e-6, 2e-6]),
    ),
    Case("api re a string", python="sphjax.scenes.vessel(re='0.03')", words="re must be"),
    Case(
        "api restart and overwrite",
        python="sphjax.simulate(S, 0.01, out='run', restart=True, overwrite=True)",
        words="pick one",
    ),
    Case("api unknown option", python="sphjax.scenes.poiseuille(10, sknn=1.0)", words="sknn"),
    Case(
        "re 1 loses the vessel",
        ("run", "vessel", "--quick", "--re", "1", *OUT),
        rc=3,
        words="Re",
        runs=True,
    ),
)

API = textwrap.dedent(
    """
    import sys
    import sphjax
    from sphjax.scene import SceneError
    S = sphjax.scenes.vessel(dx=2e-6, dt=None)
    P = S.params
    try:
        {code}
    except SceneError as err:
        print(f"sphjax: {{err}}", file=sys.stderr)
        sys.exit(2)
    """
)


def files(d: Path) -> set[str]:
    return {str(p.relative_to(d)) for p in d.rglob("*") if p.is_file()}


def prepare(d: Path, case: Case) -> dict:
    """The case directory: foreign files, a scene file edited for the case, targets."""
    from sphjax import scenes
    from sphjax.running import config

    for name in FOREIGN:
        (d / name).parent.mkdir(parents=True, exist_ok=True)
        (d / name).write_text("a user's file\n")
    text = config.dumps(scenes.vessel(dx=2e-6, dt=None), run={"t_end": 1e-3})
    for old, new in case.toml:
        if new is None:  # drop the table: its header and lines up to the next blank line
            head = text.index(old)
            text = text[:head] + text[text.index("\n\n", head) + 2 :]
        else:
            text = text.replace(old, new)
    (d / GOOD_TOML).write_text(text)
    if case.targets is not None:
        (d / "targets.json").write_text(json.dumps(case.targets))
    return {"dir": str(d), "toml": str(d / GOOD_TOML), "targets": str(d / "targets.json")}


def run_case(case: Case, timeout: float = 900) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        where = prepare(d, case)
        before = files(d)
        if case.python:
            cmd = [sys.executable, "-c", API.format(code=case.python)]
        else:
            cmd = [sys.executable, "-m", "sphjax.cli", *(a.format(**where) for a in case.argv)]
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=d)
        lost = sorted(before - files(d))
    err = done.stderr.strip().splitlines()
    message = err[-1] if err else ""
    traceback = "Traceback (most recent call last)" in done.stderr
    ok = done.returncode == case.rc and case.words in message and not traceback and not lost
    return {
        "case": case.name,
        "command": list(case.argv) or case.python,
        "rc": done.returncode,
        "expected_rc": case.rc,
        "message": message,
        "traceback": traceback,
        "lost": lost,
        "ok": ok,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--fast", action="store_true", help="skip the cases that simulate")
    ap.add_argument("--out", default=str(ROOT / "results" / "bad_inputs.json"))
    ap.add_argument("--fuzz", type=int, default=None, help="judge N generated inputs instead")
    ap.add_argument("--seed", type=int, default=0, help="the generator's seed (--fuzz)")
    args = ap.parse_args()
    if args.fuzz is not None:
        return fuzzed(args.fuzz, args.seed, Path(args.out))
    rows = []
    for case in CASES:
        if args.fast and case.runs:
            continue
        row = run_case(case)
        rows.append(row)
        print(f"{'ok ' if row['ok'] else 'BAD'} rc {row['rc']}  {case.name}: {row['message']}")
    summary = {
        "cases": len(rows),
        "ok": sum(r["ok"] for r in rows),
        "silent": sum(r["rc"] == 0 for r in rows),
        "traceback": sum(r["traceback"] for r in rows),
        "lost": sum(bool(r["lost"]) for r in rows),
    }
    print(json.dumps(summary))
    kept = json.loads(Path(args.out).read_text()) if Path(args.out).exists() else {}
    record = {**kept, "summary": summary, "rows": rows}
    Path(args.out).write_text(json.dumps(record, indent=1) + "\n")


def fuzzed(n: int, seed: int, out: Path) -> None:
    """Judge ``n`` generated inputs (``fuzz.run``) and write their counts to ``out``'s
    block ``fuzzer``, the other blocks kept."""
    import time

    import fuzz

    start = time.perf_counter()
    counts, bad = fuzz.run(n, seed=seed)
    block = {"inputs": counts["inputs"], **{k: counts[k] for k in fuzz.OUTCOMES}}
    block.update(ok=counts["ok"], seed=seed, bound_s=fuzz.BOUND)
    block["wall_s"] = round(time.perf_counter() - start, 1)
    print(json.dumps(block))
    kept = json.loads(out.read_text()) if out.exists() else {}
    record = {**kept, "fuzzer": block, "fuzzer_cases": bad}
    out.write_text(json.dumps(record, indent=1) + "\n")


if __name__ == "__main__":
    main()
