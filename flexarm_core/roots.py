"""A root of a scalar function inside a bracket, for the core's two root searches: the beam's
frequency equation (modes.eigenvalues) and the joint reference's duration
(reference.plan_reference).

The Illinois variant of regula falsi (Dowell and Jarratt, BIT 11, 1971): each step is the
secant through the bracket's ends, and an end that stays put twice running has its value
halved, so both ends close in and the order of convergence is about 1.44. It never leaves its
bracket. scipy.optimize.brentq does the same job, but importing scipy.optimize costs several
times a whole run: it was most of `flexarm simulate`'s start-up.
"""

from __future__ import annotations

import math
from collections.abc import Callable

MAX_ITERATIONS = 200  # far more than any bracket of doubles needs


def bracketed_root(f: Callable[[float], float], a: float, b: float, xtol: float,
                   rtol: float) -> float:
    """x in [a, b] with f(x) = 0, to within xtol + rtol |x|, for a continuous f whose values
    at a and b differ in sign (ValueError if they do not, or are not finite numbers)."""
    fa, fb = float(f(a)), float(f(b))
    if not (math.isfinite(fa) and math.isfinite(fb)):
        raise ValueError(f"f is not finite at the bracket's ends: f({a}) = {fa}, f({b}) = {fb}")
    if fa == 0.0:
        return a
    if fb == 0.0:
        return b
    if (fa > 0) == (fb > 0):
        raise ValueError(f"f({a}) = {fa} and f({b}) = {fb} have the same sign")
    kept = 0  # +1: a stayed put last step, -1: b did
    x = a
    for _ in range(MAX_ITERATIONS):
        x = b - fb * (b - a) / (fb - fa)
        if not a < x < b:  # rounding at the end of the search
            x = 0.5 * (a + b)
        fx = float(f(x))
        if fx == 0.0:
            return x
        if (fx > 0) == (fa > 0):  # the root is in [x, b]
            a, fa = x, fx
            if kept == -1:
                fb *= 0.5
            kept = -1
        else:  # in [a, x]
            b, fb = x, fx
            if kept == 1:
                fa *= 0.5
            kept = 1
        if b - a <= 2 * (xtol + rtol * abs(x)):
            return x
    return x
