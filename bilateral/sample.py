"""The control sample each station sends its peer every tick: defined once, here.

Every other place that knows the sample's fields derives them from :class:`Sample`: the wire codec
(``protocol/messages.py``: field order, integer or float, the accepted range), the recordings'
JSON Schemas (``services/recording/schema.py``), replay and the tick log. Adding a field touches this file
and the code that fills and reads it, nothing else.

A field's *wire range* is what the decoder lets through at all (anything outside is malformed);
what is physically plausible for a rig is narrower and is judged by :mod:`bilateral.trust`.
"""

from __future__ import annotations

import dataclasses
import math
import operator
from typing import Any

#: Largest sequence number and epoch on the wire (below 2**53, so JSON readers keep them exact).
SEQ_MAX = 2**53 - 1


def _wire(default: float, lo: float, hi: float, doc: str, unit: str = "") -> Any:
    return dataclasses.field(default=default, metadata={"lo": lo, "hi": hi, "doc": doc, "unit": unit})


@dataclasses.dataclass(slots=True)
class Sample:
    """One tick's sample from a station to its peer (both directions).

    ``t_s`` is the sender's clock and is never compared across hosts; ``epoch`` names the sender's
    run, so a restarted peer is told from a replay of an old one (:mod:`bilateral.trust`).
    """

    seq: int = _wire(0, 0, SEQ_MAX, "sender's sequence number, +1 per tick")
    t_s: float = _wire(0.0, -1e12, 1e12, "sender's monotonic time at sending", "s")
    theta_rad: float = _wire(0.0, -2 * math.pi, 2 * math.pi, "sender's encoder angle", "rad")
    omega_rad_s: float = _wire(0.0, -1e3, 1e3, "sender's filtered velocity", "rad/s")
    tau_hat_nm: float = _wire(0.0, -1e3, 1e3, "sender's selected external-torque estimate (load convention)", "N m")
    echo_seq: int = _wire(-1, -1, SEQ_MAX, "last sequence number the sender received from its peer (-1: none)")
    echo_hold_s: float = _wire(0.0, 0.0, 3600.0, "how long the sender held that sample before sending this one", "s")
    coupling: int = _wire(0, 0, 15, "the sender's coupling (bilateral.coupling.CODE)")
    e_in_j: float = _wire(0.0, 0.0, 1e6, "sender's cumulative energy into the channel at its port", "J")
    e_out_j: float = _wire(0.0, 0.0, 1e6, "sender's cumulative energy out of the channel at its port", "J")
    wave: float = _wire(0.0, -1e4, 1e4, "sender's outgoing wave variable (wave coupling; else 0)", "sqrt(W)")
    tau_r_nm: float = _wire(
        0.0, -1e3, 1e3, "master: the torque the channel applies to it (what the operator is shown)", "N m"
    )
    model_theta_rad: float = _wire(0.0, -2 * math.pi, 2 * math.pi, "slave (mmt): the wall model's angle", "rad")
    model_k_nm_rad: float = _wire(
        0.0, -1e6, 1e6, "slave (mmt): the wall model's stiffness, signed by the wall's side; 0 = no contact", "N m/rad"
    )
    model_b_nms_rad: float = _wire(0.0, 0.0, 1e4, "slave (mmt): the wall model's damping", "N m s/rad")
    epoch: int = _wire(0, 0, SEQ_MAX, "the sender's run: a number it draws at start (0: not given)")
    rx_ok: int = _wire(
        0,
        0,
        1,
        "1 while the sender receives its peer's samples fresh: the other direction's state, as its receiver sees it",
    )
    armed: int = _wire(2, 0, 2, "the sender's arming state (bilateral.arming.CODE: 0 disarmed, 1 aligning, 2 armed)")


#: The fields in wire order.
FIELDS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(Sample))
#: The fields that are integers (the rest are floats).
INT_FIELDS: frozenset[str] = frozenset(f.name for f in dataclasses.fields(Sample) if f.type in ("int", int))
#: The fields' positions in :func:`values` (what a kernel reads a sample by).
(
    I_SEQ,
    I_T,
    I_THETA,
    I_OMEGA,
    I_TAU_HAT,
    I_ECHO_SEQ,
    I_ECHO_HOLD,
    I_COUPLING,
    I_E_IN,
    I_E_OUT,
    I_WAVE,
    I_TAU_R,
    I_MODEL_THETA,
    I_MODEL_K,
    I_MODEL_B,
    I_EPOCH,
    I_RX_OK,
    I_ARMED,
) = range(18)
assert FIELDS.index("armed") == I_ARMED and FIELDS.index("e_in_j") == I_E_IN and len(FIELDS) == 18
#: name -> (lo, hi) accepted on the wire.
WIRE_RANGE: dict[str, tuple[float, float]] = {
    f.name: (f.metadata["lo"], f.metadata["hi"]) for f in dataclasses.fields(Sample)
}
#: name -> (doc, unit).
DOCS: dict[str, tuple[str, str]] = {f.name: (f.metadata["doc"], f.metadata["unit"]) for f in dataclasses.fields(Sample)}


_values = operator.attrgetter(*FIELDS)


def values(s: Sample) -> tuple[Any, ...]:
    """The fields of ``s`` in wire order."""
    out: tuple[Any, ...] = _values(s)
    return out


def from_values(vals: Any) -> Sample:
    """A sample from its fields in wire order (integers where :data:`INT_FIELDS` says); a mapping
    may lack fields (older recordings): those take their defaults, None (NaN recorded) is NaN."""
    if isinstance(vals, dict):
        out = Sample()
        for k in FIELDS:
            if k in vals:
                setattr(out, k, _coerce(k, vals[k]))
        return out
    return Sample(*(_coerce(k, v) for k, v in zip(FIELDS, vals, strict=True)))


def _coerce(name: str, v: Any) -> Any:
    if name in INT_FIELDS:
        return int(v)
    return math.nan if v is None else float(v)
