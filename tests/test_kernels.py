"""The compiled kernels and the plain-Python path give the same runs, bit for bit.

The rig's integrator (:mod:`bilateral.kernels`) is one implementation that runs as plain Python or
compiled by numba. Every scenario (each with its load: free space, the hand, each wall), every
coupling, controller and observer, and a lossy jittered link, run both ways in one process: every
record column must be equal to the bit. Without numba installed the compiled half skips, saying so.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from bilateral import arming, controllers, coupling, filters, kernels, linkstate, lockstep, observers, trajectories
from bilateral.config import SimConfig
from bilateral.coupling import COUPLINGS
from bilateral.environment import NoLoad, Wall, wall_preset
from bilateral.link import Clock
from bilateral.plant import Plant, RigParams, SimulatedAPAM
from bilateral.scenarios import SCENARIOS
from bilateral.simulator import SimResult, simulate

needs_numba = pytest.mark.skipif(
    not kernels.available(), reason="numba is not installed (or TELEOP_KERNELS=python): nothing compiled to compare"
)


def _run(cfg: SimConfig, compiled: bool) -> SimResult:
    def plant(side: str, config: SimConfig, clock: Clock, period_s: float) -> Plant:
        rig = config.master_rig if side == "master" else config.slave_rig
        return SimulatedAPAM(
            config.nominal,
            rig,
            clock=clock,
            max_advance_s=4 * period_s,
            operator=config.operator,
            compiled=compiled,
        )

    return simulate(cfg, plant_factory=plant)


def _same(a: SimResult, b: SimResult) -> None:
    for side in ("master", "slave"):
        ra, rb = getattr(a, side), getattr(b, side)
        assert ra.keys() == rb.keys()
        for name, x in ra.items():
            y = rb[name]
            assert x.dtype == y.dtype and x.shape == y.shape, (side, name)
            # bit for bit: NaN equals NaN, -0.0 differs from 0.0
            assert x.tobytes() == y.tobytes(), (side, name, float(np.nanmax(np.abs(x - y))))


#: name -> configuration changes; each scenario (a contact run with a 1 s hold: the wall is met), the
#: couplings at 1 s on the literal wall, the laws on the soft wall, a lossy jittered link.
SHORT = {"hold_s": 1.0}  # a contact run meets its wall at ~12 s, holds 1 s, leaves it
LIT = {"scenario": "contact-stiff-literal", "scenarios": SHORT, "link": {"m2s_delay_s": 1.0, "s2m_delay_s": 1.0}}
CASES: dict[str, dict[str, Any]] = {
    **{
        f"scenario {s}": {"scenario": s, "scenarios": SHORT}
        if s.startswith("contact")
        else {"scenario": s, "duration_s": 6.0}
        for s in SCENARIOS
    },
    **{f"coupling {c}": {**LIT, "coupling": {"kind": c}} for c in COUPLINGS},
    **{
        f"{ctl}+{obs}": {
            "scenario": "contact-soft",
            "scenarios": SHORT,
            "master": {"controller": ctl, "observer": obs},
            "slave": {"controller": ctl, "observer": obs},
        }
        for ctl, obs in (("tsmc", "ndo"), ("pid", "rtob"), ("fntsmc", "rtob"))
    },
    "loss and jitter": {
        "scenario": "contact-stiff",
        "scenarios": SHORT,
        "link": {"m2s_delay_s": 0.1, "s2m_delay_s": 0.1, "loss": 0.1, "jitter_s": 0.02},
    },
}


@needs_numba
@pytest.mark.parametrize("name", list(CASES))
def test_compiled_and_plain_runs_are_bit_identical(name: str) -> None:
    cfg = SimConfig().replace(**CASES[name])
    plain, compiled = _run(cfg, False), _run(cfg, True)
    _same(plain, compiled)
    # and the run did what the case is there for: the arms moved (manual: the hand is held at 0),
    # the wall was met
    if cfg.scenario != "manual":
        assert float(np.max(np.abs(plain.slave["theta_rad"]))) > 0.01
    if "contact" in cfg.scenario:
        assert float(np.max(plain.slave["tau_ext_nm"])) > 0.0


@needs_numba
def test_one_period_over_the_whole_range_of_inputs_is_bit_identical() -> None:
    """The kernel alone against hostile inputs: every load, commands past the limits and NaN, a
    stalled process's 20 ms period, angles either side of the wall."""
    rng = np.random.default_rng(7)
    for load in (NoLoad(), Wall(wall_preset("soft")), Wall(wall_preset("stiff-literal"))):
        rigs = [SimulatedAPAM(rig=RigParams(), load=load, compiled=c) for c in (False, True)]
        for _ in range(400):
            dp = float(rng.choice([rng.uniform(-5, 5), math.nan, math.inf, -math.inf, 0.0, -0.0]))
            dt = float(rng.choice([0.005, 0.001, 0.02]))
            for rig in rigs:
                rig.step(dp, 0.0, dt)
            a, b = rigs[0].truth(), rigs[1].truth()
            assert (a.theta_rad, a.omega_rad_s, a.p1_bar, a.p2_bar, a.tau_ext_nm) == (
                b.theta_rad,
                b.omega_rad_s,
                b.p1_bar,
                b.p2_bar,
                b.tau_ext_nm,
            ), (load, dp, dt)
            assert math.isfinite(a.theta_rad)


def test_the_plain_path_runs_without_numba_and_a_forced_compile_says_why() -> None:
    kernels.forbid()  # what TELEOP_KERNELS=python does, and what a machine without numba has
    try:
        assert not kernels.available()
        with kernels.preferred(True):
            assert kernels.rig_advance() is kernels.advance
            assert SimulatedAPAM()._kernel is kernels.advance
        with pytest.raises(RuntimeError, match="numba is not installed"):
            kernels.rig_advance(compiled=True)
    finally:
        kernels.forbid(False)
    # a rig that does not say runs plain outside a study (a short run or a live station)
    assert SimulatedAPAM()._kernel is kernels.advance


@needs_numba
def test_the_kernels_compile_without_reference_counting() -> None:
    """The choice that made the compiled loop 3-5x faster (``bilateral.kernels.compile_kernel``):
    no reference counting of the arrays a kernel is handed, and so no allocating inside one."""
    import numba

    for fn in (kernels.advance, lockstep._run):
        assert kernels.compiled_once(fn).targetoptions["_nrt"] is False

    def allocates(n: int) -> Any:
        return np.zeros(n)

    with pytest.raises(numba.core.errors.TypingError):
        kernels.compile_kernel(allocates, cache=False)(3)


def test_teleop_kernels_in_the_environment_is_applied_by_the_commands() -> None:
    import subprocess
    import sys

    code = (
        "from services import kernels_env; from bilateral import kernels; kernels_env.apply(); "
        "print(kernels.default(), kernels.available())"
    )
    out = {}
    for mode in ("python", "compiled", ""):
        env = {**__import__("os").environ, kernels.ENV: mode}
        r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
        out[mode] = r.stdout.split()
    assert out["python"] == ["False", "False"]
    assert out[""][0] == "False"
    if kernels.available():
        assert out["compiled"] == ["True", "True"]


def test_an_unknown_load_is_refused_by_name() -> None:
    class Spring:
        def torque(self, t_s: float, theta_rad: float, omega_rad_s: float) -> float:
            return theta_rad

        def stiffness(self) -> float:
            return 1.0

        def damping(self) -> float:
            return 0.0

    rig = SimulatedAPAM(load=Spring(), compiled=False)
    with pytest.raises(TypeError, match="not Spring"):
        rig.step(0.0, 0.0, 0.005)


def _drive_laws(cv, sv, ca, sa, cn, sn, ck, sk, cr, sr, cz, sz, cf, sf, cp, sp, sg, x, out):  # type: ignore[no-untyped-def]
    """Every law kernel a station runs, over a stream of inputs ``x`` (one row per tick: angle,
    torque, reference, its rate and acceleration, a glide offset, the period), one output row per
    tick. Run plain (lists) and compiled (arrays) by the test below."""
    for i in range(x.shape[0]):
        th, tau, ref, rate, acc, offset, dt = x[i, 0], x[i, 1], x[i, 2], x[i, 3], x[i, 4], x[i, 5], x[i, 6]
        om = filters.velocity_step(cv, sv, th, dt)
        est_a = observers.afob_step(ca, sa, th, om, tau, dt)
        est_n = observers.lowpass_step(cn, sn, tau, th, om, dt)
        w = filters.kalman_step(ck[0], ck[1], sk, th, dt)
        est_r = observers.lowpass_step(cr, sr, tau, th, w, dt)
        y = filters.zoh_step(cz, sz, -est_a - est_n)
        py, pv, b0, b1 = filters.zoh_predict(sz, est_r)
        pos, vel, ac = filters.svf_step(cf, sf, False, th, om)
        if offset != 0.0:
            trajectories.glide_start(sg, offset, i * dt)
        g, dg = trajectories.glide_value(sg, i * dt)
        t_f = controllers.fntsmc_step(cp[0], sp[0], th, om, ref + g, rate + dg, acc, est_a)
        t_t = controllers.fntsmc_step(cp[1], sp[1], th, om, ref, rate, acc, est_n)
        t_p = controllers.pid_step(cp[2], sp[2], th, om, ref, rate, dt)
        row = (om, est_a, est_n, w, est_r, y, py, pv, b0, b1, pos, vel, ac, g, dg, t_f, t_t, t_p)
        for j in range(len(row)):
            out[i, j] = row[j]


class _Floats:
    """An array's rows as Python floats (what the plain path computes with in a station)."""

    def __init__(self, x: np.ndarray) -> None:
        self.shape, self._rows = x.shape, x.tolist()

    def __getitem__(self, ij: tuple[int, int]) -> float:
        return float(self._rows[ij[0]][ij[1]])


def _law_inputs(rng: np.random.Generator, n: int) -> np.ndarray:
    t = np.arange(n) * 0.005
    x = np.zeros((n, 7))
    x[:, 0] = 0.4 * np.sin(2.0 * t) + rng.normal(0.0, 1e-3, n)  # an angle, with encoder-like noise
    x[:, 1] = rng.choice([0.0, 3.0, -8.0, 40.0], n) + rng.normal(0.0, 0.5, n)  # torques, some in contact
    x[:, 2] = 0.4 * np.sin(2.0 * t + 0.3) + np.where(rng.random(n) < 0.01, rng.normal(0.0, 0.5, n), 0.0)
    x[:, 3] = 0.8 * np.cos(2.0 * t + 0.3)
    x[:, 4] = -1.6 * np.sin(2.0 * t + 0.3)
    x[:, 5] = np.where(rng.random(n) < 0.005, rng.normal(0.0, 0.3, n), 0.0)  # a glide now and then
    x[:, 6] = rng.choice([0.005, 0.005, 0.005, 0.001, 0.02], n)  # (a stalled tick's long period too)
    x[n - 40, 1] = math.inf  # a torque's inf, then a sensor's NaN: the non-finite paths run too
    x[n - 20, 0] = math.nan
    return x


@needs_numba
def test_the_laws_compiled_and_plain_are_bit_identical_over_hostile_inputs() -> None:
    """The station's laws (:mod:`bilateral.filters`, :mod:`bilateral.observers`,
    :mod:`bilateral.controllers`, :mod:`bilateral.trajectories`) are kernels: run as plain Python
    over lists, and compiled over arrays, the same 4,000 ticks of inputs (noise, steps of the
    reference, glides, contact torques, the period changing, a NaN and an inf) give the same bits."""
    from bilateral.controllers import Fntsmc, Pid, PidParams, SmcParams
    from bilateral.filters import KalmanVelocity, ReferenceFilter, SecondOrderZOH, VelocityEstimator
    from bilateral.model import NominalParams
    from bilateral.observers import Afob, InverseModelLowPass
    from bilateral.trajectories import Glide

    def build() -> list[Any]:
        nom = NominalParams()
        zoh = SecondOrderZOH(0.05, 1.0, 4.0)
        zoh.prepare(0.005)
        svf = ReferenceFilter(40.0)
        svf.prepare(0.005)
        laws = (
            Fntsmc(SmcParams(), nom),
            Fntsmc(SmcParams(), nom, use_observer=False, reaching=False),
            Pid(PidParams(tau_limit_nm=2.0)),
        )
        v, a, k = VelocityEstimator(200.0), Afob(nominal=nom), KalmanVelocity(1.0, 2 * math.pi / 4096)
        n, r = InverseModelLowPass(10.0, nom), InverseModelLowPass(350.0, nom)
        f = svf._svf
        return [
            *(v.wc, v.s, a.c, a.s, n.c, n.s, (k.sigma_a, k.r), k.s, r.c, r.s, zoh.c, zoh.s, f.c, f.s),
            tuple(law.c for law in laws),
            [law.st for law in laws],
            Glide(math.radians(20.0)).s,
        ]

    x = _law_inputs(np.random.default_rng(11), 4000)
    plain_args, compiled_args = build(), build()
    # (the discretised filters' dt stays 5 ms: a compiled tick is prepared for its period; the
    # period itself varies in the inputs for the kernels that take it)
    x[:, 6] = np.where(np.arange(len(x)) % 2 == 0, x[:, 6], 0.005)
    out_plain, out_compiled = np.zeros((len(x), 18)), np.zeros((len(x), 18))
    _drive_laws(*plain_args, _Floats(x), out_plain)
    flat = (isinstance(a, list) and not isinstance(a[0], list) for a in compiled_args)
    arrays = [np.array(a, dtype=np.float64) if f else a for a, f in zip(compiled_args, flat, strict=True)]
    arrays[15] = tuple(np.array(s, dtype=np.float64) for s in compiled_args[15])  # the laws' states
    kernels.compile_kernel(_drive_laws, cache=False)(*arrays, x, out_compiled)
    assert np.isfinite(out_plain[: len(x) - 40]).all()  # finite until the hostile inputs
    assert np.ptp(out_plain[:, 15][: len(x) - 40]) > 1.0  # and the laws did work
    # bit for bit (-0.0 differs from 0.0), except a NaN's sign, which x86 takes from whichever
    # operand the compiler put first (a station never lets a NaN through: it restarts the observer
    # and zeroes a law's NaN torque)
    canonical = [np.where(np.isnan(o), np.nan, o) for o in (out_plain, out_compiled)]
    for j in range(out_plain.shape[1]):
        assert canonical[0][:, j].tobytes() == canonical[1][:, j].tobytes(), j


def _drive_couplings(kind, cm, sm, cs, ss, rows, x, out):  # type: ignore[no-untyped-def]
    """Both halves of one coupling over a stream of peer samples ``rows`` (wire values) and inputs
    ``x`` (has a sample, new, fade, angle, rate, estimate, period, has a prediction, the prediction);
    each tick's outputs and both halves' whole state into a row of ``out``."""
    for i in range(x.shape[0]):
        smp = rows[i]
        has, new, fade = x[i, 0] != 0.0, x[i, 1] != 0.0, x[i, 2]
        th, om, tau, dt = x[i, 3], x[i, 4], x[i, 5], x[i, 6]
        has_pred = x[i, 7] != 0.0
        tau_r = coupling.master_reflect(
            kind, cm, sm, smp, has, new, fade, th, om, tau, dt, has_pred, x[i, 8], x[i, 9], x[i, 10], x[i, 11]
        )
        ref, rate = coupling.slave_reference(kind, cs, ss, smp, new, th, om, tau, dt)
        bounded, lo, hi = coupling.slave_window(cs, ss, th)
        row = (tau_r, ref, rate, 1.0 if bounded else 0.0, lo, hi)
        for j in range(len(row)):
            out[i, j] = row[j]
        for j in range(len(sm)):
            out[i, 6 + j] = sm[j]
        for j in range(len(ss)):
            out[i, 6 + len(sm) + j] = ss[j]


@needs_numba
def test_the_couplings_compiled_and_plain_are_bit_identical_over_hostile_inputs() -> None:
    """Every coupling's two halves (:mod:`bilateral.coupling`) are kernels: plain over lists and
    tuples, compiled over arrays, 3,000 ticks of peer samples (each field over its wire range now
    and then, NaN and inf, the wrong coupling's code, missing and repeated samples) and port inputs
    (contact torques that start and end a fitted wall, a prediction or none) give the same bits:
    every output and every number of both halves' state, each tick."""
    from bilateral.sample import FIELDS, WIRE_RANGE

    rng = np.random.default_rng(5)
    n = 3000
    t = np.arange(n) * 0.005
    rows = np.zeros((n, len(FIELDS)))
    for j, name in enumerate(FIELDS):
        lo, hi = WIRE_RANGE[name]
        typical = {
            "theta_rad": 0.3 * np.sin(t),
            "omega_rad_s": 0.3 * np.cos(t),
            "tau_hat_nm": np.maximum(0, 3 * np.sin(0.5 * t)),
        }
        rows[:, j] = typical.get(name, rng.uniform(0.0, 1.0, n) * min(hi - lo, 1e3) + max(lo, -1e3) / 2)
        wild = rng.random(n) < 0.01
        rows[wild, j] = rng.choice([lo, hi, math.nan, math.inf, -math.inf, 0.0], int(wild.sum()))
    x = np.zeros((n, 12))
    x[:, 0] = rng.random(n) > 0.02
    x[:, 1] = rng.random(n) > 0.2
    x[:, 2] = np.clip(rng.normal(0.9, 0.2, n), 0.0, 1.0)
    x[:, 3] = 0.3 * np.sin(t + 0.1)
    x[:, 4] = 0.3 * np.cos(t + 0.1) + rng.normal(0.0, 0.05, n)
    x[:, 5] = np.where(np.sin(0.5 * t) > 0, 3 * np.sin(0.5 * t), rng.normal(0.0, 0.03, n))  # contacts
    x[:, 6] = 0.005
    x[:, 7] = rng.random(n) > 0.5
    x[:, 8:12] = rng.normal(0.0, 0.3, (n, 4)) * [1.0, 1.0, 1e-4, 1e-2]
    drive = kernels.compile_kernel(_drive_couplings, cache=False)
    for kind in coupling.COUPLINGS:
        params = coupling.CouplingParams(kind=kind)
        code = coupling.CODE[kind]
        for j in range(n):  # mostly this coupling's samples, now and then another's
            rows[j, FIELDS.index("coupling")] = code if rng.random() > 0.05 else rng.integers(0, 4)
        halves = []
        for _ in range(2):
            m = coupling.make(params, "master", tau_max_nm=13.7, rate_nm_s=100.0, damping_nms_rad=1.0)
            s = coupling.make(params, "slave", quantum_rad=2 * math.pi / 4096, joint_k_nm_rad=0.3)
            halves.append((m, s))
        (mp, sp), (mc, sc) = halves
        width = 6 + len(mp.s) + len(sp.s)
        out_plain, out_compiled = np.zeros((n, width)), np.zeros((n, width))
        plain_rows = [tuple(float(v) for v in r) for r in rows]
        _drive_couplings(code, mp.c, mp.s, sp.c, sp.s, plain_rows, _Floats(x), out_plain)
        arr = np.array
        drive(code, mc.c, arr(mc.s, dtype=np.float64), sc.c, arr(sc.s, dtype=np.float64), rows, x, out_compiled)
        assert np.nanmax(out_plain[:, 0]) - np.nanmin(out_plain[:, 0]) > 0.1, kind  # the channel reflected
        if kind == "mmt":  # the slave fitted walls: in contact, its command bounded, a model identified
            assert out_plain[:, 3].any() and out_plain[:, 6 + len(mp.s) + coupling.S_IDENT].any()
        canonical = [np.where(np.isnan(o), np.nan, o) for o in (out_plain, out_compiled)]
        for j in range(width):
            assert canonical[0][:, j].tobytes() == canonical[1][:, j].tobytes(), (kind, j)


def _drive_machines(ls, ac, as_, wt, wv, x, out):  # type: ignore[no-untyped-def]
    """The link and arming machines over a stream of signals ``x`` (fresh or idle, the peer's
    arming code, an alignment error, the valve command, W, the time); their state each tick."""
    for i in range(x.shape[0]):
        now = x[i, 5]
        if x[i, 0] < 0.0:
            linkstate.link_idle(ls)
        else:
            linkstate.link_sample(ls, x[i, 0] != 0.0)
        if x[i, 2] > 6.0:  # an arm request now and then
            arming.arming_arm(as_, now)
        arming.arming_peer(ac, as_, x[i, 1], now, x[i, 6] != 0.0, 0.1)
        arming.arming_aligned(ac, as_, now, x[i, 2])
        arming.arming_watch(ac, as_, wt, wv, now, 0.005, x[i, 3], 3.0, x[i, 4])
        for j in range(len(ls)):
            out[i, j] = ls[j]
        for j in range(len(as_)):
            out[i, len(ls) + j] = as_[j]


@needs_numba
def test_the_link_and_arming_machines_compiled_and_plain_are_bit_identical() -> None:
    """The link machine and the arming machine (its watchdog's energy window included) are kernels:
    plain and compiled, 6,000 ticks of hostile signals (flapping freshness, every peer code, large
    alignment errors, saturated valves, W falling, NaN) take the same transitions on the same ticks."""
    from bilateral.arming import ArmingMachine, ArmingParams

    rng = np.random.default_rng(3)
    n = 6000
    x = np.zeros((n, 7))
    x[:, 0] = rng.choice([1.0, 1.0, 1.0, 0.0, -1.0], n)
    x[:, 1] = rng.choice([0.0, 1.0, 2.0, 2.0, 2.0], n)
    x[:, 2] = rng.normal(0.0, 3.0, n)
    x[:, 3] = rng.choice([0.5, 3.0, -3.0], n)
    x[:, 4] = -np.cumsum(rng.exponential(0.002, n)) + np.where(rng.random(n) < 0.01, math.nan, 0.0)
    x[:, 5] = np.arange(n) * 0.005
    x[:, 6] = rng.random(n) < 0.5
    outs = []
    for compiled in (False, True):
        link = linkstate.LinkMachine()
        arm = ArmingMachine(ArmingParams(mode="explicit", saturation_s=0.05, generated_j=0.2, window_s=0.5))
        arm.arm(0.0)
        out = np.zeros((n, len(link.s) + len(arm.s)))
        if compiled:
            f64 = np.float64
            wt, wv = np.zeros(int(0.5 / 0.005) + 2), np.zeros(int(0.5 / 0.005) + 2)
            drive = kernels.compile_kernel(_drive_machines, cache=False)
            drive(np.array(link.s, f64), arm.c, np.array(arm.s, f64), wt, wv, x, out)
        else:
            arm.wt, arm.wv = [0.0] * 102, [0.0] * 102
            _drive_machines(link.s, arm.c, arm.s, arm.wt, arm.wv, _Floats(x), out)
        outs.append(out)
    changes = outs[0][-1, len(linkstate.LinkMachine().s) + arming.A_CHANGES]
    assert changes > 20, changes  # the arming machine went round many times
    assert outs[0].tobytes() == outs[1].tobytes()


def _same_drops(a: SimResult, b: SimResult) -> None:
    assert {k: dict(v) for k, v in a.drops.items()} == {k: dict(v) for k, v in b.drops.items()}


def _bits(xs: Any) -> list[tuple[type, bytes]]:
    """Each value's type and its bytes (a float's IEEE bits: NaN equals NaN, -0.0 differs from 0.0)."""
    return [(type(x), np.float64(x).tobytes() if isinstance(x, float) else repr(x).encode()) for x in xs]


def _same_logs(a: SimResult, b: SimResult) -> None:
    """What replay needs of each tick (:class:`bilateral.record.TickLog`), the same to the bit: the
    inputs, every sample sent, every new sample received with its stamps, the operations."""
    from bilateral.sample import values

    for side in ("master", "slave"):
        (ia, sa, ra, oa), (ib, sb, rb, ob) = a.logs[side].take(), b.logs[side].take()
        assert len(ia) == len(ib) == len(a.t) and len(sa) == len(sb) == len(a.t), side
        assert [_bits(x) for x in ia] == [_bits(x) for x in ib], side
        assert [(k, _bits(values(x))) for k, x in sa] == [(k, _bits(values(x))) for k, x in sb], side
        assert len(ra) == len(rb) > 0, side
        assert [(r[0], _bits(r[1]), _bits(r[2:])) for r in ra] == [(r[0], _bits(r[1]), _bits(r[2:])) for r in rb], side
        assert repr(oa) == repr(ob) and oa, side


#: The matrix the compiled loop must match: every law x observer x coupling, in a short contact with
#: the literal stiff wall (the push starts at 0.2 s and meets the wall within the run).
QUICK_PUSH = {"push_stiff": {"up_s": 0.2, "down_s": 2.6, "ramp_s": 1.2}}
MATRIX = {
    f"{ctl}+{obs}+{cpl}": {
        "scenario": "contact-stiff-literal",
        "duration_s": 4.0,
        "scenarios": QUICK_PUSH,
        "link": {"m2s_delay_s": 0.05, "s2m_delay_s": 0.05},
        "coupling": {"kind": cpl},
        "master": {"controller": ctl, "observer": obs},
        "slave": {"controller": ctl, "observer": obs},
    }
    for ctl in ("fntsmc", "tsmc", "pid")
    for obs in ("afob", "ndo", "rtob")
    for cpl in COUPLINGS
}


@needs_numba
@pytest.mark.parametrize("name", [n for n in CASES if n != "scenario manual"])
def test_the_compiled_lockstep_run_gives_the_objects_records_bit_for_bit(name: str) -> None:
    """The whole lock-step loop compiled (:mod:`bilateral.lockstep`: both stations, doors, delay
    lines and rigs) against the objects stepping one tick at a time: every record column, every
    drop count, every entry of the replay logs (a recording is written from them), the same to the bit."""
    cfg = SimConfig().replace(**CASES[name])
    objects, compiled = simulate(cfg, compiled=False, keep_log=True), simulate(cfg, compiled=True, keep_log=True)
    _same(objects, compiled)
    _same_drops(objects, compiled)
    _same_logs(objects, compiled)
    assert repr(objects.metrics) == repr(compiled.metrics)  # (NaN where a metric does not apply)


@needs_numba
def test_every_law_observer_and_coupling_runs_compiled_as_the_objects_do() -> None:
    """The matrix of :data:`MATRIX` (3 laws x 3 observers x 4 couplings, a short literal-wall
    contact at 50 ms): the compiled loop's records equal the objects' in every run, and each run
    reached the wall."""
    for name, changes in MATRIX.items():
        cfg = SimConfig().replace(**changes)
        objects, compiled = simulate(cfg, compiled=False), simulate(cfg, compiled=True)
        _same(objects, compiled)
        _same_drops(objects, compiled)
        assert float(np.max(objects.slave["tau_ext_nm"])) > 0.0, name


def test_the_loop_in_plain_python_is_the_objects_run() -> None:
    """The compiled loop's source run as plain Python (what numba compiles) gives the objects' records:
    a failure here is the loop's plumbing, not the compiler."""
    from bilateral import lockstep
    from bilateral.simulator import Simulation

    cfg = SimConfig().replace(**CASES["loss and jitter"])
    sim = Simulation(cfg, keep_log=True)
    lockstep.run(sim, compiled=False)
    objects = simulate(cfg, compiled=False, keep_log=True)
    _same(objects, sim.result())
    _same_logs(objects, sim.result())


def test_the_loops_draws_are_the_lines_own_generator_number_for_number() -> None:
    """The compiled loop takes a delay line's loss and jitter draws from numpy's Mersenne Twister set to
    the line's ``random.Random`` state: the same doubles in the same order, and after the loop the line's
    generator stands where drawing them one by one would have left it (its Gaussian cache kept)."""
    import random

    from bilateral.link import DelayLine, SimClock

    for seed in (0, 1, 7, 2**31 - 1, 123456789):
        for count in (0, 1, 2, 623, 624, 625, 5000):
            line: DelayLine[float] = DelayLine(SimClock(), 0.01, seed=seed)
            line._rng.gauss(0.0, 1.0)  # a cached second Gaussian must survive the hand-over
            reference = random.Random()
            reference.setstate(line._rng.getstate())
            expected = [reference.random() for _ in range(count)]
            assert lockstep._draws(line, count).tolist() == expected
            assert lockstep._draws(line, count).tolist() == expected  # peeking uses nothing up
            lockstep._advance_draws(line, count)
            assert line._rng.getstate() == reference.getstate()
            assert line._rng.gauss(0.0, 1.0) == reference.gauss(0.0, 1.0)


def test_a_run_the_compiled_loop_does_not_take_says_why_and_runs_as_objects() -> None:
    from bilateral import lockstep
    from bilateral.simulator import Simulation

    manual = SimConfig().replace(scenario="manual", duration_s=1.0)
    assert lockstep.unsupported(Simulation(manual)) == "the manual scenario's hand is set live"
    explicit = SimConfig().replace(duration_s=1.0, arming={"mode": "explicit"})
    assert "arming is not auto" in str(lockstep.unsupported(Simulation(explicit)))
    logged = Simulation(SimConfig().replace(duration_s=1.0), keep_log=True)
    assert lockstep.unsupported(logged) is None  # a run that keeps replay logs is compiled too
    with pytest.raises(ValueError, match="manual scenario"):
        Simulation(manual).run(compiled=True) if kernels.available() else lockstep.run(Simulation(manual))
    # where the process prefers compiling, such a run still runs (as objects)
    with kernels.preferred(True):
        assert len(simulate(manual).t) == 200


def test_the_compiled_kernels_cache_follows_every_module_of_the_package(tmp_path: Path) -> None:
    """numba keys its cache by the compiled function's own file: a changed helper in another module
    (a law, the door) would load stale machine code. The cache folder is named by the whole
    package's text instead: the same text, the same folder; one byte changed in any module, another."""
    import shutil

    import bilateral
    from services import kernels_env

    copy = tmp_path / "bilateral"
    shutil.copytree(Path(bilateral.__file__).parent, copy, ignore=shutil.ignore_patterns("__pycache__"))
    here = kernels_env.cache_dir()
    assert kernels_env.cache_dir(copy) == here
    law = copy / "controllers.py"
    law.write_text(law.read_text(encoding="utf-8").replace("tau += tau_hat", "tau += 1.0 * tau_hat"), encoding="utf-8")
    assert kernels_env.cache_dir(copy) != here


def _stepped(cfg: SimConfig, compiled: bool, script: dict[int, list[tuple[str, str, dict[str, Any]]]]) -> Any:
    """The objects stepped tick by tick, as a live station steps them; ``compiled``: each station's
    tick and door as one compiled call (what ``TELEOP_KERNELS=compiled`` makes a station run).
    ``script``: at tick k, the operations a user's requests perform (side, op, args)."""
    from bilateral.simulator import Simulation

    sim = Simulation(cfg)
    if compiled:
        for st in (sim.master, sim.slave):
            st.compile(sim.dt)
            assert st.compiled
        for rx in sim.inbound.values():
            rx.door.compile()
    while sim.k < sim.n:
        for side, op, args in script.get(sim.k, ()):
            sim.perform(side, op, {**args, "now_s": sim.k * sim.dt} if "now_s" in args else args)
        sim.step()
    return sim


def _same_states(a: Any, b: Any) -> None:
    """Every view a status shows, the same to the bit (the states held as arrays read as the lists did)."""
    for x, y in ((a.master, b.master), (a.slave, b.slave)):
        assert dict(x.bank.estimates) == dict(y.bank.estimates)
        assert x.coupling.energy.as_dict() == y.coupling.energy.as_dict()
        assert (x.link, x.link_trips, x.arming.state, x.rtt_s, x.seq, x.catch_ups) == (
            y.link,
            y.link_trips,
            y.arming.state,
            y.rtt_s,
            y.seq,
            y.catch_ups,
        )
        assert type(x.arming.state) is str and type(y.seq) is int and type(y.rtt_s) is float
    for side in ("master", "slave"):
        assert a.inbound[side].drops == b.inbound[side].drops
        assert a.inbound[side].door.freshness.offset_s == b.inbound[side].door.freshness.offset_s


@needs_numba
@pytest.mark.parametrize(
    "name", ["scenario free-space", "coupling wave", "coupling mmt", "pid+rtob", "loss and jitter"]
)
def test_a_station_whose_tick_is_compiled_runs_as_the_objects_do(name: str) -> None:
    """A station's tick and its door compiled (the live stations' ``TELEOP_KERNELS=compiled``): the
    records, drops and every status view equal the plain objects' to the bit."""
    cfg = SimConfig().replace(**CASES[name])
    plain, compiled = _stepped(cfg, False, {}), _stepped(cfg, True, {})
    _same(plain.result(), compiled.result())
    _same_states(plain, compiled)


@needs_numba
def test_a_compiled_station_takes_every_operation_as_the_objects_do() -> None:
    """Operations replace parts mid-run (a law's gains, the coupling, the impedance), disarm and arm,
    and a stall: the compiled station rebuilds its arrays and stays equal to the plain one, bit for
    bit."""
    changes = {
        **CASES["coupling tdpa"],
        "arming": {"mode": "explicit"},
        "scenarios": {"hold_s": 4.0},
    }
    cfg = SimConfig().replace(**changes)
    gains = {"controller": "pid", "observer": "ndo"}
    script: dict[int, list[tuple[str, str, dict[str, Any]]]] = {
        0: [("master", "arm", {"now_s": 0.0}), ("slave", "arm", {"now_s": 0.0})],
        600: [("slave", "apply_side", {"side": gains})],
        1200: [("master", "set_coupling", {"params": {"kind": "wave"}, "now_s": 0.0})],
        1201: [("slave", "set_coupling", {"params": {"kind": "wave"}, "now_s": 0.0})],
        1800: [("master", "set_impedance", {"params": {"k_d": 20.0}, "dt": cfg.dt_s})],
        2400: [("slave", "disarm", {"why": "test", "now_s": 0.0})],
        2600: [("master", "arm", {"now_s": 0.0}), ("slave", "arm", {"now_s": 0.0})],
        3000: [("master", "on_stall", {"now_s": 0.0}), ("slave", "on_stall", {"now_s": 0.0})],
    }
    plain, compiled = _stepped(cfg, False, script), _stepped(cfg, True, script)
    _same(plain.result(), compiled.result())
    _same_states(plain, compiled)
    # and the operations happened: the coupling changed, the arms were re-armed and moved
    assert compiled.master.coupling.name == "wave" and compiled.slave.side.controller == "pid"
    assert compiled.slave.arming.changes >= 4  # aligning, armed, disarmed, aligning again (at least)
    assert float(np.max(np.abs(compiled.result().slave["theta_rad"]))) > 0.01
    # the compiled station held its states as arrays throughout (the parts replaced included)
    assert isinstance(compiled.master.coupling.s, np.ndarray) and isinstance(compiled.slave.controller.st, np.ndarray)


def _blas_pools_after_a_build() -> list[tuple[str, int]]:
    """(In a study's worker) build a run, which loads scipy's linear algebra for a filter's expm; the
    threads each BLAS pool of the process would use."""
    from threadpoolctl import threadpool_info

    from bilateral.simulator import Simulation

    Simulation(SimConfig().replace(duration_s=0.1))
    return [(str(p["filepath"]).rsplit("/", 1)[-1], int(p["num_threads"])) for p in threadpool_info()]


def test_a_study_worker_runs_its_linear_algebra_on_one_thread(monkeypatch: pytest.MonkeyPatch) -> None:
    """A study's worker (the delay map's, the Z-width's, a sweep's) is one core's worth of work: the
    BLAS pools of numpy and scipy (OpenBLAS, a thread per core, spinning ~0.1 s after each use) run
    on its own thread, the one loaded before the worker started (numpy's) and the one loaded after
    (scipy's, by the run's first filter). With the pools left at 2, the spinning took the other
    worker's core and doubled the map's CPU."""
    import concurrent.futures as cf
    import multiprocessing as mp

    from services import kernels_env

    with cf.ProcessPoolExecutor(1, mp_context=mp.get_context("spawn"), initializer=kernels_env.study_worker) as pool:
        pools = pool.submit(_blas_pools_after_a_build).result(timeout=120)
    print(pools)
    assert len(pools) >= 2 and all(n == 1 for _, n in pools), pools
    if (os.cpu_count() or 1) < 2:
        print("one CPU: OpenBLAS has one thread anyway; no unlimited process to compare with")
        return
    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)  # (the suite's own processes set it)
    with cf.ProcessPoolExecutor(1, mp_context=mp.get_context("spawn")) as pool:  # a process left alone has more
        assert any(n > 1 for _, n in pool.submit(_blas_pools_after_a_build).result(timeout=120))
