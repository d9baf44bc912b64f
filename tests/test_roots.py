"""The core's bracketed root search against scipy's brentq (the oracle)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq

from flexarm_core.modes import frequency_equation
from flexarm_core.roots import bracketed_root

FUNCTIONS = {
    "cubic": (lambda x: x**3 - 2 * x - 5, 2.0, 3.0),
    "Lambert W(1)": (lambda x: x * math.exp(x) - 1.0, 0.0, 1.0),
    "exponential": (lambda x: math.exp(x) - 10.0, 0.0, 5.0),
    "steep": (lambda x: math.tanh(50 * (x - 0.7)), 0.0, 1.0),
    "clamped-free beam": (lambda lam: frequency_equation(lam, 0.0, 0.0) / math.cosh(lam),
                          4.0, 5.0),
}


@pytest.mark.parametrize("name", FUNCTIONS)
def test_finds_the_root_brentq_finds(name):
    f, a, b = FUNCTIONS[name]
    expected = brentq(f, a, b, xtol=1e-13, rtol=1e-13)
    assert bracketed_root(f, a, b, xtol=1e-13, rtol=1e-13) == pytest.approx(expected, abs=1e-10)


def test_the_clamped_free_beams_second_eigenvalue():
    """4.6940911330 (Blevins, Formulas for Natural Frequency and Mode Shape, Table 8-1)."""
    f, a, b = FUNCTIONS["clamped-free beam"]
    assert bracketed_root(f, a, b, xtol=1e-14, rtol=1e-15) == pytest.approx(4.6940911330,
                                                                           abs=1e-9)


@settings(max_examples=200, deadline=None)
@given(root=st.floats(-100, 100), slope=st.floats(0.01, 100), curve=st.floats(0, 1),
       left=st.floats(1e-3, 50), right=st.floats(1e-3, 50))
def test_any_monotone_function_in_its_bracket(root, slope, curve, left, right):
    def f(x: float) -> float:
        return slope * (x - root) + curve * (x - root) ** 3

    a, b = root - left, root + right
    x = bracketed_root(f, a, b, xtol=1e-12, rtol=1e-12)
    assert a <= x <= b
    assert abs(x - root) <= 1e-9 * max(1.0, abs(root))


def test_refuses_a_bracket_without_a_sign_change():
    with pytest.raises(ValueError, match="same sign"):
        bracketed_root(lambda x: x * x + 1.0, -1.0, 1.0, xtol=1e-12, rtol=1e-12)
    with pytest.raises(ValueError, match="not finite"):
        bracketed_root(lambda x: np.nan, 0.0, 1.0, xtol=1e-12, rtol=1e-12)
