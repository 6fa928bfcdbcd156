"""Generated input holds the line (``experiments/fuzz.py``): every command line, scene
file, target file, manifest and Python call either runs or is refused with one line
(exit 2), with no traceback, within a bound, and no user's file changed.

The default suite draws a few inputs of each family (seconds); ``-m slow`` judges 5,000,
as ``python experiments/red_team.py --fuzz 5000`` does for ``results/bad_inputs.json``.
"""

import importlib.util
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, Phase, given, settings

ROOT = Path(__file__).resolve().parents[1]
SPEC = importlib.util.spec_from_file_location("fuzz", ROOT / "experiments" / "fuzz.py")
fuzz = importlib.util.module_from_spec(SPEC)
sys.modules["fuzz"] = fuzz
SPEC.loader.exec_module(fuzz)

FAST = settings(
    max_examples=15,
    phases=[Phase.explicit, Phase.generate, Phase.shrink],
    database=None,
    deadline=None,
    suppress_health_check=list(HealthCheck),
    derandomize=True,
)


@pytest.mark.parametrize("family", sorted(fuzz.FAMILIES))
def test_generated_input_runs_or_is_refused_in_one_line(family):
    @FAST
    @given(fuzz.FAMILIES[family])
    def holds(case):
        verdict = fuzz.judge(case)
        assert verdict["outcome"] == "ok", (case, verdict)

    holds()


@pytest.mark.slow
def test_five_thousand_inputs_hold_the_line():
    counts, bad = fuzz.run(5000, seed=0)
    assert counts["inputs"] >= 5000
    assert {k: counts[k] for k in fuzz.OUTCOMES} == dict.fromkeys(fuzz.OUTCOMES, 0), bad[:5]
