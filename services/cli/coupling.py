"""`teleop coupling`: show the coupling between the stations, or switch both stations together."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from bilateral.coupling import COUPLINGS
from services.cli.common import report, tool_session
from services.zenoh_setup import add_zenoh_arguments

#: command-line option -> (the coupling's dotted parameter, type)
OPTIONS: dict[str, tuple[str, type]] = {
    "b": ("wave.b_nms_rad", float),
    "wave-filter-hz": ("wave.filter_hz", float),
    "wave-drift-gain": ("wave.drift_gain_per_s", float),
    "ports": ("tdpa.ports", str),
    "pc-limit": ("tdpa.pc_limit", float),
    "tdpa-drift-gain": ("tdpa.drift_gain_per_s", float),
    "forgetting": ("mmt.forgetting", float),
    "k-max": ("mmt.k_max_nm_rad", float),
    "force-margin": ("mmt.force_margin_nm", float),
}


def add_coupling_options(p: argparse.ArgumentParser, with_kind: bool = True) -> None:
    """``--coupling C`` and the coupling parameters (wave's --b and the rest)."""
    if with_kind:
        p.add_argument(
            "--coupling",
            choices=COUPLINGS,
            help="how the stations are coupled across the delay (default direct, the paper's)",
        )
    g = p.add_argument_group("coupling parameters (ranges: teleop coupling show)")
    for opt, (path, kind) in OPTIONS.items():
        g.add_argument(
            f"--{opt}", type=kind, dest=f"cp_{opt.replace('-', '_')}", metavar="X" if kind is float else "S", help=path
        )


def coupling_params(args: argparse.Namespace) -> dict[str, Any]:
    """The dotted parameters given on the command line."""
    out = {}
    for opt, (path, _) in OPTIONS.items():
        v = getattr(args, f"cp_{opt.replace('-', '_')}", None)
        if v is not None:
            out[path] = v
    return out


def coupling_overrides(args: argparse.Namespace, kind: str | None = None) -> dict[str, Any]:
    """``{"coupling": {...}}`` for :func:`bilateral.config.apply`, empty if nothing was given
    (``kind``, else ``--coupling``, names the coupling)."""
    from services.requests import merge, nested

    over: dict[str, Any] = {}
    kind = kind or getattr(args, "coupling", None)
    if kind:
        over["kind"] = kind
    for path, v in coupling_params(args).items():
        merge(over, nested(path, v))
    return {"coupling": over} if over else {}


def fmt(d: dict[str, Any]) -> str:
    e = d.get("energy", {})
    params = ", ".join(f"{k} {v:g}" if isinstance(v, float) else f"{k} {v}" for k, v in d.get("params", {}).items())
    text = f"{d['coupling']}" + (f" ({params})" if params else "")
    text += (
        f"; energy in {e.get('e_in_j', 0.0):.4f} J, out {e.get('e_out_j', 0.0):.4f} J, "
        f"W {e.get('w_j', 0.0):.4f} J, PC dissipated {e.get('pc_dissipated_j', 0.0):.4f} J"
    )
    for key, why in d.get("bounds", {}).items():
        text += f"; {key}: {why}"
    if d.get("peer_mismatch"):
        text += "; the peer's samples say it runs another coupling"
    return text


def run(args: argparse.Namespace) -> int:
    from protocol.client import ask, switch_coupling

    if args.action == "set" and not args.kind:
        print("teleop coupling set: name the coupling: " + ", ".join(COUPLINGS), file=sys.stderr)
        return 2
    if args.action == "set":  # a mistake is one line before connecting (the stations validate again)
        from bilateral.config import SimConfig, apply

        apply(SimConfig(), coupling_overrides(args, args.kind))
    session = tool_session(args)
    try:
        if args.action == "show":
            replies = {s: ask(session, args.rig, s, "coupling.show") for s in ("master", "slave")}
        else:
            notes: list[str] = []
            replies = switch_coupling(session, args.rig, args.kind, coupling_params(args), notes)
            for line in notes:
                print(line, file=sys.stderr)
        code = report(replies, args.json, fmt)
        kinds = {r.data["coupling"] for r in replies.values() if r.ok}
        if code == 0 and len(kinds) > 1:
            print("the stations run different couplings: teleop coupling set <name> switches both", file=sys.stderr)
            code = 1
        return code
    finally:
        session.close()


def add_parser(sub: Any) -> None:
    """Add this group's subcommand(s) to ``sub``."""
    c = sub.add_parser("coupling", help="show the coupling, or switch both stations to another one")
    c.add_argument("action", choices=["show", "set"])
    c.add_argument("kind", nargs="?", choices=COUPLINGS, help="set: the coupling to switch to")
    add_coupling_options(c, with_kind=False)
    c.add_argument("--json", action="store_true")
    add_zenoh_arguments(c)
    c.set_defaults(func=run)
