"""What the command groups share: configuration files, JSON output, progress, tool sessions, replies."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from bilateral.params import ConfigError

if TYPE_CHECKING:
    from bilateral.config import SimConfig


def jsonable(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    return x


def print_json(obj: Any) -> None:
    print(json.dumps(jsonable(obj), indent=2, ensure_ascii=False))


class Progress:
    """Progress on stderr with the time so far and an estimate of the time left: a rewritten line on a
    terminal, a line per finished run otherwise (``[3/8] fntsmc-soft done · 4 s, about 7 s left``)."""

    def __init__(self, enabled: bool = True) -> None:
        self.enabled = enabled
        self.tty = sys.stderr.isatty()
        self._last = ""
        self._t0 = time.monotonic()

    def timing(self, i: int, n: int, frac: float) -> str:
        """``12 s, about 30 s left`` (the share done so far projected; nothing left: the total)."""
        elapsed = time.monotonic() - self._t0
        done = min(1.0, (i + min(max(frac, 0.0), 1.0)) / max(n, 1))
        if done >= 1.0:
            return f"{elapsed:.0f} s in all"
        if done <= 0.0:
            return f"{elapsed:.0f} s"
        return f"{elapsed:.0f} s, about {elapsed * (1.0 - done) / done:.0f} s left"

    def __call__(self, label: str, i: int, n: int, frac: float) -> None:
        if not self.enabled:
            return
        if self.tty:
            sys.stderr.write(f"\r[{i + 1}/{n}] {label:<24} {frac * 100:5.1f}% · {self.timing(i, n, frac):<28}")
            if frac >= 1.0 and i + 1 == n:
                sys.stderr.write("\n")
            sys.stderr.flush()
        elif frac >= 1.0 and label != self._last:
            self._last = label
            print(f"[{i + 1}/{n}] {label} done · {self.timing(i, n, frac)}", file=sys.stderr, flush=True)


def load_config_file(path: str | None, base: SimConfig | None = None) -> SimConfig:
    """``base`` (default: the reference configuration), overridden by a TOML file if one is given.
    (The configuration's modules, numpy with them, load here: not when ``teleop`` starts.)"""
    from bilateral.config import SimConfig, parse_toml

    if base is None:
        base = SimConfig()
    if not path:
        return base
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as err:
        raise ConfigError(path, f"cannot read the configuration file: {err.strerror}") from None
    except UnicodeDecodeError:
        raise ConfigError(path, "the configuration file is not UTF-8 text") from None
    return parse_toml(text, path, base)


def base_config(args: argparse.Namespace, base: SimConfig | None = None) -> SimConfig:
    return load_config_file(getattr(args, "config", None), base)


def tool_session(args: argparse.Namespace) -> Any:
    """:func:`services.zenoh_setup.tool_session`, imported when a command needs it (not at start)."""
    from services.zenoh_setup import tool_session as open_tool_session

    return open_tool_session(args)


#: Addresses that keep a server on this machine.
LOOPBACK = ("127.0.0.1", "localhost", "::1")


def warn_beyond_loopback(tool: str, host: str, what: str, consequence: str) -> None:
    """One warning line when a server without authentication binds beyond loopback."""
    if host not in LOOPBACK:
        print(
            f"teleop {tool}: warning: bound beyond loopback and {what} has no authentication; {consequence}",
            file=sys.stderr,
            flush=True,
        )


def sides(arg: str | None) -> list[str]:
    return ["master", "slave"] if arg in (None, "both") else [arg]


def report(replies: dict[str, Any], as_json: bool, show: Any) -> int:
    ok = all(r.ok for r in replies.values())
    if as_json:
        print_json(
            {side: ({"ok": True, **r.data} if r.ok else {"ok": False, "error": r.error}) for side, r in replies.items()}
        )
    else:
        for side, r in replies.items():
            if r.ok:
                print(f"{side}: {show(r.data)}")
                if r.data.get("warning"):
                    print(f"{side}: {r.data['warning']}", file=sys.stderr)
            else:
                print(f"{side}: error: {r.error}", file=sys.stderr)
    return 0 if ok else 1


def fmt_delay(d: dict[str, Any]) -> str:
    """The network emulation as the wire carries it (seconds, loss a fraction), read in ms and %."""
    return (
        f"m2s {d['m2s_s'] * 1e3:g} ms, s2m {d['s2m_s'] * 1e3:g} ms, jitter {d['jitter_s'] * 1e3:g} ms, "
        f"loss {d['loss'] * 100:g} %"
    )


#: What a station's loop runs at: the paper's 200 Hz by default, up to 1 kHz.
RATE_HZ_RANGE = (1.0, 1000.0)


def check_rate_hz(rate_hz: float) -> None:
    """Refuse, in Hz, a loop rate a station does not run at."""
    lo, hi = RATE_HZ_RANGE
    if not lo <= rate_hz <= hi:
        raise ConfigError("rate-hz", f"{rate_hz:g} Hz is out of range (allowed {lo:g} to {hi:g} Hz)")


def check_runnable(cfg: SimConfig, period_s: float, which: tuple[str, ...] = ("master", "slave")) -> None:
    """Refuse, with the usual one line, gains or a coupling that would be unstable at ``period_s``."""
    from bilateral.coupling import coupling_problems
    from bilateral.station import side_problems

    for name in which:
        for key, why in side_problems(getattr(cfg, name), cfg.nominal, period_s):
            raise ConfigError(f"{name}.{key}", why)
    for key, why in coupling_problems(cfg.coupling, period_s):
        raise ConfigError(f"coupling.{key}", why)


def check_record_path(path: str | None, overwrite: bool) -> None:
    """Refuse, before anything starts, a ``--record`` file that exists (unless ``--overwrite``) or
    is a symbolic link (the writer refuses both again when it creates the file)."""
    if not path:
        return
    p = Path(path)
    if p.is_symlink():
        raise ConfigError("record", f"{path} is a symbolic link: a recording is never written through one")
    if p.exists() and not overwrite:
        raise ConfigError("record", f"{path} exists: give another name, or --overwrite to replace it")
