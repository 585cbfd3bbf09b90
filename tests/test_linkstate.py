"""The link's state machine (bilateral/linkstate.py): its transitions, why, and what a station does
on them."""

from __future__ import annotations

from bilateral.link import Received
from bilateral.linkstate import LOST, OK, WAITING, LinkMachine
from bilateral.sample import Sample
from bilateral.station import SlaveStation


def test_each_transition_is_kept_once_with_its_reason_and_the_trips() -> None:
    m = LinkMachine()
    assert m.state == WAITING and not m.sample(False, 0.0) and m.state == WAITING and m.take() == []
    assert m.sample(True, 1.0) and m.joined and m.state == OK
    assert m.sample(True, 1.1) and not m.joined  # staying ok is no entry
    m.sample(False, 1.2)
    m.sample(False, 1.3)  # staying lost is no transition
    m.sample(True, 1.4)
    m.stall(1.5)
    m.stall(1.6)  # a stall while lost changes nothing
    got = [(t.src, t.dst, t.why, t.t_s, t.trips) for t in m.take()]
    assert got == [
        (WAITING, OK, "fresh", 1.0, 0),
        (OK, LOST, "stale", 1.2, 1),
        (LOST, OK, "fresh", 1.4, 1),
        (OK, LOST, "stalled", 1.5, 2),
    ]
    assert m.take() == [] and m.trips == 2
    assert m.sample(True, 2.0) and m.joined
    m.rejoin()
    assert m.sample(True, 2.1) and m.joined  # asked for: the next fresh sample is an entry
    assert m.sample(True, 2.2) and not m.joined
    m.reset()
    assert (m.state, m.trips) == (WAITING, 0)


def test_the_queue_is_bounded_when_nobody_takes() -> None:
    m = LinkMachine()
    for k in range(1000):
        m.sample(k % 2 == 0, float(k))
    kept = m.take()
    assert len(kept) == 64 and kept[-1].t_s == 999.0 and m.trips == 500


def _rx(seq: int, theta: float, now: float) -> Received[Sample]:
    return Received(Sample(seq, now, theta, 0.0, 0.0, -1, 0.0), arrived_s=now, released_s=now, budget_s=0.0)


def test_the_slave_glides_on_every_entry_into_ok_and_never_jumps() -> None:
    """The slave holds where it is until the link is ok, then glides onto the master's angle; after
    a loss it glides again from where it held (the reference never steps by more than the rate)."""
    st = SlaveStation()
    dt, now, refs = 0.005, 0.0, []
    for k in range(400):
        now = k * dt
        lost = 100 <= k < 200  # samples stop arriving fresh (stamped late)
        rx = _rx(k, 0.3 if k < 150 else -0.2, now - (1.0 if lost else 0.0))
        out = st.step(0.0, 0.0, 0.0, rx, now, dt)
        refs.append(out.ref_rad)
    kinds = [(t.src, t.dst) for t in st.machine.take()]
    assert kinds == [(WAITING, OK), (OK, LOST), (LOST, OK)], kinds
    steps = [abs(b - a) for a, b in zip(refs, refs[1:], strict=False)]
    assert max(steps) < 0.01  # glides: no step of the reference near the 0.5 rad the target moved
    assert st.catch_ups == 0  # the glide paced it, not the catch-up bound (which a jump would meet)
    assert abs(refs[-1] + 0.2) < 0.02  # and arrives
