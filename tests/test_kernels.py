"""The compiled kernels and the plain-Python path give the same runs, bit for bit.

The rig's integrator (:mod:`bilateral.kernels`) is one implementation that runs as plain Python or
compiled by numba. Every scenario (each with its load: free space, the hand, each wall), every
coupling, controller and observer, and a lossy jittered link, run both ways in one process: every
record column must be equal to the bit. Without numba installed the compiled half skips, saying so.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from bilateral import kernels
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
