"""A station on a real-rig driver: examples/daq_plant.py against a fake DAQ card (volts and counts)."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
from support.fake_daq import make_plant

from bilateral import metrics
from bilateral.config import SimConfig
from bilateral.simulator import Simulation, simulate, simulated_plant
from examples.daq_plant import DaqPlant, PlaceholderDevice
from protocol.client import ask
from services.testbed.rig import ROOT, running_rig, wait_until

RAD2DEG = 180.0 / math.pi


def slave_on_the_driver(side, config, clock, period_s):  # type: ignore[no-untyped-def]
    return (make_plant if side == "slave" else simulated_plant)(side, config, clock, period_s)


def test_the_slave_tracks_the_master_through_the_driver() -> None:
    cfg = SimConfig(scenario="free-space", duration_s=8.0)
    sim = Simulation(cfg, plant_factory=slave_on_the_driver)
    from bilateral.plant import simulated

    # a real rig's driver: the four Plant methods, no simulated world or truth
    assert isinstance(sim.slave_plant, DaqPlant) and simulated(sim.slave_plant) is None
    res = sim.run()
    sim.close()
    # the driver's angle is the encoder's (counts -> rad), the same quantisation as the simulated rig
    err = (res.master["theta_enc_rad"] - res.slave["theta_enc_rad"]) * RAD2DEG
    ref = simulate(cfg)
    err_sim = (ref.master["theta_enc_rad"] - ref.slave["theta_enc_rad"]) * RAD2DEG
    l2, l2_sim = metrics.l2(err), metrics.l2(err_sim)
    print(f"L2 theta_m - theta_s (encoders): driver {l2:.4f} deg, simulated rig {l2_sim:.4f} deg")
    # same arm behind the card, same station: the same tracking (within 5 %: pressures read
    # through volts are not quantised to 12 bits here, so they differ by up to a count)
    assert l2 == pytest.approx(l2_sim, rel=0.05)
    assert np.ptp(res.slave["theta_enc_rad"]) > math.radians(20)  # the arm really followed the chirp
    assert np.all(np.isnan(res.slave["tau_ext_nm"]))  # a real rig has no truth: the records say so
    # closing the driver balanced the valves (P0 = 3 bar on both) before releasing the card
    assert sim.slave_plant.device.closed_with == (3.0, 3.0)


def test_the_placeholder_says_what_to_replace() -> None:
    plant = DaqPlant(PlaceholderDevice(), clock=None)
    with pytest.raises(NotImplementedError, match="replace PlaceholderDevice with your DAQ card"):
        plant.connect()


@pytest.mark.network
def test_a_station_process_runs_on_the_driver_with_plant_option() -> None:
    """`teleop slave --plant module:Factory` over Zenoh, the master on the simulated rig."""
    with running_rig(slave_args=("--plant", "tests.support.fake_daq:make_plant")) as (rig, s):
        for side in ("master", "slave"):
            assert ask(s, rig.name, side, "scenario.start", {"name": "free-space"}).ok
        st = wait_until(
            lambda: (d := ask(s, rig.name, "slave", "status").data).get("scenario_time_s", 0) > 3.0 and d,
            10.0,
            0.2,
            "3 s of free space",
        )
        assert st["link"] == "ok" and abs(math.degrees(st["pair_error_rad"])) < 3.0  # tracking the 12.6 deg chirp
        wait_until(  # the master moves (one reading may fall on a zero crossing of the chirp: 0.0 seen)
            lambda: abs(ask(s, rig.name, "master", "status").data["theta_rad"]) > math.radians(0.5),
            5.0,
            0.1,
            "the master to move",
        )
        rep = ask(s, rig.name, "slave", "hand", {"angle_deg": 5.0})
        assert not rep.ok  # the slave has no hand; and a real rig's hand would be the operator's own


def test_a_bad_plant_option_is_one_line() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "services.cli", "slave", "--plant", "nowhere:make"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines()[-1].startswith("teleop: error: plant: cannot import 'nowhere'")


def test_installed_plants_are_found_by_name_and_a_wrong_name_lists_them() -> None:
    """`--plant daq-example` is the example driver through the teleop.plants entry points (installed
    with the package, so it works from any directory); module:Factory still works; a wrong name
    says which plants are installed."""
    import examples.daq_plant
    from bilateral.params import ConfigError
    from services.station import load_plant_factory, plant_names

    assert "daq-example" in plant_names()
    assert load_plant_factory("daq-example") is examples.daq_plant.make_plant
    assert load_plant_factory("examples.daq_plant:make_plant") is examples.daq_plant.make_plant
    with pytest.raises(ConfigError, match="daq-example"):
        load_plant_factory("no-such-plant")
