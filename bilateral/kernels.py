"""Kernels: the arithmetic of a tick over plain floats, run as Python or compiled by numba.

One implementation. A kernel is a plain Python function of constants (a tuple of floats) and a state
(a sequence of floats it updates by index), marked :func:`jitable` (or :func:`inlined`): plain Python
when called from Python, compiled into any compiled kernel that calls it (``register_jitable``). The
laws, observers, filters, couplings, the link and arming machines, the door, a station's whole tick
(their modules) and the rig's integrator (:func:`advance`, here) are kernels; their classes hold the
constants and the state and call them. :func:`compile_kernel` compiles one (``cache`` where
:func:`set_cache_dir` says, no ``fastmath``: IEEE arithmetic in the order the source writes it);
:func:`rig_advance` hands out the rig's, plain or compiled; :mod:`bilateral.lockstep` compiles a
whole lock-step run. The test suite runs both ways and demands bit-identical records. Without numba
(or after :func:`forbid`, which ``TELEOP_KERNELS=python`` in a ``teleop`` command's environment does),
everything runs as plain Python. Compiling happens only where a caller asks (:func:`preferred`): the
studies' worker processes.

The kernels avoid what numba and CPython might not agree on bit for bit: ``min``/``max`` are
:func:`cmin`/:func:`cmax` (CPython's rule: the first argument wins a tie, so ``max(-0.0, 0.0)`` is
``-0.0``), a square is a product (CPython's ``** 2`` is libm's ``pow``), sums run left to right, and
there are no reductions whose order a compiler could choose.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Iterator, MutableSequence, Sequence
from typing import Any, TypeAlias, TypeVar

#: The environment variable the ``teleop`` commands read (:mod:`services.kernels_env`): ``python``
#: never compiles, ``compiled`` compiles wherever a rig does not say (otherwise only where a caller
#: prefers it: see :func:`preferred`).
ENV = "TELEOP_KERNELS"

#: The load a rig kernel integrates against.
FREE, WALL, HAND = 0, 1, 2

# The rig's constants: one tuple of floats (these indices), built once per rig and load.
P0, DP_MAX, P_MIN, P_MAX, T_FILL, T_EXHAUST, RF1, C0, C1, K0, K1, COULOMB, COULOMB_V, J = range(14)
H_MAX, H_CONTACT, CONTACT_STEPS, THETA_W, KE, BE, K_H, B_H = range(14, 22)
N_CONST = 22

F = TypeVar("F", bound=Callable[..., Any])

#: A kernel's state: floats it reads and writes by index (a list in plain Python, a float64 array
#: in a compiled tick).
State: TypeAlias = MutableSequence[float]
#: What a kernel only reads by index: a sample's wire values (a tuple here, a float64 array compiled).
Row: TypeAlias = Sequence[float]


_forbidden = [False]


def forbid(never: bool = True) -> None:
    """Never compile in this process (``never``), or allow it again."""
    _forbidden[0] = never


def _numba() -> Any:
    """The numba module, or None (not installed, or :func:`forbid`)."""
    if _forbidden[0]:
        return None
    try:
        import numba
    except ImportError:
        return None
    return numba


#: The helpers the kernels call, here and in the modules whose laws are kernels (filters,
#: observers, controllers, trajectories): registered with numba (``register_jitable``: compiled into
#: a compiled kernel, plain Python when called from Python) when a kernel that may call them is
#: compiled, so importing a module never imports numba.
_HELPERS: list[Callable[..., Any]] = []
_registered: set[Callable[..., Any]] = set()


def jitable(f: F) -> F:
    """Mark ``f`` as a kernel helper: plain Python as written, compiled into any compiled kernel
    that calls it. Its body keeps to what numba and CPython compute alike (see the module's text):
    floats, ints, tuples, and sequences of floats a kernel reads and writes by index (a list in
    plain Python, a float64 array compiled)."""
    _HELPERS.append(f)
    return f


_INLINE: set[Callable[..., Any]] = set()


def inlined(f: F) -> F:
    """:func:`jitable`, and inlined where a compiled kernel calls it (numba's ``inline='always'``):
    the tick's glue, which hands tuples of state arrays down; called, each call would pass them
    field by field and count their references."""
    _INLINE.add(f)
    return jitable(f)


def state_field(i: int, doc: str = "") -> Any:
    """A property that reads and writes ``self.s[i]``: a kernel's state, by the name the class gave
    it before it was a kernel."""

    def get(self: Any) -> float:
        return float(self.s[i])

    def put(self: Any, x: float) -> None:
        self.s[i] = x

    return property(get, put, doc=doc)


def int_field(i: int, doc: str = "") -> Any:
    """:func:`state_field` for a count or a code: ``self.s[i]`` read as an int (written as a float)."""

    def get(self: Any) -> int:
        return int(self.s[i])

    def put(self: Any, x: int) -> None:
        self.s[i] = float(x)

    return property(get, put, doc=doc)


def _register(numba: Any) -> None:
    from numba.extending import register_jitable

    for helper in _HELPERS:
        if helper not in _registered:
            if helper in _INLINE:
                register_jitable(inline="always")(helper)
            else:
                register_jitable(helper)
            _registered.add(helper)


def compile_kernel(fn: F, cache: bool = True) -> F:
    """``fn`` compiled by numba (``cache``: on disk, where :func:`set_cache_dir` says; nowhere
    before it is said), every :func:`jitable` helper compiled into it.

    Compiled without numba's reference counting (``_nrt=False``): a kernel allocates nothing, it
    only reads and writes the arrays its caller holds, so counting their references guards nothing.
    Counted, each tuple item taken and each array handed to a helper is an atomic increment and
    decrement: measured with ``perf`` on the delay map's runs, ``NRT_incref``/``NRT_decref`` took
    35 % of the worker's samples and the loop's own code 3 %; uncounted, a 25 s run of the
    lock-step loop takes 10-11 ms where it took 35-56 ms. (A kernel that allocated an array would not
    compile: numba refuses to type it.)

    Raises:
        RuntimeError: numba is not installed (or ``TELEOP_KERNELS=python``).
    """
    numba = _numba()
    if numba is None:
        raise RuntimeError("numba is not installed (or compiling is off: TELEOP_KERNELS=python)")
    _register(numba)
    where = _CACHE_DIR[0]
    if callable(where):
        where = _CACHE_DIR[0] = where()
    cache = cache and where is not None
    if cache:
        numba.config.CACHE_DIR = where
    out: F = numba.njit(cache=cache, _nrt=False)(fn)
    return out


def set_cache_dir(path: str | Callable[[], str] | None) -> None:
    """Where :func:`compile_kernel` keeps compiled kernels (None: nowhere, each process compiles).

    numba's own cache is keyed by the compiled function's file alone: change a helper it calls in
    another module (a station's law, the door) and it would load the old machine code. So this module
    caches only into a folder its caller names for the version of the kernels' source
    (:func:`services.kernels_env.cache_dir` names one per SHA-256 of the package's text, which every
    ``teleop`` command and study worker sets); without one, a process compiles afresh (about 25 s for
    the lock-step loop, once per process). A callable is asked on the first compile."""
    _CACHE_DIR[0] = path


_CACHE_DIR: list[str | Callable[[], str] | None] = [None]


@jitable
def cmax(a: float, b: float) -> float:
    """``max(a, b)`` as CPython computes it (the first wins a tie; a NaN second is passed over)."""
    return b if b > a else a


@jitable
def cmin(a: float, b: float) -> float:
    """``min(a, b)`` as CPython computes it."""
    return b if b < a else a


@jitable
def _load(kind: int, c: tuple[float, ...], th: float, om: float, thi: float, omi: float) -> float:
    """The load's torque tau_d [N m] (as :mod:`bilateral.environment`'s loads compute it)."""
    if kind == WALL:
        pen = th - c[THETA_W]
        if pen <= 0.0:
            return 0.0
        f = c[KE] * pen + c[BE] * om
        return f if f > 0.0 else 0.0
    if kind == HAND:
        return -(c[K_H] * (thi - th) + c[B_H] * (omi - om))
    return 0.0


@jitable
def _accel(
    kind: int, c: tuple[float, ...], th: float, om: float, p1: float, p2: float, tau_c: float, thi: float, omi: float
) -> float:
    """The rig's joint acceleration [rad/s^2] (as :meth:`bilateral.plant.SimulatedAPAM.accel`)."""
    ps = p1 + p2
    tau = (
        c[RF1] * (p1 - p2)
        - (c[C0] + c[C1] * ps) * om
        - (c[K0] + c[K1] * ps) * th
        - c[COULOMB] * math.tanh(om / c[COULOMB_V])
        - tau_c
        - _load(kind, c, th, om, thi, omi)
    )
    return tau / c[J]


@jitable
def _rk4(
    kind: int,
    c: tuple[float, ...],
    hand: Any,
    i: int,
    pc1: float,
    d1: float,
    a1: float,
    pc2: float,
    d2: float,
    a2: float,
    tau_c: float,
    ti: float,
    h: float,
    th: float,
    om: float,
) -> tuple[float, float]:
    """One RK4 step of length ``h`` from offset ``ti`` into the period. The pressures are exact:
    the command is held, so each muscle relaxes exponentially. ``hand[i]``: the hand's intended
    angle and rate at the step's four stages (a hand load only)."""
    exp = math.exp
    tm, te = ti + 0.5 * h, ti + h
    p1a, p2a = pc1 + d1 * exp(-a1 * ti), pc2 + d2 * exp(-a2 * ti)
    p1m, p2m = pc1 + d1 * exp(-a1 * tm), pc2 + d2 * exp(-a2 * tm)
    p1e, p2e = pc1 + d1 * exp(-a1 * te), pc2 + d2 * exp(-a2 * te)
    h1 = h2 = h3 = h4 = h5 = h6 = h7 = h8 = 0.0
    if kind == HAND:
        stages = hand[i]
        h1, h2, h3, h4 = stages[0], stages[1], stages[2], stages[3]
        h5, h6, h7, h8 = stages[4], stages[5], stages[6], stages[7]
    k1v = _accel(kind, c, th, om, p1a, p2a, tau_c, h1, h2)
    k2x = om + 0.5 * h * k1v
    k2v = _accel(kind, c, th + 0.5 * h * om, k2x, p1m, p2m, tau_c, h3, h4)
    k3x = om + 0.5 * h * k2v
    k3v = _accel(kind, c, th + 0.5 * h * k2x, k3x, p1m, p2m, tau_c, h5, h6)
    k4x = om + h * k3v
    k4v = _accel(kind, c, th + h * k3x, k4x, p1e, p2e, tau_c, h7, h8)
    return (th + h / 6.0 * (om + 2.0 * k2x + 2.0 * k3x + k4x), om + h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v))


@jitable
def _switch(c: tuple[float, ...], th: float, om: float) -> float:
    """> 0 exactly while the wall pushes (as :meth:`bilateral.environment.Wall.switch`)."""
    pen = th - c[THETA_W]
    if c[KE] <= 0.0:
        if om > 0.0:
            return pen
        return 0.0 if 0.0 < pen else pen
    x = pen + c[BE] / c[KE] * om
    return x if x < pen else pen


@jitable
def substeps(kind: int, c: tuple[float, ...], th: float, om: float, dt_s: float) -> int:
    """RK4 substeps for the next period: finer while a contact may be engaged."""
    h = c[H_MAX]
    if kind == WALL and th + abs(om) * dt_s > c[THETA_W]:
        if c[H_CONTACT] < h:
            h = c[H_CONTACT]
        j = c[J]
        rate = math.sqrt(c[KE] / j)
        if c[BE] / j > rate:
            rate = c[BE] / j
        if rate > 0.0 and c[CONTACT_STEPS] / rate < h:
            h = c[CONTACT_STEPS] / rate
    n = math.ceil(dt_s / h - 1e-9)
    return n if n > 1 else 1


@jitable
def advance(
    kind: int,
    c: tuple[float, ...],
    hand: Any,
    th: float,
    om: float,
    p1i: float,
    p2i: float,
    delta_p_bar: float,
    tau_c: float,
    dt_s: float,
) -> tuple[float, float, float, float]:
    """One control period of the rig under the held command: RK4 substeps, the pressures exact, a
    wall's switching instant located within its substep (regula falsi with the Illinois
    correction, which keeps one end of the bracket from sticking; RK4 loses its order across a
    kink). Returns the new angle, rate and the two pressures. ``hand``: per substep, a hand load's
    intended angle and rate at its four stages (an array compiled, lists plain; see
    :meth:`bilateral.plant.SimulatedAPAM._hand_intents`)."""
    lim = c[DP_MAX]
    dp = lim if delta_p_bar > lim else -lim if delta_p_bar < -lim else delta_p_bar
    if dp != dp:  # NaN never reaches the valves
        dp = 0.0
    lo, hi = c[P_MIN], c[P_MAX]
    pc1, pc2 = c[P0] + dp, c[P0] - dp
    pc1 = lo if lo > pc1 else pc1
    pc1 = hi if hi < pc1 else pc1
    pc2 = lo if lo > pc2 else pc2
    pc2 = hi if hi < pc2 else pc2
    a1 = 1.0 / (c[T_FILL] if pc1 > p1i else c[T_EXHAUST])
    a2 = 1.0 / (c[T_FILL] if pc2 > p2i else c[T_EXHAUST])
    d1, d2 = p1i - pc1, p2i - pc2
    n = substeps(kind, c, th, om, dt_s)
    h = dt_s / n
    wall = kind == WALL
    s0 = _switch(c, th, om) if wall else 0.0
    for i in range(n):
        ti = i * h
        th1, om1 = _rk4(kind, c, hand, i, pc1, d1, a1, pc2, d2, a2, tau_c, ti, h, th, om)
        if wall:
            s1 = _switch(c, th1, om1)
            if (s0 > 0.0) != (s1 > 0.0):
                # the switching instant: bracket [lo, hi] within the substep
                blo, bhi, slo, shi = 0.0, h, s0, s1
                side0 = s0 > 0.0
                last = 0
                for _ in range(30):
                    root = blo + (bhi - blo) * slo / (slo - shi) if slo != shi else 0.5 * (blo + bhi)
                    thf, omf = _rk4(kind, c, hand, i, pc1, d1, a1, pc2, d2, a2, tau_c, ti, root, th, om)
                    sf = _switch(c, thf, omf)
                    if (sf > 0.0) == side0:
                        blo, slo = root, sf
                        if last == 1:
                            shi *= 0.5
                        last = 1
                    else:
                        bhi, shi = root, sf
                        if last == -1:
                            slo *= 0.5
                        last = -1
                    if bhi - blo < 1e-9 * h or sf == 0.0:
                        break
                # split at the first point found on the new branch, so the second piece's first
                # stage already sees the switched load (at the boundary itself it sees the old one)
                thc, omc = _rk4(kind, c, hand, i, pc1, d1, a1, pc2, d2, a2, tau_c, ti, bhi, th, om)
                th1, om1 = _rk4(kind, c, hand, i, pc1, d1, a1, pc2, d2, a2, tau_c, ti + bhi, h - bhi, thc, omc)
                s1 = _switch(c, th1, om1)
            s0 = s1
        th, om = th1, om1
    return th, om, pc1 + d1 * math.exp(-a1 * dt_s), pc2 + d2 * math.exp(-a2 * dt_s)


_compiled: dict[Callable[..., Any], Callable[..., Any]] = {}
_prefer = [False]


def compiled_once(fn: F) -> F:
    """``fn`` compiled (:func:`compile_kernel`) the first time this process asks, the same
    compiled function every time after.

    Raises:
        RuntimeError: numba is not installed (or ``TELEOP_KERNELS=python``).
    """
    out = _compiled.get(fn)
    if out is None:
        out = _compiled[fn] = compile_kernel(fn)
    return out  # type: ignore[return-value]


@contextlib.contextmanager
def preferred(compiled: bool) -> Iterator[None]:
    """Within the block, a rig that does not say compiles its kernel (``compiled``) or not.

    Compiling pays where a process runs many periods of a stiff wall (the studies: the delay map,
    the Z-width, sweeps), not in a short run or a live station: importing numba and loading the
    cached kernel costs ~1 s per process, the plain rig ~20-600 us per period."""
    old = _prefer[0]
    _prefer[0] = compiled
    try:
        yield
    finally:
        _prefer[0] = old


def compile_in_this_process() -> None:
    """From now on a rig that does not say compiles (a study's worker process calls it first)."""
    _prefer[0] = True


def default() -> bool:
    """Whether a rig that does not say compiles (:func:`preferred`, :func:`compile_in_this_process`)."""
    return _prefer[0]


def rig_advance(compiled: bool | None = None) -> Callable[..., tuple[float, float, float, float]]:
    """:func:`advance`, compiled or plain. ``compiled`` None: :func:`default`, plain where numba
    is not installed.

    Raises:
        RuntimeError: ``compiled=True`` without numba (or with ``TELEOP_KERNELS=python``).
    """
    explicit = compiled is True
    if compiled is None:
        compiled = default()
    if not compiled:
        return advance
    numba = _numba()
    if numba is None:
        if explicit:
            raise RuntimeError("numba is not installed (or compiling is off: TELEOP_KERNELS=python)")
        return advance
    return compiled_once(advance)


def available() -> bool:
    """True where :func:`rig_advance` compiles (numba installed, not :func:`forbid`)."""
    return _numba() is not None
