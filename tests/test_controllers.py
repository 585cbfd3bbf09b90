"""Controllers on hand-computed states; the nonsingular switch; filters against closed forms."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from bilateral.controllers import ControlInput, Fntsmc, Pid, PidParams, SmcParams, spow
from bilateral.filters import SecondOrderZOH
from bilateral.model import NominalParams

M, C, K = 0.032, 0.4138125, 0.44845  # nominal J, C, K (see test_model.py)


def test_fntsmc_output_by_hand() -> None:
    # theta = 0.02, omega = 0.1, ref = 0.01, ref' = 0.05, ref'' = 0.3, tau_hat = 0.2
    inp = ControlInput(0.02, 0.1, 0.01, 0.05, 0.3, 0.2)
    e, de = 0.01, 0.05  # e = theta - ref
    pi = 8 * e ** (5 / 7)  # |e| > varsigma = 1e-4: terminal branch, lambda = 8, alpha = 5/7
    dpi = 8 * (5 / 7) * e ** (5 / 7 - 1)
    s = de + pi  # = 0.348207
    acc_r = 0.3 - dpi * de
    expected = M * acc_r + C * 0.1 + K * 0.02 - 0.1 * 1.0 - M * (10 * s + 2 * s ** (9 / 11)) + 0.2
    ctl = Fntsmc(SmcParams(), NominalParams())
    assert ctl.step(inp, 0.005) == pytest.approx(expected, rel=1e-12)
    assert ctl.s == pytest.approx(0.348207, rel=1e-5)
    assert expected == pytest.approx(-0.012554, abs=1e-6)  # the number itself, worked by hand


def test_tsmc_is_the_equivalent_control_plus_switching() -> None:
    inp = ControlInput(0.02, 0.1, 0.01, 0.05, 0.3, 0.2)
    e, de = 0.01, 0.05
    dpi = 8 * (5 / 7) * e ** (5 / 7 - 1)
    expected = M * (0.3 - dpi * de) + C * 0.1 + K * 0.02 - 0.1  # no reaching law, no tau_hat
    tsmc = Fntsmc(SmcParams(), NominalParams(), use_observer=False, reaching=False)
    assert tsmc.step(inp, 0.005) == pytest.approx(expected, rel=1e-12)


def test_nonsingular_switch_is_continuous_at_varsigma() -> None:
    ctl = Fntsmc(SmcParams(), NominalParams())
    vs = 1e-4
    for sgn in (1.0, -1.0):
        below = ctl.surface_term(sgn * vs * (1 - 1e-12))
        above = ctl.surface_term(sgn * vs * (1 + 1e-12))
        # Pi and dPi/de agree on both sides to 1e-9 relative (Remark 2: z1, z2 make both continuous)
        assert below[0] == pytest.approx(above[0], rel=1e-9)
        assert below[1] == pytest.approx(above[1], rel=1e-9)
    # and the inner branch stays finite at e = 0, where lambda e^[alpha] has an infinite slope
    assert ctl.surface_term(0.0) == (0.0, pytest.approx(8 * (2 - 5 / 7) * vs ** (5 / 7 - 1)))


@given(st.floats(-1.0, 1.0, allow_nan=False))
def test_surface_term_is_odd_and_monotone(e: float) -> None:
    ctl = Fntsmc()
    p, dp = ctl.surface_term(e)
    n, dn = ctl.surface_term(-e)
    assert p == pytest.approx(-n, abs=1e-15)
    assert dp == pytest.approx(dn) and dp > 0


def test_pid_output_by_hand_and_anti_windup() -> None:
    pid = Pid(PidParams())
    # e = ref - theta = 0.01, e' = 0.02; integral after one step = 0.01 * 0.005 = 5e-5
    # tau = 3.8 * 0.01 + 25 * 5e-5 + 0.15 * 0.02 = 0.04225
    assert pid.step(ControlInput(0.0, 0.0, 0.01, 0.02, 0.0, 0.0), 0.005) == pytest.approx(0.04225, rel=1e-12)
    # a huge error saturates the output at 13.683 N m and must not wind the integrator up
    pid.reset()
    for _ in range(1000):
        out = pid.step(ControlInput(0.0, 0.0, 10.0, 0.0, 0.0, 0.0), 0.005)
    assert out == pytest.approx(13.683)
    wound = pid.integral
    assert wound < 0.01  # without anti-windup it would be 10 * 5 s = 50 rad s
    # when the error reverses, the output leaves saturation at once
    assert pid.step(ControlInput(0.0, 0.0, -0.5, 0.0, 0.0, 0.0), 0.005) < 0


def test_spow() -> None:
    assert spow(-8.0, 1 / 3) == pytest.approx(-2.0)
    assert spow(0.0, 0.5) == 0.0


def test_second_order_zoh_step_response_matches_closed_form() -> None:
    # m y'' + b y' + k y = u with m = 1, b = 3, k = 2: poles -1, -2; unit step response
    # y(t) = 1/2 - e^-t + e^-2t / 2 (exact at the sample instants under a zero-order hold)
    f = SecondOrderZOH(1.0, 3.0, 2.0)
    for _ in range(100):
        f.step(1.0, 0.01)
    t = 1.0
    assert f.y == pytest.approx(0.5 - math.exp(-t) + 0.5 * math.exp(-2 * t), rel=1e-12)
    assert f.v == pytest.approx(math.exp(-t) - math.exp(-2 * t), rel=1e-12)
