"""One browser's panel: status lines, the plot tabs, the controls. Every browser gets a page of its
own (its own inputs, time window and replies: two operators never send each other's values); its
handles are typed attributes of :class:`Page`, and what a control does is the dashboard's
(:class:`Actions`), told which page asked."""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np
import viser.uplot as uplot

from bilateral.controllers import CONTROLLERS
from bilateral.coupling import COUPLINGS, WaveParams
from bilateral.environment import WALL_PRESETS
from bilateral.observers import OBSERVERS
from bilateral.scenarios import SCENARIOS
from protocol.keys import SIDES
from protocol.messages import HAND_RANGE_DEG

#: The wall choice that sends none: the scenario's own wall.
OWN_WALL = "the scenario's own"
_WAVE_B = WaveParams.schema()["b_nms_rad"]


class Actions(Protocol):
    """What the page's controls ask the dashboard to do (never blocking the GUI thread)."""

    def both(self, page: Page, op: str, args: dict[str, Any]) -> None: ...
    def arm(self, page: Page) -> None: ...
    def disarm(self, page: Page) -> None: ...
    def hand(self, page: Page, angle_deg: float) -> None: ...
    def apply_delay(self, page: Page) -> None: ...
    def select(self, page: Page, side: str) -> None: ...
    def apply_gains(self, page: Page, side: str) -> None: ...
    def apply_coupling(self, page: Page) -> None: ...


#: The panel's width: at 1600 px the plots get 700 px and the 3D view (both arms) 880 px.
PANEL_WIDTH_PX = 720.0


class SideControls:
    """One station's law selectors and gain inputs (built once its gains.show arrives)."""

    def __init__(self, law: Any, obs: Any, folder: Any, reply: Any) -> None:
        self.law = law
        self.obs = obs
        self.folder = folder
        self.reply = reply  # the answer to this station's law and gain requests, under its buttons
        self.fields: dict[str, Any] = {}  # gain name -> number input
        self.specs: dict[str, Any] = {}  # gain name -> its protocol.gains.FieldSpec


class Page:
    """The panel beside the 3D view, in one browser (``gui``: that client's GUI API)."""

    def __init__(self, gui: Any, actions: Actions, client_id: int) -> None:
        self.gui = gui
        self.client_id = client_id
        self.window_s = 10.0
        # The plots are what a user watches: the panel is docked beside the 3D view (not floating
        # over it) and wide, the three of motion and force on the first tab so they fit one screen.
        gui.configure_theme(control_width="large", show_share_button=False)
        gui.main_panel.dock_right()
        gui.main_panel.set_width(PANEL_WIDTH_PX)
        self.online_md = gui.add_markdown("**stations:** waiting for telemetry…")
        self.scenario_md = gui.add_markdown("**scenario:** –")
        self.reply_md = gui.add_markdown("")
        self.window_dd = gui.add_dropdown("window [s]", ("5", "10", "30", "60", "120"), initial_value="10")
        self.window_dd.on_update(lambda _: setattr(self, "window_s", float(self.window_dd.value)))
        tabs = gui.add_tab_group()
        with tabs.add_tab("Motion"):
            self.plots = {
                "angles": self._plot(
                    "angles [deg]", ("θd task", "hand intent", "θm", "θs"), ("#888888", "#2ca02c", "#1f77b4", "#d62728")
                ),
                "errors": self._plot("tracking errors [deg]", ("θm − θs", "θd − θs"), ("#9467bd", "#ff7f0e")),
                # the true torques (NaN on a real rig) first: a series with nothing to show is
                # drawn as a copy of a later one, which covers it (web_ui.buffers.plottable)
                "torques": self._plot(
                    "torques [N m]",
                    ("τmd (true)", "−τsd (true)", "τ̂md", "−τ̂sd"),
                    ("#aec7e8", "#ff9896", "#1f77b4", "#d62728"),
                ),
            }
            gui.add_markdown(
                "θd is the master's task reference (the chirp in free space). In the contact "
                "scenarios and in manual the operator's hand drives the master and θd stays 0: "
                "watch *hand intent*, the angle the hand wants (free space has no hand: no "
                "intent line)."
            )
        with tabs.add_tab("Actuation & network"):
            self.plots.update(
                {
                    "pressures": self._plot(
                        "pressures [bar]",
                        ("ΔP master", "ΔP slave", "P1 m", "P2 m", "P1 s", "P2 s"),
                        ("#1f77b4", "#d62728", "#9ecae1", "#c6dbef", "#fc9272", "#fcbba1"),
                    ),
                    "rtt": self._plot(
                        "round trip [ms]", ("RTT measured", "configured m2s + s2m"), ("#2ca02c", "#888888")
                    ),
                    "loop": self._plot("loop", ("master rate [Hz]", "slave rate [Hz]"), ("#1f77b4", "#d62728")),
                    "energy": self._plot(
                        "coupling energy [mJ]",
                        ("W master", "W slave", "PC dissipated master", "PC dissipated slave"),
                        ("#1f77b4", "#d62728", "#9ecae1", "#fc9272"),
                    ),
                }
            )
            self.coupling_md = gui.add_markdown("**coupling:** –")
            self.loop_md = gui.add_markdown("")
        with tabs.add_tab("Control"):
            with gui.add_folder("Arming (the stations start uncoupled)"):
                gui.add_markdown(
                    "Disarmed, the slave holds and the operator feels no force. **Arm** glides the slave "
                    "onto the master's angle, then couples them; a fault (valves at their limit, energy "
                    "generated) disarms them, saying why."
                )
                self.arm_btn = gui.add_button("Arm", color="green")
                self.arm_btn.on_click(lambda _: actions.arm(self))
                self.disarm_btn = gui.add_button("Disarm")
                self.disarm_btn.on_click(lambda _: actions.disarm(self))
                self.arming_reply = gui.add_markdown("")
            with gui.add_folder("Scenario"):
                self.scn_dd = gui.add_dropdown("scenario", SCENARIOS, initial_value="manual")
                self.wall_dd = gui.add_dropdown("wall", (OWN_WALL, *WALL_PRESETS), initial_value=OWN_WALL)
                gui.add_button("Start scenario").on_click(
                    lambda _: actions.both(
                        self,
                        "scenario.start",
                        {
                            "name": self.scn_dd.value,
                            "wall": None if self.wall_dd.value == OWN_WALL else self.wall_dd.value,
                        },
                    )
                )
                gui.add_button("Stop scenario").on_click(lambda _: actions.both(self, "scenario.stop", {}))
                self.stop_btn = gui.add_button("STOP: both stations to safe state", color="red")
                self.stop_btn.on_click(lambda _: actions.both(self, "safe", {}))
                self.scenario_reply = gui.add_markdown("")
            with gui.add_folder("Operator's hand (manual)"):
                self.hand = gui.add_slider(
                    "intended angle [deg]", min=-HAND_RANGE_DEG, max=HAND_RANGE_DEG, step=0.5, initial_value=0.0
                )
                self.hand.on_update(lambda _: actions.hand(self, self.hand.value))
                self.hand_reply = gui.add_markdown("")
            with gui.add_folder("Network emulation"):
                self.m2s = gui.add_number("m2s delay [ms]", 0.0, step=1.0, hint="master → slave one-way")
                self.s2m = gui.add_number("s2m delay [ms]", 0.0, step=1.0, hint="slave → master one-way")
                self.jitter = gui.add_number("jitter [ms]", 0.0, step=0.5)
                self.loss = gui.add_number("loss [%]", 0.0, step=0.5)
                gui.add_button("Apply delay").on_click(lambda _: actions.apply_delay(self))
                self.delay_reply = gui.add_markdown("")
            with gui.add_folder("Coupling (both stations switch together)"):
                self.coupling_dd = gui.add_dropdown("coupling", COUPLINGS, initial_value="direct")
                self.wave_b = gui.add_number(
                    "wave impedance b [N m s/rad]",
                    WaveParams().b_nms_rad,
                    min=_WAVE_B["lo"],
                    max=_WAVE_B["hi"],
                    step=0.5,
                    hint=f"wave only: {_WAVE_B['doc']}",
                )
                gui.add_button("Switch coupling").on_click(lambda _: actions.apply_coupling(self))
                self.coupling_reply = gui.add_markdown("")
            self.sides: dict[str, SideControls] = {}
            for side in SIDES:
                with gui.add_folder(f"{side.capitalize()} gains", expand_by_default=False):
                    law = gui.add_dropdown("controller", CONTROLLERS, initial_value=CONTROLLERS[0])
                    obs = gui.add_dropdown("observer", OBSERVERS, initial_value=OBSERVERS[0])
                    gui.add_button(f"Switch {side} laws").on_click(lambda _, s=side: actions.select(self, s))
                    folder = gui.add_folder("gains")
                    apply = gui.add_button(f"Apply {side} gains")
                    apply.on_click(lambda _, s=side: actions.apply_gains(self, s))
                    self.sides[side] = SideControls(law, obs, folder, gui.add_markdown(""))
        with tabs.add_tab("Summary"):
            self.summary_md = gui.add_markdown("_running L2 and e_max over the current scenario_")
        self.shown_scenario: str | None = None
        self.shown_coupling: str | None = None
        #: the network emulation the inputs last showed (the stations'), SI: Apply sends what differs
        self.shown_delay: dict[str, float] | None = None

    def build_gains(self, side: str, specs: list[Any]) -> None:
        """The gain inputs of ``side``, once (values follow with every gains.show)."""
        c = self.sides[side]
        if not c.fields:
            groups: dict[str, Any] = {}
            with c.folder:
                for f in specs:
                    if f.group not in groups:
                        groups[f.group] = self.gui.add_folder(f.group, expand_by_default=False)
                    with groups[f.group]:
                        lo = "(" if f.lo_open else "["
                        hi = ")" if f.hi_open else "]"
                        c.fields[f.name] = self.gui.add_number(
                            f.label(), f.value, hint=f"{f.doc}; allowed {lo}{f.lo:g}, {f.hi:g}{hi}"
                        )
        for f in specs:
            c.specs[f.name] = f
            if f.name in c.fields:
                c.fields[f.name].value = f.value

    def _plot(self, title: str, labels: tuple[str, ...], colors: tuple[str, ...]) -> Any:
        series = (
            uplot.Series(label="t [s]"),
            *[uplot.Series(label=lab, stroke=c, width=1.5) for lab, c in zip(labels, colors, strict=True)],
        )
        empty = tuple(np.zeros(2, dtype=np.float32) for _ in range(len(labels) + 1))
        # padding: room above the top tick label, which uPlot otherwise clips
        return self.gui.add_uplot(
            data=empty,
            series=series,
            title=title,
            aspect=3.4,
            padding=(14, 8, 0, 0),
            # the y-axis wide enough for "−1,000" (uPlot's default 50 px cut its sign off)
            axes=(uplot.Axis(), uplot.Axis(size=64)),
            scales={"x": uplot.Scale(time=False, auto=True)},
            legend=uplot.Legend(show=True),
        )
