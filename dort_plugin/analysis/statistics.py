"""Seed statistics for claims that one method beats another.

A single training run says little on a small budget: the spread between seeds is often larger than
the difference between two methods. A claim is therefore judged by the *paired* difference over
seeds (the same seed, so the same data order and initialisation, for both methods), its mean and
standard error; it holds at "two standard errors" when ``|mean| > 2 * se``.
"""
from __future__ import annotations

import math
from typing import Sequence


def mean_std(values: Sequence[float]) -> dict:
    """``{'mean', 'std', 'n'}`` of ``values`` (sample standard deviation; NaN for one value)."""
    values = [float(v) for v in values]
    n = len(values)
    if n == 0:
        raise ValueError("mean_std: no values")
    mean = sum(values) / n
    std = math.sqrt(sum((v - mean) ** 2 for v in values) / (n - 1)) if n > 1 else float("nan")
    return dict(mean=mean, std=std, n=n)


def paired_difference(a: Sequence[float], b: Sequence[float]) -> dict:
    """Mean of ``a[i] - b[i]`` over seeds, its standard error and how many SEs from zero it is.

    ``b`` may hold a single value: a baseline trained once (e.g. a frozen proposal detector), then
    every seed of ``a`` is compared with it.

    Returns:
        ``{'mean', 'se', 'z', 'n', 'diffs'}``; ``se`` and ``z`` are NaN for one seed.
    """
    a, b = [float(v) for v in a], [float(v) for v in b]
    if len(b) == 1:
        b = b * len(a)
    if len(a) != len(b) or not a:
        raise ValueError(f"paired_difference: need equal, non-empty lists, got {len(a)} and {len(b)}")
    diffs = [x - y for x, y in zip(a, b)]
    stats = mean_std(diffs)
    se = stats["std"] / math.sqrt(stats["n"]) if stats["n"] > 1 else float("nan")
    if se != se or (se == 0 and stats["mean"] == 0):
        z = float("nan")
    else:
        z = stats["mean"] / se if se else math.copysign(float("inf"), stats["mean"])
    return dict(mean=stats["mean"], se=se, z=z, n=stats["n"], diffs=diffs)


def holds(diff: dict, sign: int, num_se: float = 2.0) -> bool:
    """Whether a paired difference is beyond ``num_se`` standard errors in the direction ``sign``
    (-1: ``a`` lower than ``b``, as for an error; +1: higher, as for a score)."""
    return diff["n"] > 1 and diff["se"] == diff["se"] and sign * diff["mean"] > num_se * diff["se"]
