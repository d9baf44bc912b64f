"""numba's `njit`, or a pass-through where numba cannot be imported.

The fallback runs the same kernels as plain Python: identical results, about a hundred times
slower (the paper preset: 4 s instead of 40 ms), and a warning says so once.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import Any

try:
    from numba import njit
except ImportError:  # numba missing or broken on this platform
    warnings.warn("numba is not available: flexarm_core runs its integrator as plain Python "
                  "(same results, about 100x slower). Install numba for interactive speed.",
                  RuntimeWarning, stacklevel=2)

    def njit(*args: Any, **kwargs: Any) -> Any:
        """Pass-through stand-in for numba.njit, with or without options."""
        if len(args) == 1 and callable(args[0]) and not kwargs:
            return args[0]

        def decorate(function: Callable[..., Any]) -> Callable[..., Any]:
            return function

        return decorate

__all__ = ["njit"]
