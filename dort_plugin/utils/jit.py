"""Compiled loops (numba) for the few hot paths that numpy cannot vectorise.

The tracker handles ~50 detections per frame: there every numpy call costs about a microsecond
whatever its size, and a greedy pass (NMS, matching) is a loop whose steps depend on each other.
Such a function is written once as a plain loop over scalars and compiled with :func:`njit`;
everything else stays numpy (or torch). Compiled code is cached on disk (``cache=True``: next to
the module, or in numba's user cache when that is read-only), so only the first process of a
fresh install pays the compilation (about a second per function).
"""
from __future__ import annotations

import numba


def njit(fn):
    """``fn`` compiled to machine code (nopython mode, cached, releasing the GIL)."""
    return numba.njit(cache=True, nogil=True)(fn)
