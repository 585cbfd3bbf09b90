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
from .station import Sample, Station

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
}


class Record:
    """Rows of :data:`FIELDS`, appended a tick at a time (plain lists: cheap in a control loop)."""

    def __init__(self) -> None:
        self.rows: dict[str, list[float]] = {name: [] for name in FIELDS}

    def add(self, t_s: float, station: Station, meas: Measurement, truth: Truth | None,
            rx: Received[Sample] | None) -> None:
        """Append this tick of ``station``, after its step (``truth`` None on a real rig)."""
        r = self.rows
        est = station.bank.estimates
        peer = rx.sample if rx is not None else None
        r["t_s"].append(t_s)
        r["theta_rad"].append(truth.theta_rad if truth is not None else meas.theta_rad)
        r["theta_enc_rad"].append(meas.theta_rad)
        r["omega_rad_s"].append(station.omega_rad_s)
        r["ref_rad"].append(station.ref[0])
        r["theta_d_rad"].append(station.theta_d)
        r["intent_rad"].append(math.nan)
        r["tau_hat_nm"].append(station.tau_hat_nm)
        for name in OBSERVERS:
            r[f"est_{name}_nm"].append(est[name])
        r["tau_ext_nm"].append(truth.tau_ext_nm if truth is not None else math.nan)
        r["tau_cmd_nm"].append(station.tau_cmd_nm)
        r["delta_p_bar"].append(station.delta_p_bar)
        r["p1_bar"].append(truth.p1_bar if truth is not None else meas.p1_bar)
        r["p2_bar"].append(truth.p2_bar if truth is not None else meas.p2_bar)
        r["peer_theta_rad"].append(peer.theta_rad if peer is not None else math.nan)
        r["peer_tau_nm"].append(station.peer_tau_nm)
        r["fade"].append(station.fade)
        r["rtt_s"].append(station.rtt_s)
        r["link_ok"].append(1.0 if station.link == "ok" else 0.0)
        c = station.coupling
        e = c.energy
        r["port_omega_rad_s"].append(c.port_omega)
        r["e_in_j"].append(e.e_in_j)
        r["e_out_j"].append(e.e_out_j)
        r["w_j"].append(e.w_j)
        r["pc_j"].append(e.pc_j)
        r["model_k_nm_rad"].append(c.model_k)

    def set_last(self, name: str, value: float) -> None:
        """Fill a field the station does not know for the row just added (e.g. intent_rad)."""
        self.rows[name][-1] = value

    def take(self) -> dict[str, list[float]]:
        """Hand over the rows so far and start empty (for batched telemetry)."""
        rows, self.rows = self.rows, {name: [] for name in FIELDS}
        return rows

    def arrays(self) -> dict[str, np.ndarray]:
        """The rows as float64 arrays."""
        return {name: np.asarray(v, dtype=float) for name, v in self.rows.items()}


#: The fields of a control sample, in wire order.
SAMPLE_FIELDS = Sample.__slots__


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

    def add(self, tick: int, now_s: float, dt: float, meas: Measurement, rx: Received[Sample] | None,
            sent: Sample) -> None:
        """This tick's inputs and output (call after the step)."""
        self.inputs.append((tick, now_s, dt, meas.theta_rad, meas.p1_bar, meas.p2_bar))
        self.sent.append((tick, sent))
        if rx is not None and (self._last is None or self._last[0] is not rx.sample or self._last[1] != rx.budget_s):
            s = rx.sample
            self.received.append((tick, tuple(getattr(s, k) for k in SAMPLE_FIELDS),
                                  rx.arrived_s, rx.released_s, rx.budget_s))
            self._last = (rx.sample, rx.budget_s)

    def take(self) -> tuple[list[tuple[int, float, float, float, float, float]], list[tuple[int, Sample]],
                            list[tuple[int, tuple[float, ...], float, float, float]],
                            list[tuple[int, str, dict[str, object]]]]:
        """(inputs, sent, received, ops) so far; starts empty."""
        out = (self.inputs, self.sent, self.received, self.ops)
        self._clear()
        return out
