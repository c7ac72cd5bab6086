"""Growing a box of gains one gain at a time, judged by a caller's test.

Both designs (:func:`mavquad.design.run_design` on the plant, :mod:`mavquad.stackdesign` on
a stack's loop) start from a uniform relative half-width and widen each free gain in turn to
the largest width its judge accepts, by bisection.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

__all__ = ["grow_widths", "GROW_CAP", "BISECT_STEPS"]

#: Largest relative half-width a single gain may grow to.
GROW_CAP = 0.5
#: Halvings of each bisection (to 2^-14 of the interval).
BISECT_STEPS = 14


def grow_widths(names: Sequence[str], uniform: float,
                accepts: Callable[[Mapping[str, float]], bool],
                say: Callable[[str], None] = lambda _m: None, prefix: str = ""
                ) -> dict[str, float]:
    """Each of ``names`` widened in turn from ``uniform`` (relative half-widths) to the
    largest width up to :data:`GROW_CAP` that ``accepts`` (a judge of a whole set of widths)
    takes with the others as grown so far.

    >>> grow_widths(["a", "b"], 0.1, lambda w: w["a"] + w["b"] <= 0.5)["a"] > 0.39
    True
    """
    widths = dict.fromkeys(names, uniform)
    for name in names:
        lo_w, hi_w = widths[name], GROW_CAP
        if accepts({**widths, name: hi_w}):
            lo_w = hi_w
        else:
            for _ in range(BISECT_STEPS):
                mid = 0.5 * (lo_w + hi_w)
                lo_w, hi_w = (mid, hi_w) if accepts({**widths, name: mid}) else (lo_w, mid)
        widths[name] = lo_w
        say(f"{prefix}grew {name} to +-{widths[name]:.4%}")
    return widths
