"""Generated input, as a careless or hostile user would give it: every one must run or be
refused with one line (exit 2), with no traceback, within a bound, and no user's file
changed.

Five families of input (hypothesis strategies): command lines of every verb (options
from pools of good and bad values), TOML scene files and fit target files (a valid one
mutated: keys dropped, values replaced by others of any type, files cut short),
manifests of a run directory (their file lists naming paths in and out of it) and the
Python entry points (scene functions, ``runner.plan``, ``rundir.claim``). Nothing generated
compiles: ``run``, ``sweep``, ``fit`` and ``validate`` get ``--check``; ``ensemble`` and
``animate`` work on tiny run directories made once (``Fixtures``).

Each input runs in this process inside a fresh sandbox: a working directory holding a
user's files, a tiny run of sphjax's and, beside it, a folder ``outside`` of more user
files. ``judge`` tells what happened:

- ``traceback``: an exception other than a refusal escaped, or a traceback was printed;
- ``silent``: an input known to be bad ran (exit 0), or an outcome that is neither a run
  nor a refusal of one non-empty line with exit 2 (another exit status, no message,
  several lines);
- ``user_files_changed``: a user's file changed or went, or a file appeared in ``outside``;
- ``unbounded``: the input took longer than ``BOUND`` seconds (a timer stops it there);
- ``ok``: anything else.

    python experiments/red_team.py --fuzz 5000   # counts into results/bad_inputs.json
"""

from __future__ import annotations

import atexit
import contextlib
import hashlib
import io as text_io
import json
import shutil
import signal
import tempfile
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

from hypothesis import strategies as st

BOUND = 20.0  # s: the most one input may take (nothing it runs compiles)
OUTCOMES = ("traceback", "silent", "user_files_changed", "unbounded")
USER = b"a user's file\n"
USER_FILES = ("notes.txt", "thesis.tmp", "snapshots/mine.h5", "user.json", "run_p/mine.txt")
OUTSIDE = ("precious.txt", "results.json")


@dataclass(frozen=True)
class Input:
    """One generated input: a command line (``argv``) or a Python call (``call``: a name
    of ``CALLS`` and its keyword arguments), ``files`` to write first (relative path:
    text), and whether it is known to be bad (then it must not run)."""

    family: str
    argv: tuple = ()
    call: tuple = ()
    files: tuple = ()
    bad: bool = False


class Fixtures:
    """The tiny run directories every sandbox copies, made once per process: ``run_p``, a
    finished Poiseuille run (3 snapshots), and ``vessel_a``, ``vessel_b``, two vessel runs
    as ``ensemble`` reads them (scene.toml, observables, events, manifest), and the
    scene and target files the mutations start from."""

    _dir: Path | None = None

    @classmethod
    def directory(cls) -> Path:
        if cls._dir is None:
            cls._dir = Path(tempfile.mkdtemp(prefix="sphjax-fuzz-fixtures-"))
            atexit.register(shutil.rmtree, cls._dir, True)
            _make_fixtures(cls._dir)
        return cls._dir


def _make_fixtures(root: Path) -> None:
    from sphjax import scenes
    from sphjax.analysis import fit
    from sphjax.running import config, rundir, runner

    scene = scenes.poiseuille(10)
    with contextlib.redirect_stdout(text_io.StringIO()):
        runner.simulate(scene, 4 * scene.dt, out=root / "run_p", every=2 * scene.dt, progress=False)
    for k, name in enumerate(("vessel_a", "vessel_b")):
        vessel = scenes.vessel(dx=2e-6, dt=None, seed=k)
        d = root / name
        d.mkdir()
        rows = [
            {"t": 1e-3 * i, "step": 10 * i, **{n: 1e-6 * i * (1 + k) for n in _OBSERVED}}
            for i in range(4)
        ]
        (d / "observables.json").write_text(json.dumps(rows))
        (d / "events.json").write_text(json.dumps({"events": [], "rows": []}))
        config.save(d / "scene.toml", vessel, run={"t_end": 3e-3})
        record = {"sphjax": rundir.version(), "kind": "run", "scene": rundir.scene_hash(vessel)}
        files = ["observables.json", "events.json", "scene.toml"]
        (d / rundir.MANIFEST).write_text(json.dumps({**record, "files": files}))
    (root / "scene.toml").write_text(config.dumps(scenes.vessel(dx=2e-6, dt=None)))
    targets = {"series": [{"re": 0.01, "times": [1e-3], "heights": [1e-6]}]}
    targets.update(fit={"K_ad": 9e9}, scene={"dx": 2e-6})
    dt = fit.Targets.from_dict(targets).scene_for(0.01).dt  # its times lie on steps
    targets["series"][0].update(times=[100 * dt, 200 * dt], heights=[1e-6, 2e-6])
    (root / "targets.json").write_text(json.dumps(targets))


_OBSERVED = ("height", "robust_height", "thickness", "footprint", "thrombus", "adhered")


def sandbox() -> Path:
    """A fresh working directory ``work`` (the fixtures and a user's files) beside
    ``outside`` (more user files), in a new temporary folder."""
    root = Path(tempfile.mkdtemp(prefix="sphjax-fuzz-"))
    work = root / "work"
    shutil.copytree(Fixtures.directory(), work, symlinks=True)
    for name in USER_FILES:
        (work / name).parent.mkdir(parents=True, exist_ok=True)
        (work / name).write_bytes(USER)
    (root / "outside").mkdir()
    for name in OUTSIDE:
        (root / "outside" / name).write_bytes(USER)
    (work / "run_p" / "escape").symlink_to(root / "outside" / "precious.txt")
    return work


def _user_files(work: Path) -> dict:
    """The digest of every user file in and beside ``work`` and the names in ``outside``."""
    paths = [work / n for n in USER_FILES] + list((work.parent / "outside").rglob("*"))
    return {
        str(p): hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else None for p in paths
    }


# -- values ---------------------------------------------------------------------------

GOOD_TIME = ("0.003", "0.01", "2e-3")
GOOD_POSITIVE = ("0.01", "0.03", "1", "2e-6")
BAD_NUMBER = ("0", "-1", "nan", "inf", "-inf", "abc", "", "1e400", "0x10", "--", "1,5")
BAD_COUNT = ("0", "-3", "1.5", "x", "", "1e3")
GOOD_COUNT = ("1", "2", "3", "10")
HUGE = ("1e308", "1e30", "1e12", "99999999999", "1e-300", "5e-324")
PATHS = (
    "out/new",
    "out/a.json",
    "out/a.gif",
    "run_p",
    "vessel_a",
    "vessel_b",
    "run_p/trajectory.h5",
    "run_p/observables.json",
    "run_p/snapshots",
)
BAD_PATHS = (
    "notes.txt",
    "user.json",
    "snapshots/mine.h5",
    "../outside/precious.txt",
    "../outside/results.json",
    "/proc/sphjax",
    "run_p/escape",
    "",
)


def _value(good, bad=(), odd=()):
    """(text, known bad) drawn from ``good`` values, ``bad`` ones and ``odd`` ones (that
    may be either), or any text."""
    options = [st.sampled_from(good).map(lambda v: (v, False))]
    if bad:
        options.append(st.sampled_from(bad).map(lambda v: (v, True)))
    if odd:
        options.append(st.sampled_from(odd).map(lambda v: (v, None)))
    options.append(st.text(max_size=12).filter(lambda s: "\0" not in s).map(lambda v: (v, None)))
    return st.one_of(options)


# each pool follows the type the command line declares for its options (``sphjax.cli``)
TIME = _value(GOOD_TIME, BAD_NUMBER, HUGE)  # a positive time: --t-end, --every
NON_NEGATIVE = _value(("0", *GOOD_TIME), [v for v in BAD_NUMBER if v != "0"], HUGE)
POSITIVE = _value(GOOD_POSITIVE, BAD_NUMBER, HUGE)
COUNT = _value(GOOD_COUNT, BAD_COUNT, HUGE)
SEED = _value(("0", "1", "3"), ("-1", "1.5", "x", "4294967296"), HUGE)
SEVERITY = _value(("0", "0.3"), ("1", "1.5", "-0.1", "nan"))
ECCENTRICITY = _value(("0", "1", "-1"), ("2", "-1.5", "nan"))
PATH = _value(PATHS, BAD_PATHS[4:6], BAD_PATHS)
SWITCH = st.just(("", False))

VERBS = {  # each verb's options and their values (a switch takes none)
    "run": {
        "scene": _value(("vessel", "poiseuille", "couette", "taylor-green", "womersley")),
        "--re": POSITIVE,
        "--dx": POSITIVE,
        "--dt": POSITIVE,
        "--t-end": TIME,
        "--every": TIME,
        "--resolution": COUNT,
        "--seed": SEED,
        "--tau-act": NON_NEGATIVE,
        "--stenosis": SEVERITY,
        "--eccentricity": ECCENTRICITY,
        "--pulse-amplitude": NON_NEGATIVE,
        "--pulse-period": NON_NEGATIVE,
        "--set": _value(("K_ad=9e9", "d_ad=1e-6", "smoothing=1e-7"), ("K_ad=x", "nope=1")),
        "--config": _value(("scene.toml",), ("notes.txt", "user.json", "run_p")),
        "--out": PATH,
        "--max-steps": _value(("inf", "1e9"), ("0", "-1")),
        "--max-memory": _value(("inf", "100"), ("0", "nan")),
        "--no-platelets": SWITCH,
        "--paper-rules": SWITCH,
        "--force": SWITCH,
        "--restart": SWITCH,
        "--overwrite": SWITCH,
        "--quick": SWITCH,
    },
    "sweep": {
        "scene": _value(("vessel",), ("poiseuille",)),
        "--re": None,
        "--seeds": COUNT,
        "--t-end": TIME,
        "--every": TIME,
        "--set": _value(("K_ad=9e9", "dx=2e-6"), ("inlet_velocity=1", "K_ad=nan")),
        "--out": PATH,
        "--process-id": SEED,
        "--num-processes": COUNT,
        "--distributed": SWITCH,
        "--overwrite": SWITCH,
        "--quick": SWITCH,
        "--max-members": _value(("inf", "100"), ("0",)),
    },
    "fit": {
        "--targets": _value(("targets.json",), ("notes.txt", "user.json", "missing.json")),
        "--optimizer": _value(("cma", "adam", "lbfgs"), ("sgd",)),
        "--lr": POSITIVE,
        "--iterations": COUNT,
        "--evaluations": COUNT,
        "--levels": COUNT,
        "--out": PATH,
        "--resume": SWITCH,
        "--overwrite": SWITCH,
    },
    "validate": {
        "case": _value(("poiseuille", "couette", "taylor-green", "womersley"), ("stokes",)),
        "--resolution": COUNT,
        "--json": PATH,
        "--png": PATH,
        "--overwrite": SWITCH,
        "--max-steps": _value(("inf", "1e3"), ("0",)),
    },
    "ensemble": {
        "runs": None,
        "--out": PATH,
        "--window": None,
        "--block": COUNT,
        "--overwrite": SWITCH,
    },
    "animate": {
        "source": _value(("run_p", "run_p/trajectory.h5"), ("notes.txt", "vessel_a", "nowhere")),
        "--out": PATH,
        "--fps": POSITIVE,
        "--dpi": _value(("10", "20"), BAD_COUNT, HUGE),
        "--overwrite": SWITCH,
    },
}
RUNS = _value(("vessel_a", "vessel_b"), ("run_p", "notes.txt", "run_p/trajectory.h5"), PATHS)
VERBS["sweep"]["--re"] = st.lists(POSITIVE, min_size=1, max_size=4)
VERBS["ensemble"]["runs"] = st.lists(RUNS, min_size=1, max_size=3)
VERBS["ensemble"]["--window"] = st.lists(NON_NEGATIVE, min_size=1, max_size=4)
POSITIONAL = ("scene", "case", "runs", "source")
REQUIRED = {
    "run": ("scene",),
    "validate": ("case",),
    "ensemble": ("runs",),
    "animate": ("source",),
    "fit": ("--targets",),
    "sweep": ("scene", "--re"),
}
COMPILES = ("run", "sweep", "fit", "validate")  # these get --check: nothing compiles


@st.composite
def command_lines(draw) -> Input:
    """A command line of one verb with some of its options, each with a value."""
    verb = draw(st.sampled_from(sorted(VERBS)))
    options = VERBS[verb]
    chosen = draw(st.lists(st.sampled_from(sorted(options)), unique=True, max_size=6))
    needed = [n for n in REQUIRED.get(verb, ()) if n not in chosen]
    if needed and draw(st.integers(0, 9)):  # mostly given: refusals for it alone are few
        chosen += needed
    argv, bad = [verb], False
    for name in sorted(chosen, key=lambda n: n not in POSITIONAL):
        value = draw(options[name])
        values = value if isinstance(value, list) else [value]
        bad = bad or any(b for _, b in values)
        texts = [text for text, _ in values if text != "" or options[name] is not SWITCH]
        argv += texts if name in POSITIONAL else [name, *texts]
    if verb in COMPILES:
        argv.append("--check")
    if verb == "animate":
        argv.append("--quiet")
    return Input("cli", tuple(argv), bad=bad)


# -- files ----------------------------------------------------------------------------

ANY = st.recursive(
    st.one_of(
        st.none(),
        st.booleans(),
        st.integers(-(2**70), 2**70),
        st.floats(allow_nan=True, allow_infinity=True),
        st.text(max_size=8),
    ),
    lambda inner: st.one_of(
        st.lists(inner, max_size=3), st.dictionaries(st.text(max_size=5), inner, max_size=3)
    ),
    max_leaves=6,
)


@st.composite
def mutated(draw, base: dict, keys: tuple) -> tuple[dict, bool]:
    """``base`` with a few of its values at ``keys`` (paths of nested keys) dropped or
    replaced by any value, and maybe a key it does not know; known bad when, after every
    change, a key it does not know or a number turned into text is still there."""
    data = json.loads(json.dumps(base))
    marks = []  # (path, value) of each change known to be bad
    for _ in range(draw(st.integers(1, 3))):
        path = draw(st.sampled_from(keys))
        table = _table(data, path[:-1])
        if table is None:
            continue
        last = path[-1]
        action = draw(st.sampled_from(("drop", "replace", "string", "unknown")))
        if action == "drop":
            table.pop(last, None)
        elif action == "replace":
            table[last] = draw(ANY)
        elif action == "string" and _number(table.get(last)):
            table[last] = draw(st.text(min_size=1, max_size=6))
            marks.append((path, table[last]))
        elif action == "unknown":
            table[f"{last}_typo"] = 1.0
            marks.append(((*path[:-1], f"{last}_typo"), 1.0))
    bad = any(
        (t := _table(data, p[:-1])) is not None and t.get(p[-1], object()) == v for p, v in marks
    )
    return data, bad


def _number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _table(data, path):
    """The nested table of ``data`` at ``path`` (None where there is none)."""
    for key in path:
        data = data.get(key) if isinstance(data, dict) else None
    return data if isinstance(data, dict) else None


def _keys(table: dict, prefix=()) -> tuple:
    found = []
    for key, value in table.items():
        found.append((*prefix, key))
        if isinstance(value, dict):
            found += _keys(value, (*prefix, key))
    return tuple(found)


@st.composite
def scene_files(draw) -> Input:
    """A scene file: the fixture vessel's, mutated, written as TOML (or cut short)."""
    import tomllib

    from sphjax.running import config

    base = tomllib.loads((Fixtures.directory() / "scene.toml").read_text())
    base["run"] = {"t_end": 3e-3, "every": 1e-3}
    keys = tuple(k for k in _keys(base) if k[0] != "resolved")  # ignored when read
    data, bad = draw(mutated(base, keys))
    text = _toml(config, data)
    if text is None:
        text, bad = json.dumps(data), True  # not TOML at all
    if draw(st.booleans()):  # cut short: maybe still a valid scene (a table less)
        text, bad = text[: draw(st.integers(0, len(text)))], False
    argv = ("run", "--config", "in.toml", "--check", "--out", draw(PATH)[0])
    return Input("toml", argv, files=(("in.toml", text),), bad=bad)


def _toml(config, data: dict) -> str | None:
    """``data`` as TOML text by sphjax's writer, None for a value it cannot write."""
    try:
        return "\n".join(config._toml_lines(data, "")) + "\n"
    except TypeError:
        return None


@st.composite
def target_files(draw) -> Input:
    """A fit target file: the fixture's, mutated (also times reversed or repeated)."""
    base = json.loads((Fixtures.directory() / "targets.json").read_text())
    keys = (("series",), ("fit",), ("fit", "K_ad"), ("scene",), ("scene", "dx"), ("span",))
    data, bad = draw(mutated(base, keys + (("tau",), ("seeds",), ("window",), ("observable",))))
    series = data.get("series")
    if isinstance(series, list) and series and series[0] == base["series"][0]:
        change = draw(st.sampled_from(("none", "reverse", "repeat", "negative", "any")))
        one = series[0]  # the base's series: two heights at two increasing times
        if change == "reverse":
            one["times"], bad = one["times"][::-1], True
        elif change == "repeat":
            one["times"], bad = one["times"][:1] * 2, True
        elif change == "negative":
            one["heights"], bad = [-1e-6, 1e-6], True
        elif change == "any":
            one[draw(st.sampled_from(("re", "times", "heights")))] = draw(ANY)
    text = json.dumps(data)
    if draw(st.booleans()):
        text, bad = text[: draw(st.integers(0, len(text) - 1))], True  # never parses
    argv = ["fit", "--targets", "t.json", "--check"]
    argv += draw(st.sampled_from(([], ["--out", "out/f.json"], ["--out", "user.json"])))
    return Input("targets", tuple(argv), files=(("t.json", text),), bad=bad)


MANIFEST_NAMES = st.one_of(
    st.sampled_from(
        (
            "observables.json",
            "scene.json",
            "snapshots",
            "../outside/precious.txt",
            "../notes.txt",
            ".",
            "..",
            "",
            "/etc/hostname",
            "a/../../x",
            "escape",
            "./scene.json",
            "snapshots/../..",
        )
    ),
    ANY,
)


def _refused_name(name) -> bool:
    """Whether a manifest listing ``name`` must be refused: no plain relative path strictly
    inside its directory (``escape`` is a link out of it)."""
    if not isinstance(name, str):
        return True
    parts = name.split("/")
    return (
        name == "escape" or any(p in ("", ".", "..") for p in parts) or "\\" in name or "\0" in name
    )


@st.composite
def manifests(draw) -> Input:
    """The manifest of the fixture run ``run_p``, its fields and file list replaced, then
    the run replaced (``--overwrite``) or continued (``--restart``), or ``rundir.claim``."""
    from sphjax.running import rundir

    base = {"sphjax": rundir.version(), "kind": "run", "scene": "x", "files": ["scene.json"]}
    data, _ = draw(mutated(base, (("sphjax",), ("kind",), ("scene",), ("files",))))
    names = draw(st.lists(MANIFEST_NAMES, max_size=4))
    outside = any(_refused_name(n) for n in names)
    if isinstance(data.get("files"), list):
        data["files"] = data["files"] + names
    text = json.dumps(data)
    if draw(st.booleans()):
        text, outside = text[: draw(st.integers(0, len(text) - 1))], True  # never parses
    how = draw(st.sampled_from(("--overwrite", "--restart", "claim", "clear")))
    files = ((f"run_p/{rundir.MANIFEST}", text),)
    if how in ("claim", "clear"):
        return Input("manifest", call=(how, {"directory": "run_p"}), files=files, bad=outside)
    argv = ("run", "poiseuille", "--resolution", "10", "--out", "run_p", how, "--check")
    return Input("manifest", argv, files=files, bad=outside)


CALLS = ("vessel", "poiseuille", "couette", "womersley", "plan", "claim", "clear", "targets")
ARGUMENTS = {
    "vessel": (
        "re",
        "dx",
        "dt",
        "length",
        "width",
        "seed",
        "tau_act",
        "stenosis",
        "K_ad",
        "platelet_density",
        "paper_rules",
        "skin",
        "pair_block",
    ),
    "poiseuille": ("resolution", "width", "dt", "skin", "force", "nonsense"),
    "couette": ("resolution", "width", "velocity", "dt"),
    "womersley": ("resolution", "alpha", "amplitude", "period"),
    "plan": ("t_end", "out", "every", "restart", "overwrite", "limits", "members"),
}


@st.composite
def python_calls(draw) -> Input:
    """A call of a scene function or ``runner.plan`` with some arguments of any type."""
    name = draw(st.sampled_from(sorted(ARGUMENTS)))
    chosen = draw(st.lists(st.sampled_from(ARGUMENTS[name]), unique=True, max_size=4))
    values = st.one_of(ANY, st.sampled_from(("0.03", "run_p", "notes.txt", "../outside/x", "a\0b")))
    kwargs = {k: draw(values) for k in chosen}
    bad = "nonsense" in kwargs or any(isinstance(v, str) for k, v in kwargs.items() if k != "out")
    return Input("python", call=(name, kwargs), bad=bad)


FAMILIES = {
    "cli": command_lines(),
    "toml": scene_files(),
    "targets": target_files(),
    "manifest": manifests(),
    "python": python_calls(),
}


# -- running and judging ----------------------------------------------------------------


class Hang(BaseException):
    """Raised by the timer in an input that runs past ``BOUND``."""


def _alarm(signum, frame):
    raise Hang


def _called(name: str, kwargs: dict) -> int:
    """Run the Python entry point ``name``; 0 when it returns, 2 (its message on stderr)
    when it refuses with a SceneError."""
    import sys

    from sphjax import scenes
    from sphjax.cli import one_line
    from sphjax.running import rundir, runner
    from sphjax.scene import SceneError

    try:
        if name in ("claim", "clear"):
            directory = kwargs["directory"]
            if name == "claim":
                rundir.claim(directory, scenes.poiseuille(10), "run", overwrite=True)
            else:
                rundir.clear_run(directory)
        elif name == "plan":
            runner.plan(scenes.poiseuille(10), **{"t_end": 0.01, **kwargs})
        else:
            getattr(scenes, name)(**kwargs)
    except SceneError as err:
        print(one_line(err), file=sys.stderr)
        return 2
    return 0


def attempt(case: Input, work: Path) -> dict:
    """Run ``case`` in the sandbox ``work``; its exit status, stderr, what escaped, time."""
    import os

    from sphjax import cli

    for name, text in case.files:
        (work / name).parent.mkdir(parents=True, exist_ok=True)
        (work / name).write_text(text)
    err, escaped, rc = text_io.StringIO(), None, None
    here = os.getcwd()
    previous = signal.signal(signal.SIGALRM, _alarm)
    signal.setitimer(signal.ITIMER_REAL, BOUND)
    start = time.perf_counter()
    try:
        os.chdir(work)
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(text_io.StringIO()):
            rc = cli.main(list(case.argv)) if case.argv else _called(*case.call)
    except SystemExit as stop:
        rc = stop.code
    except Hang:
        escaped = "hang"
    except BaseException as exc:  # noqa: BLE001 - any escape is what is counted
        escaped = f"{type(exc).__name__}: {str(exc)[:300]}"
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
        os.chdir(here)
    wall = time.perf_counter() - start
    return {"rc": rc, "stderr": err.getvalue(), "escaped": escaped, "wall_s": wall}


def judge(case: Input) -> dict:
    """The outcome of ``case`` (``OUTCOMES`` or "ok"), run in a sandbox made for it."""
    work = sandbox()
    try:
        before = _user_files(work)
        found = attempt(case, work)
        after = _user_files(work)
    finally:
        shutil.rmtree(work.parent, ignore_errors=True)
    lines = [line for line in found["stderr"].splitlines() if line.strip()]
    if found["escaped"] == "hang" or found["wall_s"] > BOUND:
        outcome = "unbounded"
    elif found["escaped"] or "Traceback (most recent call last)" in found["stderr"]:
        outcome = "traceback"
    elif before != after:
        outcome = "user_files_changed"
    elif found["rc"] == 0:
        outcome = "silent" if case.bad else "ok"
    elif found["rc"] == 2 and len(lines) == 1:
        outcome = "ok"
    else:
        outcome = "silent"
    return {"outcome": outcome, **found, "lines": lines[-3:]}


def count(cases) -> tuple[Counter, list[dict]]:
    """The outcomes of ``cases`` and, for every one that is not "ok", the case and what
    happened."""
    counts, bad = Counter(), []
    for case in cases:
        verdict = judge(case)
        counts[verdict["outcome"]] += 1
        counts["inputs"] += 1
        if verdict["outcome"] != "ok":
            bad.append(
                {
                    "case": repr(case)[:600],
                    **{k: verdict[k] for k in ("outcome", "rc", "escaped", "lines")},
                }
            )
    return counts, bad


def run(n: int, seed: int = 0, families=None) -> tuple[Counter, list[dict]]:
    """Judge about ``n`` generated inputs, shared among ``families`` (default all), drawn
    from hypothesis with ``seed``: the counts (``inputs`` and each outcome) and the cases
    that were not "ok"."""
    from hypothesis import HealthCheck, Phase, given, settings
    from hypothesis import seed as seeded

    families = families or sorted(FAMILIES)
    counts, bad = Counter(), []
    for name in families:

        @seeded(seed)
        @settings(
            max_examples=-(-n // len(families)),
            phases=[Phase.generate],
            database=None,
            deadline=None,
            suppress_health_check=list(HealthCheck),
        )
        @given(FAMILIES[name])
        def one(case):
            found, which = count([case])
            counts.update(found)
            bad.extend(which)

        one()
    return counts, bad
