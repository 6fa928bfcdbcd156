"""The design report (``sphjax.analysis.design``) against brute force: the scatter of estimates over
independent sets of fresh seeds, and the mean shift of a change counted directly."""

import math

import numpy as np
import pytest
import test_fit

from sphjax.analysis import fit
from sphjax.analysis.design import design
from sphjax.analysis.simulator import Simulator

# the twin vessel of tests/test_fit.py (20 x 10 um, dx = 2 um, 249 particles, 30 %
# platelets placed on the injury from t = 0), 200 steps: the thrombus's count at 50 and
# 100 us, which d_ad sets by how many placed platelets lie within reach of the wall
TINY = {**test_fit.TINY, "dx": 2e-6, "dt": 5e-7, "platelet_fraction": 0.3, "smoothing": 2e-7}


def tiny_targets(start: float = 3.3e-6, span: float = 1.4) -> fit.Targets:
    series = [{"re": 0.05, "times": [5e-5, 1e-4], "heights": [0.0, 0.0]}]
    return fit.Targets.from_dict(
        {
            "scene": TINY,
            "series": series,
            "fit": {"d_ad": start},
            "span": span,
            "observable": "count",
        }
    )


@pytest.mark.slow  # 200 runs of 200 steps and a compile: about a minute
def test_the_design_predicts_the_scatter_of_estimates_over_fresh_seed_sets():
    sim = Simulator(tiny_targets())
    values, step = {"d_ad": 3.3e-6}, 0.25
    d = design(sim, values, range(100, 124), step)
    assert d.used.all() and d.covariance.shape == (2, 2)
    assert np.all(np.isfinite(d.standard_errors(4)))
    # 16 independent sets of 4 fresh seeds: each set's generalised least-squares estimate
    # of u = log(d_ad / 3.3 um) from the design's mean, slope and precision
    n, sets = 4, 16
    y = sim(values, range(1000, 1000 + n * sets)).reshape(sets, n, 2).mean(1)
    c_inv = np.linalg.inv(d.covariance)
    u_hat = ((y - d.mean) @ c_inv @ d.jacobian[:, 0]) / float(
        d.jacobian[:, 0] @ c_inv @ d.jacobian[:, 0]
    )
    predicted = float(d.standard_errors(n)[0])
    ratio = float(np.std(u_hat, ddof=1)) / predicted
    # the scatter of 16 estimates is within 18 % (1 / sqrt(2 x 15)) of its own value by
    # chance, the design's covariance of 24 seeds within 15 %: together 23 % in log, and
    # the band below is three of those (the assumed sigma of one platelet was 5x off)
    assert math.exp(-0.7) < ratio < math.exp(0.7), (ratio, predicted)
    # the mean shift of the change +-step counted directly on fresh, independent seeds
    # (no common seeds) agrees with the design's slope within three standard errors
    plus = sim({"d_ad": 3.3e-6 * math.exp(step)}, range(2000, 2032))
    minus = sim({"d_ad": 3.3e-6 * math.exp(-step)}, range(3000, 3032))
    direct = (plus.mean(0) - minus.mean(0)) / (2 * step)
    err = np.sqrt((plus.var(0, ddof=1) + minus.var(0, ddof=1)) / 32) / (2 * step)
    bound = 3 * np.sqrt(err**2 + d.jacobian_error[:, 0] ** 2)
    assert np.all(np.abs(direct - d.jacobian[:, 0]) <= bound), (direct, d.jacobian, bound)
    # the seeds to resolve a change follow from the same standard error
    need = d.seeds_to_resolve(0.1)[0]
    assert need == math.ceil((2 * d.standard_errors(1)[0] / 0.1) ** 2)
    print(
        {
            "ratio": ratio,
            "se4": predicted,
            "jacobian": d.jacobian.tolist(),
            "direct": direct.tolist(),
            "seeds_for_0.1": need,
        }
    )


@pytest.mark.slow  # about 400 runs of 200 steps: a minute or two
def test_a_posterior_on_a_synthetic_likelihood_covers_the_truth_and_resumes(tmp_path):
    from sphjax.analysis import posterior

    pytest.importorskip("emcee")
    # the count at 100 us of 32 target seeds made by d_ad = 3 um; the prior log-uniform
    # on 2.36-4.62 um (centred on 3.3 um, a factor 1.4); every likelihood on 6 fresh seeds
    sim = Simulator(
        fit.Targets.from_dict(
            {
                "scene": TINY,
                "series": [{"re": 0.05, "times": [1e-4], "heights": [0.0]}],
                "fit": {"d_ad": 3.3e-6},
                "span": 1.4,
                "observable": "count",
            }
        )
    )
    truth, target_seeds = 3e-6, range(500, 532)
    observed = sim({"d_ad": truth}, target_seeds).mean(0)
    chain = tmp_path / "chain.h5"
    kw = {"walkers": 4, "seeds_per_evaluation": 6, "progress": False}
    half = posterior.posterior(sim, observed, target_seeds, chain, steps=10, **kw)
    assert half.evaluations == 4 * 11
    post = posterior.posterior(sim, observed, target_seeds, chain, steps=24, **kw)  # resumed
    assert post.evaluations == 4 * 25 and post.samples.shape == (4 * 12, 1)
    lo, mid, hi = post.intervals["d_ad"]
    # the 90 % interval covers the truth and is narrower than the prior's own 90 % (the
    # box's middle 90 % in log): the data moved it
    assert lo <= truth <= hi, post.intervals
    prior = 0.9 * 2 * math.log(1.4)
    assert math.log(hi / lo) < prior, (post.intervals, prior)
    posterior.corner(post, tmp_path / "corner.png", {"d_ad": truth})
    assert (tmp_path / "corner.png").stat().st_size > 0
    print(post.intervals, post.acceptance)


@pytest.mark.slow  # a compile and about 40 runs of 200 steps: half a minute or more
def test_the_command_line_writes_a_posterior_and_resumes_its_chain(tmp_path, capsys):
    import json

    from sphjax import cli

    emcee = pytest.importorskip("emcee")
    targets = tmp_path / "t.json"
    series = [{"re": 0.05, "times": [1e-4], "heights": [6.0]}]
    body = {"scene": TINY, "series": series, "fit": {"d_ad": 3.3e-6}, "span": 1.4}
    targets.write_text(json.dumps({**body, "observable": "count", "seeds": 4}))
    out = tmp_path / "post.json"
    chain, figure = tmp_path / "post.chain.h5", tmp_path / "post.corner.png"
    args = ["fit", "--targets", str(targets), "--posterior", "--out", str(out), "--quiet"]
    small = ["--walkers", "2", "--seeds-per-evaluation", "2"]
    assert cli.main([*args, *small, "--steps", "2", "--check"]) == 0
    assert json.loads(capsys.readouterr().out)["check"] == "ok"
    assert not out.exists() and not chain.exists()
    assert cli.main([*args, *small, "--steps", "2"]) == 0
    first = json.loads(out.read_text())
    lo, mid, hi = first["intervals_90"]["d_ad"]
    # inside the prior's box (3.3 um / 1.4 to 3.3 um x 1.4), in order
    assert 3.3e-6 / 1.4 <= lo <= mid <= hi <= 3.3e-6 * 1.4
    assert first["evaluations"] == 2 * 3 and first["target_seeds"] == [0, 1, 2, 3]
    assert figure.stat().st_size > 0
    assert emcee.backends.HDFBackend(str(chain), read_only=True).iteration == 2
    # --resume goes on with the chain to --steps in all: its first steps kept, not rerun
    kept = emcee.backends.HDFBackend(str(chain), read_only=True).get_chain()
    assert cli.main([*args, *small, "--steps", "4", "--resume"]) == 0
    resumed = emcee.backends.HDFBackend(str(chain), read_only=True)
    assert resumed.iteration == 4
    assert np.array_equal(resumed.get_chain()[:2], kept)
    assert json.loads(out.read_text())["evaluations"] == 2 * 5
