"""Nominal joint constants against a hand derivation from the paper's Table 1."""

from __future__ import annotations

import math

import pytest

from bilateral.model import NominalParams


def test_nominal_constants_from_table1() -> None:
    n = NominalParams()
    # Table 1: k1 = 117.32 N/m/bar, k0 = 6.8 N/m, b1 = 96.2 N s/m/bar, b0 = 0.85 N s/m, f1 = 91.22 N/bar;
    # P0 = 3 bar, r = 0.025 m, zeta = 0.052, so 2 r^2 = 0.00125 m^2.
    # C = 0.052 + 0.00125 * (96.2 * 3 + 0.85) = 0.052 + 0.00125 * 289.45 = 0.4138125
    assert n.c_nms == pytest.approx(0.4138125, rel=1e-12)
    # K = 0.00125 * (117.32 * 3 + 6.8) = 0.00125 * 358.76 = 0.44845
    assert n.k_nm == pytest.approx(0.44845, rel=1e-12)
    # K_tau = 2 r f1 = 2 * 0.025 * 91.22 = 4.561 N m/bar
    assert n.k_tau == pytest.approx(4.561, rel=1e-12)
    assert n.j_kgm2 == 0.032
    # the clamp: 3 bar * 4.561 = 13.683 N m
    assert n.tau_max_nm == pytest.approx(13.683, rel=1e-12)


def test_delta_p_conversion_and_clamp() -> None:
    n = NominalParams()
    assert n.delta_p_for(4.561) == pytest.approx(1.0, rel=1e-12)
    assert n.delta_p_for(-1e3) == -3.0
    assert n.delta_p_for(1e3) == 3.0
    # r f1 (P1 - P2): 0.025 * 91.22 * (3.5 - 2.5) = 2.2805 N m
    assert n.tau_from_pressures(3.5, 2.5) == pytest.approx(2.2805, rel=1e-12)


def test_linearised_rig_matches_nominal_at_balance() -> None:
    """At P1 = P2 = P0 the rig's pressure-dependent coefficients equal the nominal C and K."""
    from bilateral.plant import RigParams, SimulatedAPAM

    n = NominalParams()
    rig = SimulatedAPAM(n, RigParams(coulomb_nm=0.0))
    th, om = 0.01, 0.2
    acc = rig.accel(0.0, th, om, 3.0, 3.0, 0.0)
    assert acc == pytest.approx(-(n.c_nms * om + n.k_nm * th) / n.j_kgm2, rel=1e-12)
    assert math.isfinite(acc)
