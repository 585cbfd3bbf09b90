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


def test_afob_eta_weights_gamma2_by_hand() -> None:
    """With eta = 1 eq. 22 adds eta * Gamma2 = eta (sigma*^2 tau_hat - sigma* q)."""
    obs = Afob(AfobParams(eta=1.0))
    s = JointSample(0.01, 0.2, 0.5)
    # Step 1: sigma* = 0 -> Gamma2 = 0 and tau_hat stays 0 (filter states as in the test above).
    assert obs.step(s, DT) == 0.0
    # Step 2: sigma* = -1.5625, q = 1.2550734375 (as above), tau_hat = 0, kappa^-1 = 9.5:
    #   Gamma2 = 0 - (-1.5625)(1.2550734375) = 1.96105224609375; Gamma1 = 0
    #   tau_hat = 0 + 0.005 (-10 / 9.5 * 1 * 1.96105224609375) = -0.010321327611...
    assert obs.step(s, DT) == pytest.approx(-0.005 * 10 / 9.5 * 1.96105224609375, rel=1e-12)
    assert obs.tau_hat == pytest.approx(-0.0103213276110197, rel=1e-12)
    # with eta = 0 the same two steps leave tau_hat at 0 (Gamma1 is still 0 at step 2)
    plain = Afob(AfobParams(eta=0.0))
    plain.step(s, DT)
    assert plain.step(s, DT) == 0.0


def _inverse_model_by_hand(g: float, tau: float, thetas: list[float], omegas: list[float]) -> list[float]:
    """The shared NDO/RTOB discretisation written out:
    tau_hat_k = a tau_hat_{k-1} + (1-a)(tau - C w - K theta - M dw/Ts)."""
    n = NominalParams()
    a = math.exp(-g * DT)
    out, est, w_prev = [], 0.0, omegas[0]
    for th, w in zip(thetas, omegas, strict=True):
        est = a * est + (1 - a) * (tau - n.c_nms * w - n.k_nm * th - n.j_kgm2 * (w - w_prev) / DT)
        w_prev = w
        out.append(est)
    return out


def test_ndo_against_the_formula_under_constant_acceleration() -> None:
    """tau = 1 N m applied, the joint accelerating at 2 rad/s^2 (velocity given exactly)."""
    acc, tau = 2.0, 1.0
    thetas = [0.5 * acc * (k * DT) ** 2 for k in range(1, 11)]
    omegas = [acc * k * DT for k in range(1, 11)]
    obs = Ndo()
    got = [obs.step(JointSample(th, w, tau), DT) for th, w in zip(thetas, omegas, strict=True)]
    n = NominalParams()
    a = math.exp(-10 * DT)  # L = 10 1/s
    # step 1: no previous velocity, acceleration taken as 0: (1-a)(1 - C 0.01 - K 2.5e-5)
    step1 = (1 - a) * (tau - n.c_nms * 0.01 - n.k_nm * 2.5e-5)
    assert got[0] == pytest.approx(step1, rel=1e-12)
    # step 2: the inertial term enters whole: M dw/Ts = 0.032 * 2 = 0.064 N m
    step2 = a * step1 + (1 - a) * (tau - n.c_nms * 0.02 - n.k_nm * 1e-4 - 0.064)
    assert got[1] == pytest.approx(step2, rel=1e-12)
    assert got == pytest.approx(_inverse_model_by_hand(10.0, tau, thetas, omegas), rel=1e-12)
    assert got[9] == pytest.approx(0.36046, abs=1e-5)  # the recursion carried to step 10 by hand


def test_rtob_keeps_the_whole_inertial_term() -> None:
    """At g Ts = 1.75 the RTOB's estimate under constant acceleration carries M theta'' in full.

    The RTOB's velocity comes from its Kalman filter; the same filter run on the same angles gives
    the velocities the formula is worked with. The old zero-order hold of the combined input kept
    only 0.37 of M theta'' (0.024 of 0.064 N m here); the exact low-pass form keeps all of it.
    """
    from bilateral.filters import KalmanVelocity

    acc, tau = 2.0, 1.0
    thetas = [0.5 * acc * (k * DT) ** 2 for k in range(1, 201)]
    obs = Rtob()
    got = [obs.step(JointSample(th, 0.0, tau), DT) for th in thetas]
    kf = KalmanVelocity(1.0, 2 * math.pi / 4096)
    omegas = [kf.step(th, DT) for th in thetas]
    want = _inverse_model_by_hand(350.0, tau, thetas, omegas)
    for k in (0, 1, 9):  # steps 1, 2 and 10
        assert got[k] == pytest.approx(want[k], rel=1e-12), k
    # after 1 s the Kalman velocity rises by exactly acc Ts per step (it lags the true ramp by a
    # constant 0.055 rad/s), and the estimate is tau - C w - K theta - M acc with the whole
    # M acc = 0.064 N m, to 2 mN m (the 350 rad/s low-pass lags the ramp of C w + K theta by 0.9 mN m;
    # the old form would be 0.040 N m off)
    n = NominalParams()
    assert omegas[-1] - omegas[-2] == pytest.approx(acc * DT, rel=1e-9)
    assert got[-1] == pytest.approx(tau - n.c_nms * omegas[-1] - n.k_nm * thetas[-1] - n.j_kgm2 * acc, abs=2e-3)
