"""What a local sweep worker has imported before its first run: flexarm_core, which is all a
run imports. The server that local workers are forked from imports this module
(sweeps.worker_context), so each worker starts its first run at once."""

import flexarm_core

__all__ = ["flexarm_core"]
