"""Observers: convergence to a constant applied torque, and the AFOB against its equations by hand."""

from __future__ import annotations

import math

import pytest

from bilateral.filters import VelocityEstimator
from bilateral.model import NominalParams
from bilateral.observers import Afob, AfobParams, JointSample, Ndo, Rtob
from bilateral.plant import RigParams, SimulatedAPAM

DT = 0.005


def observe_constant_torque(observer, rig: RigParams, tau_ext: float, seconds: float = 4.0) -> list[float]:  # type: ignore[no-untyped-def]
    """Hold delta P = 0.05 bar with a constant external torque; return the estimates."""
    nominal = NominalParams()
    plant = SimulatedAPAM(nominal, rig)
    vel = VelocityEstimator(200.0)
    m = plant.read()
    out = []
    for _ in range(int(seconds / DT)):
        om = vel.step(m.theta_rad, DT)
        tau = nominal.tau_from_pressures(m.p1_bar, m.p2_bar)
        out.append(observer.step(JointSample(m.theta_rad, om, tau), DT))
        m = plant.step(0.05, tau_ext, DT)
    return out


IDEAL = RigParams(coulomb_nm=0.0, encoder_counts=0, pressure_bits=0)


@pytest.mark.parametrize("make", [Afob, Ndo, Rtob], ids=["afob", "ndo", "rtob"])
def test_converges_to_constant_torque_on_ideal_rig(make) -> None:  # type: ignore[no-untyped-def]
    est = observe_constant_torque(make(), IDEAL, 0.3)
    # Nominal model = rig here, so at rest tau_hat = tau - K theta = tau_ext exactly; after 4 s
    # every observer is within 1e-4 N m of 0.3 N m.
    assert est[-1] == pytest.approx(0.3, abs=1e-4)
    assert all(math.isfinite(e) for e in est)


@pytest.mark.parametrize("make", [Afob, Ndo, Rtob], ids=["afob", "ndo", "rtob"])
def test_converges_on_the_mismatched_rig(make) -> None:  # type: ignore[no-untyped-def]
    est = observe_constant_torque(make(), RigParams(inertia_factor=0.9), 0.3)
    # At rest the inertia mismatch does not matter, but static friction (up to 0.05 N m) and
    # encoder quantisation (K * 1.5e-3 rad = 7e-4 N m) do: within 0.06 N m of 0.3 N m.
    assert est[-1] == pytest.approx(0.3, abs=0.06)


def test_afob_step_by_step_by_hand() -> None:
    """Three forward-Euler steps of eqs. 11-22 with m = 0.1, a = 10, kappa0 = 0.1, delta = 10."""
    obs = Afob(AfobParams(), NominalParams())
    s = JointSample(theta_rad=0.01, omega_rad_s=0.2, tau_nm=0.5)
    # Step 1 from zero filter states, kappa^-1 = 1/kappa0 = 10:
    #   q = (x2 - x2*)/m - Lambda* = 0.2/0.1 = 2; Gamma1 = Gamma2 = 0 -> tau_hat stays 0
    #   kappa^-1 = 10 + 0.005 (-10 * 10 + 0) = 9.5
    #   sigma* = 0.005 * (-1/0.032) / 0.1 = -1.5625
    #   Lambda = (0.5 - 0.0827625 - 0.0044845)/0.032 = 12.89853125; Lambda* = 0.05 * that = 0.6449265625
    #   x2* = 0.005 * 0.2 / 0.1 = 0.01
    assert obs.step(s, DT) == 0.0
    assert obs.kinv == pytest.approx(9.5, rel=1e-12)
    assert obs.sig_f == pytest.approx(-1.5625, rel=1e-12)
    assert obs.lam_f == pytest.approx(0.6449265625, rel=1e-12)
    assert obs.x2_f == pytest.approx(0.01, rel=1e-12)
    # Step 2: q = (0.2 - 0.01)/0.1 - 0.6449265625 = 1.2550734375; Gamma1 = 0 (Upsilon still 0)
    #   Upsilon1 = 0.005 * 1.5625^2 = 0.01220703125
    #   Upsilon2 = 0.005 * (-1.5625 * 1.2550734375) = -0.0098052612305
    #   kappa^-1 = 9.5 + 0.005 * (-95 + 2.44140625) = 9.03720703125
    assert obs.step(s, DT) == 0.0
    assert obs.ups1 == pytest.approx(0.01220703125, rel=1e-12)
    assert obs.ups2 == pytest.approx(-0.0098052612305, rel=1e-11)
    assert obs.kinv == pytest.approx(9.03720703125, rel=1e-12)
    # Step 3: Gamma1 = Upsilon1 * 0 - Upsilon2 = 0.0098052612305, kappa = 1/9.03720703125
    #   tau_hat = 0 + 0.005 * (-10 * 0.1106536 * 0.0098052612305) = -5.42495e-5
    assert obs.step(s, DT) == pytest.approx(-0.005 * 10 / 9.03720703125 * 0.0098052612305, rel=1e-10)


def test_afob_eta_weights_gamma2() -> None:
    """With eta > 0 eq. 22 adds eta * Gamma2 = eta (sigma*^2 tau_hat - sigma* q)."""
    a0, a1 = Afob(AfobParams(eta=0.0)), Afob(AfobParams(eta=1.0))
    s = JointSample(0.01, 0.2, 0.5)
    for _ in range(3):
        a0.step(s, DT)
        a1.step(s, DT)
    # after 2 steps sigma* = -1.5625 - ... differs from zero, so Gamma2 != 0 and the runs part
    assert a0.tau_hat != a1.tau_hat
