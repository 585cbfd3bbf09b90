"""The per-tick record of one station: one schema for the simulator, the stations and their users.

Every tick each station appends one row, written by :meth:`Record.add` in both modes, so the
lock-step simulator's results, the networked stations' telemetry and the metrics of
:mod:`bilateral.metrics` all speak the same names (with their units). NaN means "not applicable":
the slave has no theta_d, a real rig has no true torque.
"""

from __future__ import annotations

import math

import numpy as np

from .link import Received
from .observers import OBSERVERS
from .plant import Measurement, Truth
from .sample import Sample, values
from .station import StepOutput

#: Field name -> what it is. The names carry their units.
FIELDS: dict[str, str] = {
    "t_s": "station time [s]",
    "theta_rad": "true joint angle where the rig knows it, else the encoder's",
    "theta_enc_rad": "encoder angle, as the station sees it",
    "omega_rad_s": "the station's filtered velocity",
    "ref_rad": "the station's own position reference (master: theta_d or theta_mf; slave: received theta_m)",
    "theta_d_rad": "the master's task reference theta_d (NaN on the slave)",
    "intent_rad": "the simulated operator's intended angle (NaN without a simulated hand)",
    "tau_hat_nm": "the selected external-torque estimate (load convention)",
    **{f"est_{n}_nm": f"the {n.upper()} estimate (all three run on the same data)" for n in OBSERVERS},
    "tau_ext_nm": "true external torque (simulated rig; NaN on a real one)",
    "tau_cmd_nm": "torque the controller commanded",
    "delta_p_bar": "commanded pressure difference (clamped)",
    "p1_bar": "muscle 1 pressure (true where known, else measured)",
    "p2_bar": "muscle 2 pressure (true where known, else measured)",
    "peer_theta_rad": "the newest peer sample's angle (NaN before the first)",
    "peer_tau_nm": "master: the reflected tau_hat_sd after the watchdog's fade; slave: the received tau_hat_md",
    "fade": "master: the reflected force's fade factor 0..1 (NaN on the slave)",
    "rtt_s": "measured round-trip time (NaN before the first echo)",
    "link_ok": "1 while the peer's samples are fresh, else 0",
    "port_omega_rad_s": "the coupling's port velocity (master: its impedance filter's or sensor's; slave: "
    "the velocity reference omega_sd the channel hands it)",
    "e_in_j": "cumulative energy into the channel at this station's port",
    "e_out_j": "cumulative energy out of the channel at this station's port",
    "w_j": "the passivity observer W (newest peer E_in - own E_out)",
    "pc_j": "energy the passivity controller (tdpa) has dissipated at this port",
    "model_k_nm_rad": "mmt wall stiffness (slave: fitted and sent; master: rendered), signed by side; 0 = none",
    "model_theta_rad": "mmt wall angle (slave: fitted and sent; master: rendered); meaningful where model_k is not 0",
    "delta_p_applied_bar": "pressure difference the plant says it applied (its own limit; NaN where it does not say)",
    "armed": "the station's arming state (bilateral.arming.CODE: 0 disarmed, 1 aligning, 2 armed)",
}

#: Fields a recording made before they existed lacks (read as NaN).
OPTIONAL_FIELDS = frozenset({"delta_p_applied_bar", "armed"})  # (older recordings lack them)


_INDEX = {name: i for i, name in enumerate(FIELDS)}

#: The fields that are angles [rad] (shown in degrees at the edges); ``model_k_nm_rad`` is N m per
#: rad, a stiffness, and stays as it is.
ANGLE_FIELDS = frozenset(n for n in FIELDS if n.endswith("_rad") and not n.endswith("_nm_rad"))


class Record:
    """Rows of :data:`FIELDS`, appended a tick at a time.

    Each tick is one list in :data:`FIELDS` order (one allocation and one append: cheap in a
    control loop); the columns are built when asked for (:attr:`rows`, :meth:`arrays`, or by
    whoever receives :meth:`take`'s batch: a station's telemetry thread and recording process).
    """

    def __init__(self) -> None:
        self._ticks: list[list[float]] = []
        self._table: np.ndarray | None = None  # rows loaded at once (:meth:`load`), before the ticks

    def load(self, table: np.ndarray) -> None:
        """Rows of :data:`FIELDS` made elsewhere (the compiled lock-step run), before any tick added."""
        assert table.ndim == 2 and table.shape[1] == len(FIELDS) and not self._ticks
        self._table = table

    def _all(self) -> list[list[float]]:
        if self._table is not None:
            self._ticks = self._table.tolist() + self._ticks
            self._table = None
        return self._ticks

    def add(
        self,
        t_s: float,
        meas: Measurement,
        truth: Truth | None,
        rx: Received[Sample] | None,
        out: StepOutput,
        applied_bar: float = math.nan,
        intent_rad: float = math.nan,
    ) -> None:
        """Append one tick: the plant's reading (``truth`` None on a real rig), the newest received
        sample, the station's output, what the plant applied and the simulated hand's intent."""
        peer = rx.sample if rx is not None else None
        state = truth if truth is not None else meas  # the true state where the rig knows it
        self._ticks.append(
            [
                t_s,
                state.theta_rad,
                meas.theta_rad,
                out.omega_rad_s,
                out.ref_rad,
                out.theta_d_rad,
                intent_rad,
                out.tau_hat_nm,
                out.est_afob_nm,
                out.est_ndo_nm,
                out.est_rtob_nm,
                truth.tau_ext_nm if truth is not None else math.nan,
                out.tau_cmd_nm,
                out.delta_p_bar,
                state.p1_bar,
                state.p2_bar,
                peer.theta_rad if peer is not None else math.nan,
                out.peer_tau_nm,
                out.fade,
                out.rtt_s,
                out.link_ok,
                out.port_omega_rad_s,
                out.e_in_j,
                out.e_out_j,
                out.w_j,
                out.pc_j,
                out.model_k_nm_rad,
                out.model_theta_rad,
                applied_bar,
                out.armed,
            ]
        )

    @property
    def rows(self) -> dict[str, list[float]]:
        """The ticks so far as columns, by field name."""
        return columns(self._all())

    def take(self) -> list[list[float]]:
        """Hand over the ticks so far, one list per tick (no copy), and start empty; the receiver
        makes the columns (:func:`columns`), so a station's loop does no more than swap a list."""
        ticks, self._ticks = self._all(), []
        return ticks

    def arrays(self) -> dict[str, np.ndarray]:
        """The rows as float64 arrays."""
        if self._table is not None and not self._ticks:
            table = self._table
        elif not self._all():
            return {name: np.zeros(0) for name in FIELDS}
        else:
            table = np.asarray(self._ticks, dtype=float)
        assert table.shape[1] == len(FIELDS), "a row per tick has every field, in FIELDS order"
        return {name: np.ascontiguousarray(table[:, i]) for i, name in enumerate(FIELDS)}


def columns(ticks: list[list[float]]) -> dict[str, list[float]]:
    """Ticks as handed over by :meth:`Record.take` -> columns by field name."""
    if not ticks:
        return {name: [] for name in FIELDS}
    return {name: list(col) for name, col in zip(FIELDS, zip(*ticks, strict=True), strict=True)}


class TickLog:
    """What replay needs of each tick, beside the :class:`Record` row: the station's inputs (its
    clock, the measurement), the newest received sample whenever it changes (with its arrival,
    release and budget stamps), the sample sent, and the journal's operations done before the step.

    Appended by the same code in the simulator and the stations; :meth:`take` hands over a batch.
    """

    def __init__(self) -> None:
        self.journal: list[tuple[str, dict[str, object]]] = []  # filled by bilateral.journal.perform
        self._clear()
        self._last: tuple[object, float] | None = None

    def _clear(self) -> None:
        self.inputs: list[tuple[int, float, float, float, float, float]] = []
        self.sent: list[tuple[int, Sample]] = []
        self.received: list[tuple[int, tuple[float, ...], float, float, float]] = []
        self.ops: list[tuple[int, str, dict[str, object]]] = []

    def ops_before(self, tick: int) -> None:
        """The journal's entries so far happened before ``tick``'s step."""
        if self.journal:
            self.ops.extend((tick, op, args) for op, args in self.journal)
            self.journal.clear()

    def add(
        self, tick: int, now_s: float, dt: float, meas: Measurement, rx: Received[Sample] | None, sent: Sample
    ) -> None:
        """This tick's inputs and output (call after the step)."""
        self.inputs.append((tick, now_s, dt, meas.theta_rad, meas.p1_bar, meas.p2_bar))
        self.sent.append((tick, sent))
        if rx is not None and (self._last is None or self._last[0] is not rx.sample or self._last[1] != rx.budget_s):
            s = rx.sample
            self.received.append((tick, values(s), rx.arrived_s, rx.released_s, rx.budget_s))
            self._last = (rx.sample, rx.budget_s)

    def take(
        self,
    ) -> tuple[
        list[tuple[int, float, float, float, float, float]],
        list[tuple[int, Sample]],
        list[tuple[int, tuple[float, ...], float, float, float]],
        list[tuple[int, str, dict[str, object]]],
    ]:
        """(inputs, sent, received, ops) so far; starts empty."""
        out = (self.inputs, self.sent, self.received, self.ops)
        self._clear()
        return out
