"""Seed statistics: hand-computed means, standard deviations and paired standard errors."""
import math

import pytest

from dort_plugin.analysis.statistics import holds, mean_std, paired_difference


def test_mean_std_is_the_sample_standard_deviation():
    s = mean_std([1.0, 2.0, 4.0])
    assert s["mean"] == pytest.approx(7 / 3)
    # deviations -4/3, -1/3, 5/3: squares 16/9 + 1/9 + 25/9 = 42/9, over n - 1 = 2
    assert s["std"] == pytest.approx(math.sqrt(21 / 9))
    assert math.isnan(mean_std([3.0])["std"])
    with pytest.raises(ValueError):
        mean_std([])


def test_paired_difference_pairs_seeds_before_averaging():
    # The seed effect (+0, +1, +2) is shared; the methods differ by exactly 0.1 on every seed.
    a, b = [1.1, 2.1, 3.1], [1.0, 2.0, 3.0]
    d = paired_difference(a, b)
    assert d["mean"] == pytest.approx(0.1) and d["se"] == pytest.approx(0.0, abs=1e-12)
    assert holds(d, +1) and not holds(d, -1)
    # Unpaired, the same numbers would be noise: the per-method spread is 1.0.
    assert mean_std(a)["std"] == pytest.approx(1.0)

    d = paired_difference([0.9, 1.3, 1.0], [1.0, 1.0, 1.0])
    diffs = [-0.1, 0.3, 0.0]
    m = sum(diffs) / 3
    se = math.sqrt(sum((x - m) ** 2 for x in diffs) / 2) / math.sqrt(3)
    assert d["mean"] == pytest.approx(m) and d["se"] == pytest.approx(se) and d["z"] == pytest.approx(m / se)
    assert not holds(d, +1)  # 0.067 against an SE of 0.12


def test_a_baseline_trained_once_is_compared_with_every_seed():
    d = paired_difference([0.5, 0.6, 0.7], [0.4])
    assert d["diffs"] == pytest.approx([0.1, 0.2, 0.3]) and d["n"] == 3
    with pytest.raises(ValueError):
        paired_difference([1.0, 2.0], [1.0, 2.0, 3.0])


def test_one_seed_never_establishes_a_claim():
    d = paired_difference([2.0], [1.0])
    assert math.isnan(d["se"]) and not holds(d, +1)
