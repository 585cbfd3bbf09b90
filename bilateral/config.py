"""The whole system's configuration as one validated tree, and its TOML loader.

``SimConfig()`` is the reference configuration (docs/design.md). A TOML file mirrors the
tree, e.g.::

    scenario = "contact-stiff"
    [slave.gains.fntsmc]
    lambda = 8.0
    rho1 = 10.0
    [master_rig]
    coulomb_nm = 0.08

Unknown keys and bad values are rejected with the dotted key, the value and the allowed range.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Mapping
from typing import Any

from .arming import ArmingParams
from .coupling import CouplingParams
from .environment import WALL_PRESETS, OperatorParams, WallParams, wall_preset
from .model import NominalParams
from .params import ConfigError, Params, choice, param, with_values
from .plant import RigParams
from .scenarios import SCENARIOS, Scenario, ScenarioParams, make_scenario
from .station import ImpedanceParams, ReferenceFilterParams, SideParams, WatchdogParams


@dataclasses.dataclass(frozen=True)
class LinkParams(Params):
    """Emulated network between the stations (per direction)."""

    m2s_delay_s: float = param(0.0, 0, 10, unit="s", doc="master -> slave one-way delay")
    s2m_delay_s: float = param(0.0, 0, 10, unit="s", doc="slave -> master one-way delay")
    jitter_s: float = param(0.0, 0, 10, unit="s", doc="uniform +- jitter on each delay")
    loss: float = param(0.0, 0, 1, unit="", doc="probability that a sample is dropped")
    transport_s: float = param(
        0.0,
        0,
        1,
        unit="s",
        doc="wire latency added before the emulated delay; 0 = the ideal rig "
        "(the delay set is the delay the samples see)",
    )

    def emulation(self) -> dict[str, float]:
        """What the emulation is, as requests, replies, the status and ``teleop sim --json`` carry it:
        ``{m2s_s, s2m_s, jitter_s, loss}`` (seconds; loss a fraction)."""
        return {"m2s_s": self.m2s_delay_s, "s2m_s": self.s2m_delay_s, "jitter_s": self.jitter_s, "loss": self.loss}


@dataclasses.dataclass(frozen=True)
class SimConfig(Params):
    """Everything a run needs; the defaults are the reference configuration (docs/design.md)."""

    scenario: str = choice("free-space", SCENARIOS, doc="which experiment")
    duration_s: float = param(0.0, 0, 1e5, unit="s", doc="run length; 0 = the scenario's own")
    dt_s: float = param(
        0.005, 1e-4, 1.0, unit="s", doc="control period, paper Sec. IV (5 ms); a station's is its --rate-hz"
    )
    seed: int = param(0, 0, 2**31 - 1, integer=True, unit="", doc="seeds the link's jitter and loss")
    wall: str = choice("scenario", ("scenario", *WALL_PRESETS), doc="override the scenario's wall preset")
    nominal: NominalParams = NominalParams()
    master: SideParams = SideParams()
    slave: SideParams = SideParams()
    master_rig: RigParams = RigParams(inertia_factor=1.1)
    slave_rig: RigParams = RigParams(inertia_factor=0.9)
    impedance: ImpedanceParams = ImpedanceParams()
    reference_filter: ReferenceFilterParams = ReferenceFilterParams()
    watchdog: WatchdogParams = WatchdogParams()
    operator: OperatorParams = OperatorParams()
    wall_custom: WallParams | None = None
    link: LinkParams = LinkParams()
    coupling: CouplingParams = CouplingParams()
    scenarios: ScenarioParams = ScenarioParams()
    arming: ArmingParams = ArmingParams()

    def resolve_scenario(self) -> Scenario:
        """The scenario with this configuration's wall choice applied."""
        wall = self.wall_custom if self.wall_custom is not None else None
        if wall is None and self.wall != "scenario":
            wall = wall_preset(self.wall)
        return make_scenario(self.scenario, self.scenarios, wall)

    def run_length_s(self) -> float:
        """Duration actually simulated [s]."""
        if self.duration_s > 0.0:
            return self.duration_s
        length = self.resolve_scenario().duration_s
        if not math.isfinite(length):
            raise ConfigError("duration_s", f"scenario {self.scenario!r} has no end; give a duration > 0")
        return length

    def encoder_quantum(self, side: str) -> float:
        """Encoder step [rad] of one side's rig (0 if unquantised)."""
        rig = self.master_rig if side == "master" else self.slave_rig
        return 2 * math.pi / rig.encoder_counts if rig.encoder_counts else 0.0


def nested(values: Mapping[str, Any], aliases: Mapping[str, tuple[str, ...]] | None = None) -> dict[str, Any]:
    """The nested overrides :func:`apply` takes, from dotted keys (``link.m2s_delay_s``); a key of
    ``aliases`` sets each of the keys it names.

    Raises:
        ConfigError: A key that sets both a value and a section under it.
    """
    out: dict[str, Any] = {}
    for name, value in values.items():
        for key in (aliases or {}).get(name, (name,)):
            *path, leaf = key.split(".")
            node = out
            for p in path:
                node = node.setdefault(p, {})
                if not isinstance(node, dict):
                    raise ConfigError(name, f"{key!r} sets both a value and a section")
            node[leaf] = value
    return out


def apply(config: SimConfig, values: Mapping[str, Any]) -> SimConfig:
    """``config`` with a nested mapping of overrides applied (validated, dotted-key errors)."""
    values = dict(values)
    custom = values.pop("wall_custom", None)
    out = with_values(config, values)
    if custom is not None:
        if not isinstance(custom, Mapping):
            raise ConfigError("wall_custom", f"expected a table of values, got {custom!r}")
        out = dataclasses.replace(out, wall_custom=with_values(out.wall_custom or WallParams(), custom, "wall_custom"))
    return out


def parse_toml(text: str, source: str = "config", base: SimConfig = SimConfig()) -> SimConfig:
    """Apply TOML text over ``base`` (the caller reads the file; this library does no I/O).

    Args:
        text: The TOML document.
        source: Name used in error messages (usually the file path).
        base: Configuration the file's values override.

    Raises:
        ConfigError: TOML syntax, unknown key or invalid value.
    """
    if len(text) > MAX_TOML_CHARS:
        raise ConfigError(source, f"{len(text)} characters: a configuration is at most {MAX_TOML_CHARS}")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(source, f"not valid TOML: {err}") from None
    except RecursionError:
        raise ConfigError(source, "not a configuration: nested deeper than TOML can be read") from None
    return apply(base, data)


#: The longest configuration text read (the whole tree with every comment is a few kilobytes).
MAX_TOML_CHARS = 1_000_000
