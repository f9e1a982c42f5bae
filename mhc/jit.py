"""The numba decorators of mhc's hot loops (mhc.sim.dynamics, mhc.sim.stable_pd, mhc.env.observation_kernel).

error_model numpy: a blown-up state gives NaN, not an exception (the env detects and resets it). cache: compiled
once (~10 s for the dynamics), then loaded from beside the module. Helpers are inlined (`compiled_inline`): called,
each array view they take costs two atomic reference counts (58 % of the stable PD's time before).
"""

from __future__ import annotations

import numba

compiled = numba.njit(cache=True, error_model="numpy")
compiled_inline = numba.njit(cache=True, error_model="numpy", inline="always")
