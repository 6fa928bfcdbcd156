"""Analytic validation at the paper's resolution (20 particles across the channel).

Tolerances: the issue's 1 % relative L2 at 20 particles across (Poiseuille, Couette) and a
2 % decay-rate error (Taylor-Green); measured values are 0.2-0.9 % (docs/validation.md), so these fail
on any real regression of the discretisation (a lost wall layer or a wrong viscosity
factor gives > 5 %).
"""

import pytest

from sphjax.analysis.validate import validate


@pytest.mark.parametrize("case", ["poiseuille", "couette"])
def test_channel_flows_within_one_percent(case):
    result = validate(case, 20)
    assert len(result["errors"]) == 4
    for row in result["errors"]:
        assert row["l2_rel"] < 0.01, row


def test_taylor_green_decay_rate():
    result = validate("taylor-green", 16)
    assert abs(result["errors"][0]["decay_rate_rel"]) < 0.02
