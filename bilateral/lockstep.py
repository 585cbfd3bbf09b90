"""The lock-step run compiled: both stations, both rigs, both doors and both delay lines in one kernel.

:class:`bilateral.simulator.Simulation` steps objects: a station's tick is :func:`bilateral.station.
master_step` or :func:`bilateral.station.slave_step`, the door's :func:`bilateral.trust.door_check`,
the rig's :func:`bilateral.kernels.advance` with its :func:`bilateral.plant.sensors`, each called by
its class. :func:`run` calls the same kernels on the same numbers from one compiled loop (numba,
cached, no fastmath), in the order the objects do, and hands the states back to the objects at the
end: the records are the same to the bit (``tests/test_kernels.py`` runs every scenario, coupling,
law and observer, and a lossy jittered link, both ways). What the loop adds of its own is the
plumbing between the kernels: the delay line's queue (its release times are
:func:`bilateral.link.release_time`, its draws the line's own generator's, drawn beforehand), the
rig's clock, the record's row.

:func:`unsupported` says which runs it does not take (the object path runs them): journaled
operations after the start, a plant other than the simulated rig, arming other than
``auto`` (its transitions are worded by the class, tick by tick), the manual scenario (its hand is
set live).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from . import kernels
from .arming import A_LOGGED
from .environment import Operator, PushIntent, push_intent
from .kernels import HAND, cmin
from .link import RELEASE_TOLERANCE_S, Received, release_time
from .plant import Shifted, SimulatedAPAM, sensors, valve
from .record import FIELDS as RECORD_FIELDS
from .record import TickLog
from .sample import FIELDS as SAMPLE_FIELDS
from .sample import I_THETA, Sample, from_values, values
from .sample import INT_FIELDS as SAMPLE_INT_FIELDS
from .scenarios import ChirpIntent, ChirpParams, chirp, zero_reference
from .station import X_ARMING, Station, master_step, slave_step
from .trust import D_ARRIVAL, REASONS, door_check

if TYPE_CHECKING:
    from .simulator import Simulation

# a rig's state in the loop: angle, rate, pressures, its time, the held command, the last read,
# the external torque, the hand's intended angle (NaN: no hand)
R_TH, R_OM, R_P1, R_P2, R_T, R_DP, R_READ, R_TAU_EXT, R_INTENT = range(9)
# a delay line's state: the last release, the queue's head and count, the newest released sample
# (whether, arrived, released), samples arrived and lost, draws used, samples the door let in
Q_LAST, Q_HEAD, Q_COUNT, Q_HAS, Q_ARRIVED_S, Q_RELEASED_S, Q_ARRIVED, Q_LOST, Q_DRAWS, Q_RECEIVED = range(10)
# intents: none, a push, the chirp
I_NONE, I_PUSH, I_CHIRP = 0, 1, 2
HAND_ROWS = 64  # a period's RK4 substeps with the hand on (2 at 5 ms; a stall's 4 periods: 8)


def _intent(kind: int, c: tuple[float, float, float, float, float], t_s: float) -> tuple[float, float]:
    """The hand's intent at ``t_s``: a push (:class:`PushIntent`) or the chirp (:class:`ChirpIntent`)."""
    if kind == I_PUSH:
        return push_intent((c[0], c[1], c[2], c[3]), t_s)
    th, dth, _ = chirp(c, t_s)
    return th, dth


def _rig_tick(
    kind: Any, c: Any, sc: Any, st: Any, hand: Any, ik: Any, ic: Any, it0: Any, max_adv: Any, now: Any
) -> Any:
    """:meth:`SimulatedAPAM.read` on the loop's numbers: advance to ``now`` under the held command."""
    elapsed = cmin(now - st[R_READ], max_adv)
    st[R_READ] = now
    if elapsed > 0.0:
        th, om = st[R_TH], st[R_OM]
        if kind == HAND:  # the hand's intent at every RK4 stage, asked in the order the stages run
            n = kernels.substeps(kind, c, th, om, elapsed)
            h = elapsed / n
            t0 = st[R_T]
            for i in range(n):
                ti = i * h
                tm, te = ti + 0.5 * h, ti + h
                a, b = _intent(ik, ic, (t0 + ti) - it0)
                d, e = _intent(ik, ic, (t0 + tm) - it0)
                f, g = _intent(ik, ic, (t0 + tm) - it0)
                x, y = _intent(ik, ic, (t0 + te) - it0)
                hand[i, 0], hand[i, 1], hand[i, 2], hand[i, 3] = a, b, d, e
                hand[i, 4], hand[i, 5], hand[i, 6], hand[i, 7] = f, g, x, y
        th, om, p1, p2 = kernels.advance(kind, c, hand, th, om, st[R_P1], st[R_P2], st[R_DP], 0.0, elapsed)
        st[R_T] += elapsed
        st[R_TH], st[R_OM], st[R_P1], st[R_P2] = th, om, p1, p2
        thi, omi = 0.0, 0.0
        if kind == HAND:
            thi, omi = _intent(ik, ic, st[R_T] - it0)
            st[R_INTENT] = thi
        st[R_TAU_EXT] = 0.0 + kernels._load(kind, c, th, om, thi, omi)
    return sensors(sc, st[R_TH], st[R_P1], st[R_P2])


def _poll(q_rel: Any, q_arr: Any, q_rows: Any, qs: Any, newest: Any, now: Any, tol: Any) -> Any:
    """:meth:`DelayLine.latest`: the newest sample released by ``now`` into ``newest``; whether one
    was released (a new newest)."""
    due = now + tol
    cap = q_rel.shape[0]
    head, count = int(qs[Q_HEAD]), int(qs[Q_COUNT])
    got = -1
    while count > 0 and q_rel[head] <= due:
        got = head
        head = (head + 1) % cap
        count -= 1
    if got >= 0:
        for j in range(len(newest)):
            newest[j] = q_rows[got, j]
        qs[Q_HAS], qs[Q_ARRIVED_S], qs[Q_RELEASED_S] = 1.0, q_arr[got], q_rel[got]
    qs[Q_HEAD], qs[Q_COUNT] = float(head), float(count)
    return got >= 0


def _accept(
    dc: Any,
    fc: Any,
    ds: Any,
    fs: Any,
    wave_b: Any,
    k_max: Any,
    drops: Any,
    q_rel: Any,
    q_arr: Any,
    q_rows: Any,
    qs: Any,
    lc: Any,
    draws: Any,
    row: Any,
    arrived: Any,
) -> Any:
    """:meth:`Receiver.accept`: the door, then :meth:`DelayLine.send` (``lc``: delay, jitter, loss)."""
    r = door_check(dc, fc, ds, fs, row, arrived, wave_b, k_max)
    if r != 0:
        drops[r] += 1.0
        return
    qs[Q_RECEIVED] += 1.0
    now = ds[D_ARRIVAL]  # a sample that waited in a queue is as old as it is
    qs[Q_ARRIVED] += 1.0
    delay, jitter, loss = lc[0], lc[1], lc[2]
    i = int(qs[Q_DRAWS])
    if loss > 0.0:
        u = draws[i]
        i += 1
        if u < loss:
            qs[Q_LOST] += 1.0
            qs[Q_DRAWS] = float(i)
            return
    u = 0.0
    if jitter > 0.0:
        u = draws[i]
        i += 1
    qs[Q_DRAWS] = float(i)
    release = release_time(now, delay, jitter, u, qs[Q_LAST])
    qs[Q_LAST] = release
    cap = q_rel.shape[0]
    k = (int(qs[Q_HEAD]) + int(qs[Q_COUNT])) % cap
    q_rel[k], q_arr[k] = release, now
    for j in range(len(row)):
        q_rows[k, j] = row[j]
    qs[Q_COUNT] += 1.0


def _record(rec: Any, k: Any, now: Any, rs: Any, meas: Any, out: Any, dp: Any, peer_theta: Any, applied: Any) -> Any:
    """The tick's row of :data:`bilateral.record.FIELDS` (as :meth:`bilateral.record.Record.add`)."""
    row = (
        now, rs[R_TH], meas[0], out[0], out[1], out[2], rs[R_INTENT], out[3], out[4], out[5], out[6], rs[R_TAU_EXT],
        out[7], dp, rs[R_P1], rs[R_P2], peer_theta, out[8], out[9], out[10], out[11], out[12], out[13], out[14],
        out[15], out[16], out[17], out[18], applied, out[19],
    )  # fmt: skip
    for j in range(len(row)):
        rec[k, j] = row[j]


def _before(rig: Any, q: Any, now: Any, tol: Any) -> Any:
    """A tick's start: the rig read (advanced to now), the newest sample the line released (and
    whether it is new this tick)."""
    kind, c, sc, rs, hand, ik, ic, it0, max_adv, _ = rig
    meas = _rig_tick(kind, c, sc, rs, hand, ik, ic, it0, max_adv, now)
    _, _, _, _, _, _, _, q_rel, q_arr, q_rows, qs, _, _, newest = q
    return meas, _poll(q_rel, q_arr, q_rows, qs, newest, now, tol)


def _log(lg: Any, k: Any, meas: Any, so: Any, fresh: Any, q: Any) -> Any:
    """:meth:`bilateral.record.TickLog.add`'s numbers: the tick's measurement and the sample sent;
    the received sample when a new one was released (its row: the tick, its values, its arrival,
    release and budget)."""
    inputs, sent, received, count = lg
    inputs[k, 0], inputs[k, 1], inputs[k, 2] = meas[0], meas[1], meas[2]
    for j in range(len(so)):
        sent[k, j] = so[j]
    if fresh:
        i = int(count[0])
        newest, qs, lc = q[13], q[10], q[11]
        received[i, 0] = k
        for j in range(len(newest)):
            received[i, 1 + j] = newest[j]
        w = len(newest)
        received[i, w + 1], received[i, w + 2], received[i, w + 3] = qs[Q_ARRIVED_S], qs[Q_RELEASED_S], lc[0] + lc[1]
        count[0] += 1.0


def _after(
    rig: Any, peer_q: Any, rec: Any, k: Any, now: Any, transport: Any, meas: Any, out: Any, so: Any, dp: Any, q: Any
) -> Any:
    """A tick's end: the command applied, the sample sent through the peer's door, the row recorded."""
    rs, lim = rig[3], rig[9]
    applied = valve(dp, lim)
    rs[R_DP] = applied
    dc, fc, ds, fs, wb, km, drops, q_rel, q_arr, q_rows, qs, lc, draws, _ = peer_q
    _accept(dc, fc, ds, fs, wb, km, drops, q_rel, q_arr, q_rows, qs, lc, draws, so, now + transport)
    newest, has = q[13], q[10][Q_HAS] != 0.0
    peer_theta = newest[I_THETA] if has else math.nan
    _record(rec, k, now, rs, meas, out, dp, peer_theta, applied)


def _run(
    n: Any,
    dt: Any,
    transport: Any,
    tol: Any,
    m: Any,
    s: Any,
    mq: Any,
    sq: Any,
    mrig: Any,
    srig: Any,
    ref: Any,
    rec_m: Any,
    rec_s: Any,
    keep: Any,
    log_m: Any,
    log_s: Any,
) -> Any:
    """Ticks 0..n-1 of both sides, master first (its sample reaches the slave's line in the same tick).

    ``m``, ``s``: each station's (constants, parts' constants, states, output row, sample row);
    ``mq``, ``sq``: each station's inbound (door, freshness, the coupling's wave b and wall k_max,
    drops, the queue, the line's settings and draws, the newest sample); ``mrig``, ``srig``: each
    rig's (kind, constants, sensors, state, hand rows, intent and its start, max advance, valve limit); ``ref``:
    the master's task (kind: 0 home, 1 the chirp; its constants; its start); ``keep``: fill each
    side's replay log (``log_m``, ``log_s``: :func:`_log`'s arrays)."""
    rk, rc, t0 = ref
    mkc, mpc, mxs, mout, mso = m
    skc, spc, sxs, sout, sso = s
    for k in range(n):
        now = k * dt
        # the master
        meas, fresh = _before(mrig, mq, now, tol)
        qs, lc, newest = mq[10], mq[11], mq[13]
        th, dth, ddth = chirp(rc, now - t0) if rk == 1 else (0.0, 0.0, 0.0)
        dp = master_step(
            mkc, mpc, mxs, newest, qs[Q_HAS] != 0.0, qs[Q_ARRIVED_S], qs[Q_RELEASED_S], lc[0] + lc[1],
            meas[0], meas[1], meas[2], now, dt, th, dth, ddth, mout, mso,
        )  # fmt: skip
        mxs[X_ARMING][A_LOGGED] = 0.0  # (arming is auto: nothing for the class to word)
        if keep:
            _log(log_m, k, meas, mso, fresh, mq)
        _after(mrig, sq, rec_m, k, now, transport, meas, mout, mso, dp, mq)
        # the slave
        meas, fresh = _before(srig, sq, now, tol)
        qs, lc, newest = sq[10], sq[11], sq[13]
        dp = slave_step(
            skc, spc, sxs, newest, qs[Q_HAS] != 0.0, qs[Q_ARRIVED_S], qs[Q_RELEASED_S], lc[0] + lc[1],
            meas[0], meas[1], meas[2], now, dt, sout, sso,
        )  # fmt: skip
        sxs[X_ARMING][A_LOGGED] = 0.0
        if keep:
            _log(log_s, k, meas, sso, fresh, sq)
        _after(srig, mq, rec_s, k, now, transport, meas, sout, sso, dp, sq)


def _kernel(compiled: bool) -> Any:
    return kernels.compiled_once(_run) if compiled else _run


def unsupported(sim: Simulation) -> str | None:
    """Why :func:`run` cannot take ``sim`` (None: it can)."""
    if sim.k != 0:
        return "the run has started"
    if sim.config.arming.mode != "auto":
        return "arming is not auto (its transitions are worded tick by tick)"
    if sim.scenario.name == "manual":
        return "the manual scenario's hand is set live"
    for side, plant in (("master", sim.master_plant), ("slave", sim.slave_plant)):
        if type(plant) is not SimulatedAPAM:
            return f"the {side}'s plant is not the simulated rig"
        if isinstance(plant.load, Operator) and not isinstance(_intent_of(plant.load), PushIntent | ChirpIntent):
            return f"the {side}'s hand follows an intent the loop does not know"
    ref = sim.master.reference
    if ref is not zero_reference and not isinstance(ref, ChirpParams):
        return "the master's task is neither the chirp nor home"
    return None


def _intent_of(load: Operator) -> Any:
    """The intent behind a rig's hand (the world shifts its time: :class:`bilateral.plant.Shifted`)."""
    return load.intent.intent if isinstance(load.intent, Shifted) else load.intent


def _intent_start(load: Operator) -> float:
    """When the hand's intent starts, on the rig's clock."""
    return float(load.intent.t0_s) if isinstance(load.intent, Shifted) else 0.0


def _floats(x: Any) -> list[float]:
    """An array's values as Python floats (a list's as they are)."""
    out: list[float] = x.tolist() if isinstance(x, np.ndarray) else [float(v) for v in x]
    return out


def _f64(x: Any) -> np.ndarray:
    return np.array(x, dtype=np.float64)


def run(sim: Simulation, compiled: bool = True) -> None:
    """Step ``sim`` to its end in one loop of the station, door and rig kernels (``compiled``:
    numba's compilation of it; False: the same loop in plain Python, for the test). The objects'
    states are theirs again afterwards, the records and drop counts filled; what a delay line still
    held at the end is gone with the run.

    Raises:
        ValueError: :func:`unsupported` says why this run cannot.
    """
    why = unsupported(sim)
    if why is not None:
        raise ValueError(f"the compiled lock-step run cannot take this run: {why}")
    n, dt = sim.n, sim.dt
    arr: Any = _f64 if compiled else (lambda x: x)
    stations: list[Station] = [sim.master, sim.slave]
    plants: list[SimulatedAPAM] = [sim.master_plant, sim.slave_plant]  # type: ignore[list-item]  # (unsupported)
    args, states = [], []
    for st in stations:
        kc, pc, xs = st.kernel_args(dt)
        xs_run = tuple(arr(x) for x in xs)
        states.append((xs, xs_run))
        args.append((kc, pc, xs_run, arr(st._out), arr(st._sample_out)))
    inbound: list[Any] = []
    for st, side in zip(stations, ("master", "slave"), strict=True):
        rx = sim.inbound[side]
        door, line, c = rx.door, rx.line, st.coupling_params
        qs = [line._last_release, 0.0, 0.0, 0.0, 0.0, 0.0, float(line.arrived), float(line.lost), 0.0, 0.0]
        width = len(SAMPLE_FIELDS)
        inbound.append(
            (
                door.c,
                door.freshness.c,
                arr(door.s),
                arr(door.freshness.s),
                float(c.wave.b_nms_rad),
                float(c.mmt.k_max_nm_rad),
                np.zeros(len(REASONS)),
                np.zeros(n + 1),
                np.zeros(n + 1),
                np.zeros((n + 1, width)),
                arr(qs),
                (float(line.delay_s), float(line.jitter_s), float(line.loss)),
                _draws(line, ((line.loss > 0.0) + (line.jitter_s > 0.0)) * (n + 1)),  # (what a send draws)
                np.zeros(width),
            )
        )
    rigs = []
    for plant in plants:
        kind, consts = plant._constants()
        ik, ic = I_NONE, (0.0,) * 5
        hand = plant.load if isinstance(plant.load, Operator) else None
        if hand is not None:
            intent = _intent_of(hand)
            if isinstance(intent, PushIntent):
                ik, ic = I_PUSH, (*intent.consts, 0.0)
            else:
                ik, ic = I_CHIRP, intent.chirp.consts
        rs = [plant.theta, plant.omega, plant.p1, plant.p2, plant.t_s, plant._dp, plant._last_read_s, plant.tau_ext]
        rs.append(hand.intent_rad if hand is not None else math.nan)
        hands = np.zeros((HAND_ROWS, 8))
        lim = float(plant.nominal.dp_max_bar)
        it0 = _intent_start(hand) if hand is not None else 0.0
        rigs.append((kind, consts, plant.sensor_c, arr(rs), hands, ik, ic, it0, float(plant.max_advance_s), lim))
    master = sim.master
    chirped = isinstance(master.reference, ChirpParams)
    task: Any = master.reference
    ref = (1 if chirped else 0, task.consts if chirped else (0.0,) * 5, float(master.t0_s))
    recs = np.zeros((n, len(RECORD_FIELDS))), np.zeros((n, len(RECORD_FIELDS)))
    transport = float(sim.config.link.transport_s)
    keep = bool(sim.logs)
    width, rows = len(SAMPLE_FIELDS), n if keep else 0
    logs = [(np.zeros((rows, 3)), np.zeros((rows, width)), np.zeros((rows, width + 4)), np.zeros(1)) for _ in range(2)]
    _kernel(compiled)(n, dt, transport, RELEASE_TOLERANCE_S, *args, *inbound, *rigs, ref, *recs, keep, *logs)
    # the states are the objects' again
    for (xs, xs_run), st, (_, _, _, out, so) in zip(states, stations, args, strict=True):
        for a, b in zip(xs, xs_run, strict=True):
            a[:] = _floats(b)
        st._out[:] = _floats(out)
        st._sample_out[:] = _floats(so)
    for side, q in zip(("master", "slave"), inbound, strict=True):
        rx = sim.inbound[side]
        door, line = rx.door, rx.line
        door.s[:] = _floats(q[2])
        door.freshness.s[:] = _floats(q[3])
        qs, newest = q[10], q[13]
        for reason, count in zip(REASONS, q[6], strict=True):
            if count:
                rx.drops[reason] += int(count)
        rx.received += int(qs[Q_RECEIVED])
        line.arrived, line.lost = int(qs[Q_ARRIVED]), int(qs[Q_LOST])
        line._last_release = float(qs[Q_LAST])
        _advance_draws(line, int(qs[Q_DRAWS]))
        line._queue.clear()
        if qs[Q_HAS]:
            vals: list[Any] = _floats(newest)
            for i, name in enumerate(SAMPLE_FIELDS):
                if name in SAMPLE_INT_FIELDS:
                    vals[i] = int(vals[i])
            budget = line.delay_s + line.jitter_s
            line._newest = Received(Sample(*vals), float(qs[Q_ARRIVED_S]), float(qs[Q_RELEASED_S]), budget)
    for plant, rig in zip(plants, rigs, strict=True):
        rs = _floats(rig[3])
        plant.theta, plant.omega, plant.p1, plant.p2 = rs[R_TH], rs[R_OM], rs[R_P1], rs[R_P2]
        plant.t_s, plant._dp, plant._last_read_s, plant.tau_ext = rs[R_T], rs[R_DP], rs[R_READ], rs[R_TAU_EXT]
        if isinstance(plant.load, Operator):
            plant.load.intent_rad = rs[R_INTENT]
    for side, table in zip(("master", "slave"), recs, strict=True):
        sim.records[side].load(table)
    if keep:
        for side, lg in zip(("master", "slave"), logs, strict=True):
            _fill_log(sim.logs[side], lg, dt)
    sim.clock.t_s = (n - 1) * dt if n else 0.0
    sim.k = n


def _fill_log(log: TickLog, lg: Any, dt: float) -> None:
    """A side's :class:`TickLog` as the objects' ticks fill it, from the loop's arrays: the journal's
    operations (all done before tick 0), each tick's inputs and sample sent, each new sample received."""
    inputs, sent, received, count = (x.tolist() for x in lg)
    log.ops_before(0)
    log.inputs.extend((k, k * dt, dt, th, p1, p2) for k, (th, p1, p2) in enumerate(inputs))
    log.sent.extend((k, from_values(row)) for k, row in enumerate(sent))
    w = len(SAMPLE_FIELDS)
    for row in received[: int(count[0])]:
        s = from_values(row[1 : w + 1])
        log.received.append((int(row[0]), values(s), row[w + 1], row[w + 2], row[w + 3]))
        log._last = (s, row[w + 3])


def _twister(line: Any) -> np.random.RandomState:
    """The line's generator as numpy's legacy one: the same Mersenne Twister, making a double from
    two words as ``random.random`` does (``a >> 5``, ``b >> 6``, over 2**53), so the same numbers."""
    internal = line._rng.getstate()[1]
    mt = np.random.RandomState()
    key = np.array(internal[:-1], dtype=np.uint32)
    mt.set_state({"bit_generator": "MT19937", "state": {"key": key, "pos": internal[-1]}, "has_gauss": 0, "gauss": 0.0})
    return mt


def _draws(line: Any, count: int) -> np.ndarray:
    """The next ``count`` draws of the line's generator, without using them up."""
    out: np.ndarray = _twister(line).random_sample(count)
    return out


def _advance_draws(line: Any, used: int) -> None:
    """Use up the ``used`` draws the loop took of the line's generator."""
    mt = _twister(line)
    mt.random_sample(used)
    state = mt.get_state(legacy=False)["state"]
    version, _, gauss = line._rng.getstate()
    line._rng.setstate((version, (*(int(k) for k in state["key"]), int(state["pos"])), gauss))


# the loop's parts (compiled into it)
_PARTS: tuple[Any, ...] = (_intent, _rig_tick, _poll, _accept, _record, _log)
for _part in _PARTS:
    kernels.jitable(_part)
for _part in (_before, _after):
    kernels.inlined(_part)
