"""What a local sweep worker has imported before its first run: flexarm_core and the parts of
scipy that a run imports only when it first needs them (`import flexarm_core` alone loads
neither). The server that local workers are forked from imports this module
(sweeps.worker_context), so each worker starts its first run at once."""

import scipy.interpolate  # the reference's and the minimum-time plan's splines
import scipy.optimize  # the beams' eigenvalues, the reference's root finding

import flexarm_core

__all__ = ["flexarm_core", "scipy"]
