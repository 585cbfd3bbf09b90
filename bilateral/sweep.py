"""Studies: Monte-Carlo and grid sweeps over the plant, the wall, the link, the coupling and the gains.

A study is a base configuration, grid axes (every value with every other) and random inputs (each
a distribution), and a number of draws per grid point. Run ``i`` is grid point ``i // draws``,
draw ``i % draws``; its random inputs come from a generator seeded by ``(seed, i)`` alone, so a run
is the same whichever process, machine or order runs it (a resumed or distributed study gives
the rows a single process would). Each run is one lock-step simulation; :func:`run_row` returns
its inputs and metrics as one flat row (the Parquet row of ``teleop experiment sweep``).

A study file (TOML)::

    name = "stiff-1s-uncertain"
    seed = 1
    draws = 200                                  # per grid point

    [base]                                       # over the reference configuration (as --config)
    scenario = "contact-stiff"
    link = { m2s_delay_s = 1.0, s2m_delay_s = 1.0 }

    [vary]                                       # dotted configuration keys, SI units
    "slave_rig.inertia_factor" = { pm = 0.10 }   # uniform within +-10 % of the base value
    "slave_rig.muscle_f_factor" = { pm = 0.10 }
    "slave_rig.coulomb_nm" = { uniform = [0.0, 0.1] }
    "slave_rig.t_fill_s" = { normal = [0.027, 0.003] }
    "coupling.kind" = ["direct", "mmt"]          # a grid axis
    "link.delay_s" = [0.5, 1.0]                  # both directions

``link.delay_s`` sets both one-way delays. Every value is checked against its parameter's range
when the study is read (a draw outside it is clipped into it and the row says the value run).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import itertools
import json
import math
import tomllib
from collections.abc import Mapping
from typing import Any

import numpy as np

from . import kernels
from .config import SimConfig, apply, nested
from .params import ConfigError, Params
from .simulator import simulate

#: The distributions a random input may have: name -> its arguments' count and meaning.
DISTRIBUTIONS = {
    "pm": "one fraction f: uniform within base x (1 -+ f)",
    "uniform": "[lo, hi]",
    "normal": "[mean, sd] (clipped into the parameter's range)",
    "choice": "[a, b, ...], each equally likely",
}

#: Pseudo-keys that set several configuration keys to one value.
ALIASES = {"link.delay_s": ("link.m2s_delay_s", "link.s2m_delay_s")}

#: The metrics every row carries (beside its inputs), in this order.
METRICS = (
    "verdict",
    "l2_ms_deg",
    "emax_ms_deg",
    "l2_ds_deg",
    "transparency_rms_nm",
    "transparency_contact_rms_nm",
    "max_penetration_deg",
    "max_abs_delta_p_bar",
    "channel_energy_generated_j",
    "pc_dissipated_j",
    "contact_episodes",
    "drift_after_release_deg",
    "force_reflection_rms_nm",
    "steady_force_error_pct",
)
#: The verdict's margins and the transparency figures kept, as ``margin.X`` and ``transparency.X``.
MARGINS = ("pp_ratio", "pp_over_bound", "dp_at_limit_pct", "max_angle_deg", "episodes")
TRANSPARENCY = (
    "steady_force_error_pct",
    "peak_ratio",
    "force_step_max_nm",
    "k_felt_nm_rad",
    "master_offset_deg",
    "master_past_wall_deg",
    "slave_force_ratio",
)


@dataclasses.dataclass(frozen=True)
class Random:
    """A random input: ``kind`` one of :data:`DISTRIBUTIONS`, with its arguments."""

    kind: str
    args: tuple[Any, ...]


@dataclasses.dataclass(frozen=True)
class Study:
    """A checked study (see the module docstring).

    Attributes:
        name: What it is called (its output folder's default name).
        seed: The study's seed; run ``i``'s inputs come from ``(seed, i)``.
        draws: Random draws per grid point (1 without random inputs).
        base: The configuration every run starts from.
        grid: (key, values) axes, every value with every other.
        random: (key, distribution) inputs, drawn in this order.
    """

    name: str
    seed: int
    draws: int
    base: SimConfig
    grid: tuple[tuple[str, tuple[Any, ...]], ...]
    random: tuple[tuple[str, Random], ...]

    @functools.cached_property
    def points(self) -> list[dict[str, Any]]:
        """The grid's points, in run order."""
        keys = [k for k, _ in self.grid]
        return [dict(zip(keys, combo, strict=True)) for combo in itertools.product(*(v for _, v in self.grid))]

    @property
    def runs(self) -> int:
        return len(self.points) * self.draws

    def identity(self) -> str:
        """A digest of everything that decides the rows (a resumed study must match it)."""
        text = json.dumps(self.describe(), sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def describe(self) -> dict[str, Any]:
        """The study as plain data (written beside its results)."""
        from .params import as_dict

        return {
            "name": self.name,
            "seed": self.seed,
            "draws": self.draws,
            "runs": self.runs,
            "grid": {k: list(v) for k, v in self.grid},
            "vary": {k: {d.kind: list(d.args) if len(d.args) != 1 else d.args[0]} for k, d in self.random},
            "base": as_dict(self.base),
        }

    def inputs(self, i: int) -> dict[str, Any]:
        """Run ``i``'s inputs: its grid point, then its random draws (each within its range)."""
        if not 0 <= i < self.runs:
            raise IndexError(f"run {i} is not in 0..{self.runs - 1}")
        point = self.points[i // self.draws]
        rng = np.random.default_rng(np.random.SeedSequence([self.seed, i]))
        out = dict(point)
        base = apply(self.base, _nested(point))
        for key, dist in self.random:
            out[key] = _draw(key, dist, base, rng)
        return out

    def config(self, i: int) -> SimConfig:
        """Run ``i``'s configuration (its link seeded from ``(seed, i)`` too)."""
        seed = int(np.random.SeedSequence([self.seed, i, 1]).generate_state(1)[0] & 0x7FFFFFFF)
        return apply(self.base, {**_nested(self.inputs(i)), "seed": seed})


def _nested(flat: Mapping[str, Any]) -> dict[str, Any]:
    """Dotted keys (and :data:`ALIASES`) to the nested mapping :func:`bilateral.config.apply` takes."""
    return nested(flat, ALIASES)


def _field(base: SimConfig, key: str) -> tuple[Any, dict[str, Any]]:
    """The base value of a dotted key and its parameter's metadata (bounds, integer, options).

    Raises:
        ConfigError: No such parameter.
    """
    key = ALIASES.get(key, (key,))[0]
    node: Any = base
    *path, leaf = key.split(".")
    for p in path:
        node = getattr(node, p, None)
        if node is None and p == "wall_custom":
            from .environment import WallParams

            node = WallParams()
        if not isinstance(node, Params):
            raise ConfigError(key, f"{p!r} is not a parameter group of the configuration")
    fields = {f.name: f for f in dataclasses.fields(node)}
    if leaf not in fields:
        raise ConfigError(key, f"{leaf!r} is not a parameter of {type(node).__name__} ({', '.join(fields)})")
    return getattr(node, leaf), dict(fields[leaf].metadata)


def _clip(value: float, meta: dict[str, Any]) -> float:
    lo, hi = meta.get("lo"), meta.get("hi")
    if meta.get("lo_open") and lo is not None and value <= lo:
        value = math.nextafter(lo, math.inf)
    if lo is not None and value < lo:
        value = float(lo)
    if hi is not None and value > hi:
        value = float(hi)
    return value


def _draw(key: str, dist: Random, base: SimConfig, rng: np.random.Generator) -> Any:
    value, meta = _field(base, key)
    if dist.kind == "choice":
        return dist.args[int(rng.integers(len(dist.args)))]
    if dist.kind == "pm":
        f = float(dist.args[0])
        x = float(rng.uniform(value * (1.0 - f), value * (1.0 + f)))
    elif dist.kind == "uniform":
        x = float(rng.uniform(float(dist.args[0]), float(dist.args[1])))
    else:
        x = float(rng.normal(float(dist.args[0]), float(dist.args[1])))
    x = _clip(x, meta)
    return int(round(x)) if meta.get("integer") else x


def _random(key: str, spec: Mapping[str, Any]) -> Random:
    if len(spec) != 1:
        raise ConfigError(f"vary.{key}", f"one distribution ({', '.join(DISTRIBUTIONS)}), got {dict(spec)!r}")
    kind, args = next(iter(spec.items()))
    if kind not in DISTRIBUTIONS:
        raise ConfigError(f"vary.{key}", f"{kind!r} is not one of: {', '.join(DISTRIBUTIONS)}")
    a = tuple(args) if isinstance(args, list | tuple) else (args,)
    want = {"pm": 1, "uniform": 2, "normal": 2}.get(kind)
    if (want is not None and len(a) != want) or not a:
        raise ConfigError(f"vary.{key}", f"{kind} takes {DISTRIBUTIONS[kind]}, got {args!r}")
    if kind != "choice":
        if not all(isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x) for x in a):
            raise ConfigError(f"vary.{key}", f"{kind} takes finite numbers, got {args!r}")
        if kind == "pm" and not 0.0 <= a[0] < 1.0:
            raise ConfigError(f"vary.{key}", f"pm takes a fraction in [0, 1), got {a[0]!r}")
        if kind == "uniform" and not a[0] <= a[1]:
            raise ConfigError(f"vary.{key}", f"uniform takes [lo, hi] with lo <= hi, got {args!r}")
        if kind == "normal" and not a[1] >= 0.0:
            raise ConfigError(f"vary.{key}", f"normal takes [mean, sd] with sd >= 0, got {args!r}")
    return Random(kind, a)


#: At most this many runs in one study (a typo of a grid should not book the machine for a week).
MAX_RUNS = 1_000_000


def study(
    vary: Mapping[str, Any],
    base: SimConfig = SimConfig(),
    name: str = "study",
    seed: int = 0,
    draws: int = 1,
) -> Study:
    """A checked :class:`Study`: each grid value and each distribution's support applied once to
    ``base`` (so a wrong key or an out-of-range value fails here, saying which, not in run 412).

    Raises:
        ConfigError: A key, value or distribution that cannot be run.
    """
    if not isinstance(seed, int) or isinstance(seed, bool) or not 0 <= seed < 2**63:
        raise ConfigError("seed", f"a whole number >= 0, got {seed!r}")
    if not isinstance(draws, int) or isinstance(draws, bool) or draws < 1:
        raise ConfigError("draws", f"a whole number >= 1, got {draws!r}")
    grid: list[tuple[str, tuple[Any, ...]]] = []
    rand: list[tuple[str, Random]] = []
    for key in vary:
        if not isinstance(key, str) or key in ("seed",):
            raise ConfigError(f"vary.{key}", "not a configuration key one may vary")
        spec = vary[key]
        _field(base, key)
        if isinstance(spec, list | tuple):
            if not spec:
                raise ConfigError(f"vary.{key}", "an empty grid axis")
            for v in spec:
                apply(base, _nested({key: v}))  # each value is checked now
            grid.append((key, tuple(spec)))
        elif isinstance(spec, Mapping):
            r = _random(key, spec)
            for v in r.args if r.kind in ("uniform", "choice") else ():
                apply(base, _nested({key: v}))
            rand.append((key, r))
        else:
            apply(base, _nested({key: spec}))
            grid.append((key, (spec,)))  # a constant: a grid axis of one value
    if not rand and draws != 1:
        draws = 1  # nothing random: each grid point once
    out = Study(name, seed, draws, base, tuple(grid), tuple(rand))
    if out.runs > MAX_RUNS:
        raise ConfigError("draws", f"{out.runs} runs is more than {MAX_RUNS}")
    return out


def parse_study(text: str, source: str = "study", base: SimConfig = SimConfig()) -> Study:
    """A study from TOML text (see the module docstring).

    Raises:
        ConfigError: Malformed TOML, unknown keys, or values that cannot be run.
    """
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(source, f"not valid TOML: {e}") from None
    unknown = set(data) - {"name", "seed", "draws", "base", "vary"}
    if unknown:
        raise ConfigError(source, f"unknown key(s) {', '.join(sorted(unknown))} (name, seed, draws, base, vary)")
    b = data.get("base", {})
    if not isinstance(b, Mapping):
        raise ConfigError("base", "a table of configuration values")
    vary = data.get("vary", {})
    if not isinstance(vary, Mapping) or not vary:
        raise ConfigError("vary", "a table with at least one key to vary")
    name = data.get("name", "study")
    if not isinstance(name, str) or not name.replace("-", "").replace("_", "").isalnum() or len(name) > 64:
        raise ConfigError("name", f"letters, digits, - and _ (at most 64), got {name!r}")
    return study(vary, apply(base, b), name, data.get("seed", 0), data.get("draws", 1))


def _scalar(x: Any) -> Any:
    if isinstance(x, bool | str) or x is None:
        return x
    if isinstance(x, int | float | np.integer | np.floating):
        return float(x) if not isinstance(x, int | np.integer) else int(x)
    return None


def row(s: Study, i: int, metrics: Mapping[str, Any]) -> dict[str, Any]:
    """Run ``i``'s row: ``run``, its inputs (dotted keys), then :data:`METRICS`, ``margin.*`` and
    ``transparency.*`` (None where a run has no such figure)."""
    inputs = s.inputs(i)
    margins = metrics.get("verdict_margins") or {}
    transparency = metrics.get("transparency") or {}
    return {
        "run": i,
        **{k: inputs[k] for k in inputs},
        **{k: _scalar(metrics.get(k)) for k in METRICS},
        **{f"margin.{k}": _scalar(margins.get(k)) for k in MARGINS},
        **{f"transparency.{k}": _scalar(transparency.get(k)) for k in TRANSPARENCY},
    }


def run_row(s: Study, i: int) -> dict[str, Any]:
    """Simulate run ``i`` and return its :func:`row`."""
    return row(s, i, simulate(s.config(i)).metrics)


def run_rows(s: Study, runs: list[int]) -> list[dict[str, Any]]:
    """Several runs in this process (a backend's unit of work), the rig's kernel compiled where
    numba is installed (the rows are the same either way, bit for bit)."""
    with kernels.preferred(True):
        return [run_row(s, i) for i in runs]


def wilson(k: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """Wilson's 95 % interval for a rate of ``k`` in ``n``."""
    if n == 0:
        return (0.0, 1.0)
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return (max(0.0, c - h), min(1.0, c + h))


#: The metrics whose percentiles the summary lists.
SUMMARY_METRICS = (
    "l2_ms_deg",
    "max_abs_delta_p_bar",
    "channel_energy_generated_j",
    "transparency.steady_force_error_pct",
    "transparency.force_step_max_nm",
    "margin.pp_ratio",
)
VERDICTS = ("stable", "sustained", "bouncing", "divergent")


def summarise(s: Study, rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One entry per grid point: its runs, each verdict's rate with its 95 % interval, and the
    5th/50th/95th percentiles of :data:`SUMMARY_METRICS` (over the runs that have the figure)."""
    out = []
    keys = [k for k, _ in s.grid]
    for point in s.points:
        mine = [r for r in rows if all(r.get(k) == v for k, v in point.items())]
        n = len(mine)
        entry: dict[str, Any] = {"point": {k: point[k] for k in keys}, "runs": n, "verdicts": {}, "percentiles": {}}
        seen = sorted({str(r.get("verdict")) for r in mine}, key=lambda v: (v not in VERDICTS, v))
        for v in dict.fromkeys([*VERDICTS, *seen]):
            k = sum(1 for r in mine if r.get("verdict") == v)
            if k or v in VERDICTS:
                lo, hi = wilson(k, n)
                entry["verdicts"][v] = {"count": k, "rate": k / n if n else math.nan, "ci95": [lo, hi]}
        for m in SUMMARY_METRICS:
            xs = np.array([r[m] for r in mine if isinstance(r.get(m), float) and math.isfinite(r[m])])
            entry["percentiles"][m] = (
                {"p5": float(np.percentile(xs, 5)), "p50": float(np.median(xs)), "p95": float(np.percentile(xs, 95))}
                if xs.size
                else None
            )
        out.append(entry)
    return out


def render_markdown(s: Study, summary: list[dict[str, Any]]) -> str:
    """The summary as two tables: verdict rates per grid point, then the metrics' percentiles."""
    keys = [k for k, _ in s.grid] or ["(all)"]
    lines = [
        "| " + " | ".join(keys) + " | runs | " + " | ".join(f"{v} (95 % CI)" for v in VERDICTS) + " |",
        "|" + "---|" * (len(keys) + 1 + len(VERDICTS)),
    ]
    for e in summary:
        pt = [str(e["point"].get(k, "")) for k in keys] if s.grid else [""]
        cells = []
        for v in VERDICTS:
            d = e["verdicts"][v]
            cells.append(f"{d['rate'] * 100:.1f} % ({d['ci95'][0] * 100:.1f}-{d['ci95'][1] * 100:.1f})")
        lines.append("| " + " | ".join([*pt, str(e["runs"]), *cells]) + " |")
    lines += ["", "| " + " | ".join(keys) + " | metric | p5 | p50 | p95 |", "|" + "---|" * (len(keys) + 4)]
    for e in summary:
        pt = [str(e["point"].get(k, "")) for k in keys] if s.grid else [""]
        for m, p in e["percentiles"].items():
            if p is not None:
                lines.append("| " + " | ".join([*pt, m, f"{p['p5']:.4g}", f"{p['p50']:.4g}", f"{p['p95']:.4g}"]) + " |")
    return "\n".join(lines)
