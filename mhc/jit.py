"""What mhc's numba loops share (mhc.sim.dynamics, stable_pd and world; mhc.env.actions, step_kernel and
observation_kernel): their decorators and the joint-kind codes of their tables.

error_model numpy: a blown-up state gives NaN, not an exception (the env detects and resets it). cache: compiled
once (~10 s for the dynamics), then loaded from beside the module. Helpers are inlined (`compiled_inline`): called,
each array view they take costs two atomic reference counts (58 % of the stable PD's time before).

numba's cache is invalidated only by a change to the file a cached function is defined in, not by a change to a
compiled function or a global it uses from another file (numba 0.68, the version here): after editing such a piece,
delete the users' caches (`__pycache__/*.nbi`, `*.nbc`; `make clean` does). So each module's loops call only helpers
of their own file (mhc.sim.stable_pd's call mhc.sim.dynamics' and are the one exception), and the codes below never
change.
"""

from __future__ import annotations

import numba

compiled = numba.njit(cache=True, error_model="numpy")
compiled_inline = numba.njit(cache=True, error_model="numpy", inline="always")

# a body's joint in the loops' tables
FIXED, BALL, HINGE = 0, 1, 2
