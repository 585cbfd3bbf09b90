"""``TELEOP_KERNELS`` in the environment, applied to :mod:`bilateral.kernels` (which reads no environment).

``python``: never compile (the plain-Python path, also what runs without numba); ``compiled``:
every simulated rig of the process compiles its kernel; unset: only the studies' worker processes
do (the delay map, the Z-width, sweeps), where it pays.
"""

from __future__ import annotations

import hashlib
import os
import warnings
from pathlib import Path

import bilateral
from bilateral import kernels


def cache_dir(package: Path | None = None) -> Path:
    """Where compiled kernels are kept: one folder per version of the kernels' source, a SHA-256
    of every module of :mod:`bilateral` (numba's own cache would load stale code after a helper in
    another module changed: see :func:`bilateral.kernels.set_cache_dir`). Under ``$XDG_CACHE_HOME``
    (else ``~/.cache``)/teleop/kernels. ``package``: another copy of the package's folder (a test's)."""
    h = hashlib.sha256()
    for src in sorted((package or Path(bilateral.__file__).parent).glob("*.py")):
        h.update(src.name.encode())
        h.update(src.read_bytes())
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "teleop" / "kernels" / h.hexdigest()[:16]


def quiet() -> None:
    """Hide the warning numba prints, asking for a bug report, when its internal pedantic check trips
    on the lock-step loop's inlined glue (``variable ... is not in scope``): the compiled code is
    checked against the plain, bit for bit (tests/test_kernels.py)."""
    warnings.filterwarnings("ignore", message=r"variable '.*' is not in scope")


def apply() -> str:
    """Apply the variable to this process, and name the compiled kernels' cache; what the
    variable says (``""`` when unset)."""
    kernels.set_cache_dir(lambda: str(cache_dir()))  # (named when a kernel first compiles)
    quiet()
    mode = os.environ.get(kernels.ENV, "").strip().lower()
    if mode == "python":
        kernels.forbid()
    elif mode == "compiled":
        kernels.compile_in_this_process()
    return mode


def one_blas_thread() -> bool:
    """Run the linear algebra's thread pools (numpy's and scipy's OpenBLAS: a thread per core each)
    on this thread alone; whether it was applied (False without threadpoolctl).

    Nothing here does heavy linear algebra (a filter's 3x3 ``expm`` when it is built), but after each
    use OpenBLAS's threads spin for about 0.1 s. A study's worker builds a run, then steps it: the
    spinning thread took the other worker's core and halved the delay map's throughput on 2 cores
    (``teleop experiment delay --quick``: 12.1 s, 24 s of CPU; one thread: 6.4 s, 12.6 s of CPU).
    A station rebuilds its filters at a gains change: its loop does not get a spinning thread beside it."""
    os.environ["OPENBLAS_NUM_THREADS"] = "1"  # a pool loaded from now on (scipy's, at a filter's first build)
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        return False
    threadpool_limits(1)  # the pools loaded already (numpy's)
    return True


def study_worker() -> None:
    """A study's worker process: one core's worth of threads (:func:`one_blas_thread`); compile
    (where numba is installed) unless the variable says ``python``."""
    one_blas_thread()
    if apply() != "python":
        kernels.compile_in_this_process()
