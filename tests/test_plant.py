"""The fixed-step simulated rig against scipy's Radau at tight tolerances, and its sensors.

The Radau trajectories (rtol 1e-10, atol 1e-12) are stored in ``tests/golden/radau.npz``: they cost
~55 s to integrate and never change with the project's code. ``python tests/test_plant.py`` writes
them again; ``test_the_stored_radau_references_are_radau`` recomputes the start of
each one, so a stale or doctored file fails.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from bilateral.environment import Wall, wall_preset
from bilateral.model import NominalParams
from bilateral.plant import RigParams, SimulatedAPAM
from bilateral.reference import IvpAPAM

DT = 0.005


def chirp_dp(k: int, bias: float) -> float:
    """Open-loop delta P chirp, 0.2 -> 3 Hz over 6 s, 0.15 bar, held per period."""
    t = k * DT
    return bias + 0.15 * math.sin(2 * math.pi * (0.2 * t + 0.5 * (2.8 / 6.0) * t * t))


def radau_reference(wall: Wall | None, bias: float, steps: int) -> np.ndarray:
    """The rig's angle at each period end, integrated by Radau (rtol 1e-10, atol 1e-12).

    The wall is a hybrid system there: its branch is switched at located events (see
    ``bilateral.reference.IvpAPAM``), so the reference never integrates across the kink.
    """
    ref = IvpAPAM(NominalParams(), RigParams(inertia_factor=0.9), "Radau", 1e-10, 1e-12, load=wall)
    out = []
    for k in range(steps):
        ref.step(chirp_dp(k, bias), 0.0, DT)
        out.append(ref.theta)
    return np.array(out)


GOLDEN = Path(__file__).resolve().parent / "golden" / "radau.npz"
#: name -> (wall preset or None, delta P bias, periods)
CASES = {
    "free": (None, 0.0, 1200),
    "soft": ("soft", 0.35, 800),
    "stiff": ("stiff", 0.35, 800),
    "stiff-literal": ("stiff-literal", 0.35, 800),
}


def _wall(preset: str | None) -> Wall | None:
    return Wall(wall_preset(preset)) if preset is not None else None


def stored_reference(name: str) -> np.ndarray:
    with np.load(GOLDEN) as z:
        return np.asarray(z[name])


def run_both(name: str):  # type: ignore[no-untyped-def]
    preset, bias, steps = CASES[name]
    wall = _wall(preset)
    rig = SimulatedAPAM(NominalParams(), RigParams(inertia_factor=0.9), wall)
    th_rk4 = []
    for k in range(steps):
        rig.step(chirp_dp(k, bias), 0.0, DT)
        th_rk4.append(rig.theta)
    ref = stored_reference(name)
    assert ref.shape == (steps,)
    return np.array(th_rk4), ref, wall


ENCODER_COUNT_RAD = 2 * math.pi / 4096
TOL_RAD = 0.01 * ENCODER_COUNT_RAD  # 1 % of one encoder count = 1.5e-5 rad


def test_rk4_matches_radau_in_free_motion() -> None:
    a, b, _ = run_both("free")
    assert np.max(np.abs(b)) > math.radians(20)  # the chirp really swings the arm
    # 2.5 ms RK4 substeps, exact pressures: measured 2.9e-6 rad over 6 s; bound 1 % of a count.
    assert np.max(np.abs(a - b)) < TOL_RAD


@pytest.mark.parametrize("preset", ["soft", "stiff", "stiff-literal"])
def test_rk4_matches_radau_into_a_wall(preset: str) -> None:
    a, b, wall = run_both(preset)
    inside = b > wall.theta_w
    assert 0.5 < np.mean(inside) < 1.0  # it hits the wall and spends most of the run pushing
    # Located switching instants and 1 ms substeps near contact: measured 6.4e-6 rad (soft),
    # 1.8e-7 rad (stiff, stiff-literal); bound 1 % of an encoder count.
    assert np.max(np.abs(a - b)) < TOL_RAD


@pytest.mark.parametrize("name", list(CASES))
def test_the_stored_radau_references_are_radau(name: str) -> None:
    """The first 60 periods of each stored trajectory, integrated again now (the wall cases reach
    it within them: the bias pushes the arm there at once), agree to 1e-9 rad."""
    preset, bias, _ = CASES[name]
    again = radau_reference(_wall(preset), bias, 60)
    assert np.max(np.abs(again - stored_reference(name)[:60])) < 1e-9


def write_golden() -> None:
    GOLDEN.parent.mkdir(exist_ok=True)
    np.savez_compressed(GOLDEN, **{n: radau_reference(_wall(p), b, k) for n, (p, b, k) in CASES.items()})
    print(f"wrote {GOLDEN}")


def test_encoder_and_pressure_quantisation() -> None:
    rig = SimulatedAPAM()
    rig.theta = 0.0123
    m = rig.read()
    q = 2 * math.pi / 4096
    assert m.theta_rad == pytest.approx(round(0.0123 / q) * q, abs=1e-15)
    assert abs(m.theta_rad - 0.0123) <= q / 2
    rig.p1 = 3.33333
    p = rig.read().p1_bar
    assert p == pytest.approx(round(3.33333 / 10 * 4095) * 10 / 4095, abs=1e-12)
    assert rig.truth().theta_rad == 0.0123  # the truth, for metrics, is not quantised


def test_delta_p_limits_and_nan_hold() -> None:
    rig = SimulatedAPAM()
    assert rig.valve_commands(10.0) == (6.0, 0.0)
    assert rig.valve_commands(-10.0) == (0.0, 6.0)
    assert rig.valve_commands(float("nan")) == (3.0, 3.0)
    for _ in range(200):
        m = rig.step(float("nan"), float("nan"), DT)
    assert math.isfinite(m.theta_rad) and abs(m.theta_rad) < 1e-9


def test_regulator_lag_fills_faster_than_it_exhausts() -> None:
    rig = SimulatedAPAM()
    rig.step(1.0, 0.0, 0.027)  # one filling time constant on muscle 1, 27/33 of one on muscle 2
    rise = (rig.p1 - 3.0) / 1.0
    fall = (3.0 - rig.p2) / 1.0
    assert rise == pytest.approx(1 - math.exp(-1), rel=1e-9)
    assert fall == pytest.approx(1 - math.exp(-27 / 33), rel=1e-9)


if __name__ == "__main__":
    write_golden()
