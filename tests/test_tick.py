"""The one tick path (bilateral/tick.py): the record takes the station's output by name, the plant's
applied command is kept, and the simulator and replay step a station through the same driver."""

from __future__ import annotations

import math

import numpy as np

from bilateral.config import SimConfig, apply
from bilateral.link import Received, SimClock
from bilateral.plant import Measurement
from bilateral.record import FIELDS, Record
from bilateral.sample import Sample
from bilateral.simulator import Simulation, make_station, simulated_plant
from bilateral.station import StepOutput
from bilateral.tick import Driver


def test_the_record_puts_every_output_field_under_its_own_name() -> None:
    names = [n for n in StepOutput._fields if n not in ("delta_p_bar", "sample")]
    out = StepOutput(1.5, Sample(0, 0.0, 0.0, 0.0, 0.0, -1, 0.0), *[100.0 + i for i in range(len(names))])
    rec = Record()
    rx = Received(Sample(3, 0.0, 0.7, 0.0, 0.0, -1, 0.0), 0.0, 0.0, 0.0)
    rec.add(2.0, Measurement(0.25, 3.0, 4.0), None, rx, out, applied_bar=1.25, intent_rad=0.5)
    row = {k: v[0] for k, v in rec.arrays().items()}
    assert set(row) == set(FIELDS)
    for i, name in enumerate(names):
        assert row[name] == 100.0 + i, name
    assert row["delta_p_bar"] == 1.5 and row["delta_p_applied_bar"] == 1.25 and row["intent_rad"] == 0.5
    assert row["t_s"] == 2.0 and row["theta_rad"] == row["theta_enc_rad"] == 0.25  # no truth: the encoder's
    assert row["p1_bar"] == 3.0 and row["peer_theta_rad"] == 0.7 and math.isnan(row["tau_ext_nm"])


class _ClampingPlant:
    """The simulated rig behind a driver whose valves stop at 0.2 bar (a real card's own limit)."""

    def __init__(self, inner: object) -> None:
        self.inner = inner
        self.world = inner.world  # type: ignore[attr-defined]

    def __getattr__(self, name: str) -> object:
        return getattr(self.inner, name)

    def command(self, delta_p_bar: float) -> float:
        return self.inner.command(min(max(delta_p_bar, -0.2), 0.2))  # type: ignore[attr-defined, no-any-return]


def test_the_driver_records_what_the_plant_applied_beside_what_the_station_commanded() -> None:
    cfg = apply(SimConfig(), {"scenario": "free-space"})
    clock = SimClock()
    plant = _ClampingPlant(simulated_plant("master", cfg, clock, cfg.dt_s))
    plant.connect()
    plant.world.start(cfg.resolve_scenario(), "master")

    class Silent:
        def poll(self, now_s: float) -> None:
            return None

        def send(self, sample: Sample, now_s: float) -> None:
            pass

    station = make_station("master", cfg)
    station.start_task(cfg.resolve_scenario(), 0.0)
    rec = Record()
    driver = Driver(station, plant, Silent(), rec)  # type: ignore[arg-type]
    for k in range(400):
        clock.t_s = k * cfg.dt_s
        driver.tick(k, clock.t_s, cfg.dt_s)
    r = rec.arrays()
    commanded, applied = r["delta_p_bar"], r["delta_p_applied_bar"]
    print(f"largest |dP| commanded {np.abs(commanded).max():.3f} bar, applied {np.abs(applied).max():.3f} bar")
    assert np.abs(commanded).max() > 0.2  # the chirp asks for more than the card gives
    assert np.all(np.abs(applied) <= 0.2) and np.array_equal(applied, np.clip(commanded, -0.2, 0.2))


def test_the_simulator_steps_each_station_through_a_driver() -> None:
    sim = Simulation(apply(SimConfig(), {"scenario": "contact-soft", "duration_s": 1.0}))
    try:
        assert {side: type(d).__name__ for side, d in sim.drivers.items()} == {"master": "Driver", "slave": "Driver"}
        while sim.k < sim.n:
            sim.step()
        r = sim.result()
    finally:
        sim.close()
    assert np.array_equal(r.master["delta_p_bar"], r.master["delta_p_applied_bar"])  # the rig's limit is the station's
    assert sim.drivers["slave"].last is not None and sim.drivers["slave"].last.sample.seq == sim.n - 1


def test_a_recording_made_before_the_applied_command_existed_still_conforms() -> None:
    from services.recording import SCHEMAS, conforms

    row = {"tick": 1, **{k: 0.0 for k in FIELDS if k != "delta_p_applied_bar"}}
    assert conforms(SCHEMAS["teleop.State"], row)
    assert not conforms(SCHEMAS["teleop.State"], {k: v for k, v in row.items() if k != "delta_p_bar"})


class _DriverOnly:
    """A real rig's driver as a station sees it: the four methods of Plant and nothing else (here
    backed by the simulated arm, whose world and truth it does not show)."""

    def __init__(self, inner: object) -> None:
        self._inner = inner

    def connect(self) -> None:
        self._inner.connect()  # type: ignore[attr-defined]

    def read(self) -> Measurement:
        return self._inner.read()  # type: ignore[attr-defined, no-any-return]

    def command(self, delta_p_bar: float) -> float:
        return self._inner.command(delta_p_bar)  # type: ignore[attr-defined, no-any-return]

    def close(self) -> None:
        self._inner.close()  # type: ignore[attr-defined]


def test_a_plant_with_only_the_four_methods_drives_and_records_no_truth() -> None:
    """The Plant protocol is connect/read/command/close; world and truth() are the Simulated
    protocol's, which a driver need not have: the tick runs, the truth columns are NaN."""
    from bilateral.plant import Simulated, simulated

    cfg = apply(SimConfig(), {"scenario": "manual"})
    clock = SimClock()
    sim_plant = simulated_plant("slave", cfg, clock, cfg.dt_s)
    plant = _DriverOnly(sim_plant)
    assert simulated(plant) is None and isinstance(sim_plant, Simulated)
    plant.connect()

    class Silent:
        def poll(self, now_s: float) -> None:
            return None

        def send(self, sample: Sample, now_s: float) -> None:
            pass

    rec = Record()
    driver = Driver(make_station("slave", cfg), plant, Silent(), rec)  # type: ignore[arg-type]
    for k in range(50):
        clock.t_s = k * cfg.dt_s
        driver.tick(k, clock.t_s, cfg.dt_s)
    r = rec.arrays()
    truth_cols = [k for k in FIELDS if k.startswith(("true_", "tau_ext"))]
    assert truth_cols and all(np.isnan(r[k]).all() for k in truth_cols), truth_cols
    assert np.isfinite(r["theta_rad"]).all() and np.isnan(r["intent_rad"]).all()
