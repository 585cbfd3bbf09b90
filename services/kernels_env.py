"""``TELEOP_KERNELS`` in the environment, applied to :mod:`bilateral.kernels` (which reads no environment).

``python``: never compile (the plain-Python path, also what runs without numba); ``compiled``:
every simulated rig of the process compiles its kernel; unset: only the studies' worker processes
do (the delay map, the Z-width, sweeps), where it pays.
"""

from __future__ import annotations

import os

from bilateral import kernels


def apply() -> str:
    """Apply the variable to this process; what it says (``""`` when unset)."""
    mode = os.environ.get(kernels.ENV, "").strip().lower()
    if mode == "python":
        kernels.forbid()
    elif mode == "compiled":
        kernels.compile_in_this_process()
    return mode


def study_worker() -> None:
    """A study's worker process: compile (where numba is installed) unless the variable says ``python``."""
    if apply() != "python":
        kernels.compile_in_this_process()
