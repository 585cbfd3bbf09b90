"""The nominal APAM joint model the controllers and observers believe in (paper eqs. 1-5, Table 1).

Each muscle moves by r*theta from the balanced operating point (xi1 = +r theta, xi2 = -r theta),
which is what the paper's eq. 5 needs (its eq. 4 is off by a factor 2). Linearised at the operating
pressure P0 the joint obeys ``J theta'' + C theta' + K theta = tau - tau_d`` with

    C = zeta + 2 r^2 (b1 P0 + b0)      K = 2 r^2 (k1 P0 + k0)      tau = 2 r f1 * delta_p.

The simulated rig (``plant.py``) deliberately differs from this model.
"""

from __future__ import annotations

import dataclasses

from .params import Params, param


@dataclasses.dataclass(frozen=True)
class MuscleParams(Params):
    """Three-element PAM coefficients, paper Table 1 (same for both muscles)."""

    k1: float = param(117.32, 0, unit="N/m/bar", doc="spring per bar, Table 1")
    k0: float = param(6.8, 0, unit="N/m", doc="spring offset, Table 1")
    b1: float = param(96.2, 0, unit="N s/m/bar", doc="damping per bar, Table 1")
    b0: float = param(0.85, 0, unit="N s/m", doc="damping offset, Table 1")
    f1: float = param(91.22, 0, lo_open=True, unit="N/bar", doc="contraction force per bar, Table 1")
    f0: float = param(4.73, unit="N", doc="contraction force offset, Table 1 (cancels antagonistically)")


@dataclasses.dataclass(frozen=True)
class NominalParams(Params):
    """The joint the control laws are designed for."""

    muscle: MuscleParams = MuscleParams()
    p0_bar: float = param(3.0, 0, 8, lo_open=True, unit="bar", doc="operating pressure, paper eq. 2")
    r_m: float = param(0.025, 0, 1, lo_open=True, unit="m", doc="pulley radius, paper Sec. II")
    zeta_nms: float = param(0.052, 0, unit="N m s/rad", doc="joint viscous damping, paper eq. 5")
    j_kgm2: float = param(0.032, 0, 10, lo_open=True, unit="kg m^2", doc="link inertia from CAD, used directly")
    dp_max_bar: float = param(
        3.0, 0, 8, lo_open=True, unit="bar", doc="antagonistic command limit |delta P| (P0 +- dP stays in 0..6 bar)"
    )
    p_min_bar: float = param(0.0, 0, 10, unit="bar", doc="valve command floor")
    p_max_bar: float = param(8.0, 0, 10, lo_open=True, unit="bar", doc="valve maximum, Festo VPPM (Table 2)")

    @property
    def c_nms(self) -> float:
        """Nominal viscous coefficient C [N m s/rad]."""
        m = self.muscle
        return self.zeta_nms + 2 * self.r_m**2 * (m.b1 * self.p0_bar + m.b0)

    @property
    def k_nm(self) -> float:
        """Nominal stiffness K [N m/rad]."""
        m = self.muscle
        return 2 * self.r_m**2 * (m.k1 * self.p0_bar + m.k0)

    @property
    def k_tau(self) -> float:
        """Torque per bar of delta P, K_tau = 2 r f1 [N m/bar]."""
        return 2 * self.r_m * self.muscle.f1

    @property
    def tau_max_nm(self) -> float:
        """Largest torque the clamped delta P can make [N m]."""
        return self.k_tau * self.dp_max_bar

    def delta_p_for(self, tau_nm: float) -> float:
        """The clamped pressure difference [bar] that makes ``tau_nm`` on the nominal joint."""
        dp = tau_nm / self.k_tau
        lim = self.dp_max_bar
        return lim if dp > lim else -lim if dp < -lim else dp

    def tau_from_pressures(self, p1_bar: float, p2_bar: float) -> float:
        """Joint torque [N m] the nominal model assigns to measured muscle pressures.

        K_tau applied to (P1 - P2)/2, i.e. r f1 (P1 - P2); the offsets f0 cancel.
        """
        return 0.5 * self.k_tau * (p1_bar - p2_bar)
