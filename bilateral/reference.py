"""A reference integrator for the simulated rig: each control period solved by ``solve_ivp``.

Used by the tests (against Radau at tight tolerances) and by ``teleop bench sim`` as the speed
and accuracy baseline of the fixed-step RK4 rig. Same physics, same sensors, same world.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.integrate import solve_ivp

from .config import SimConfig
from .environment import Load, NoLoad
from .link import Clock
from .model import NominalParams
from .plant import Plant, RigParams, SimulatedAPAM
from .simulator import PlantFactory


class IvpAPAM(SimulatedAPAM):
    """The same rig, each control period integrated by ``solve_ivp`` from scratch.

    A unilateral wall is integrated as a hybrid system: its branch (pushing or not) is carried
    explicitly and switched at located events. Left to the right-hand side, the first stage after
    a touch sees the old branch and the embedded error estimate does not notice (measured: a
    1.6e-5 rad/s velocity error per touch at rtol 1e-12).
    """

    def __init__(
        self,
        nominal: NominalParams,
        rig: RigParams,
        method: str = "LSODA",
        rtol: float = 1e-6,
        atol: float = 1e-9,
        **plant: Any,
    ) -> None:
        self.contact_load: Load = NoLoad()
        super().__init__(nominal, rig, **plant)
        self.method, self.rtol, self.atol = method, rtol, atol
        self.pushing = False

    # The base class's right-hand side sees no load: this integrator adds the contact itself, as a
    # hybrid system, so what the world puts in place is kept aside as ``contact_load``.
    @property
    def load(self) -> Load:
        return _NO_LOAD

    @load.setter
    def load(self, value: Load) -> None:
        self.contact_load = value

    @classmethod
    def factory(cls, method: str = "LSODA", rtol: float = 1e-6, atol: float = 1e-9) -> PlantFactory:
        """A plant factory for :func:`simulate` building this rig on both sides."""

        def make(side: str, config: SimConfig, clock: Clock, period_s: float) -> Plant:
            rig = config.master_rig if side == "master" else config.slave_rig
            return cls(
                config.nominal,
                rig,
                method,
                rtol,
                atol,
                clock=clock,
                max_advance_s=4 * period_s,
                operator=config.operator,
            )

        return make

    def _advance(self, delta_p_bar: float, tau_external_nm: float, dt_s: float) -> None:
        pc1, pc2 = self.valve_commands(delta_p_bar)
        world = self.contact_load
        switch = getattr(world, "switch", None)
        x = np.array([self.theta, self.omega, self.p1, self.p2])
        t, t_end = self.t_s, self.t_s + dt_s
        while t < t_end - 1e-15:
            pushing = self.pushing

            def rhs(tt: float, xx: np.ndarray, pushing: bool = pushing) -> list[float]:
                if switch is None:
                    tau_w = world.torque(tt, xx[0], xx[1])
                elif pushing:
                    tau_w = world.ke * (xx[0] - world.theta_w) + world.be * xx[1]  # type: ignore[attr-defined]
                else:
                    tau_w = 0.0
                return self.rhs(tt, list(xx), pc1, pc2, tau_external_nm + tau_w)

            events = []
            if switch is not None:

                def event(tt: float, xx: np.ndarray) -> float:
                    return float(switch(xx[0], xx[1]))

                event.terminal = True  # type: ignore[attr-defined]
                event.direction = -1.0 if pushing else 1.0  # type: ignore[attr-defined]
                events = [event]
            sol = solve_ivp(rhs, (t, t_end), x, method=self.method, events=events, rtol=self.rtol, atol=self.atol)
            x, t = sol.y[:, -1], float(sol.t[-1])
            if sol.status == 1:
                self.pushing = not pushing
        self.theta, self.omega, self.p1, self.p2 = (float(v) for v in x)
        self.t_s = t_end
        self.tau_ext = tau_external_nm + world.torque(t_end, self.theta, self.omega)


_NO_LOAD = NoLoad()
