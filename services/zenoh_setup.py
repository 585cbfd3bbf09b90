"""Zenoh configuration, parsed once for every process (stations, router, CLI, dashboard).

Out of the box everything runs peer to peer on loopback with scouting off: the master listens on
``tcp/127.0.0.1:7447``, the slave on ``tcp/127.0.0.1:7448``, each connects to the other, and the
tools connect to both. ``--connect``, ``--listen`` and ``--zenoh-config FILE.json5`` replace those
defaults for other hosts or routers; ``--mode`` picks peer or client; ``--scout`` turns multicast
discovery on.
"""

from __future__ import annotations

import argparse
import errno
import json
import re
import socket
import ssl
from typing import Any

import zenoh

from bilateral.params import ConfigError
from protocol.keys import DEFAULT_RIG, check_rig

DEFAULT_PORTS = {"master": 7447, "slave": 7448, "router": 7446}


def add_zenoh_arguments(parser: argparse.ArgumentParser) -> None:
    """The Zenoh options every process takes."""
    g = parser.add_argument_group("zenoh")
    g.add_argument("--rig", default=DEFAULT_RIG, type=rig_name, help="rig name (key prefix teleop/<rig>/)")
    g.add_argument(
        "--connect",
        "-e",
        metavar="ENDPOINT",
        action="append",
        help="endpoint to connect to, e.g. tcp/10.0.0.2:7448 (repeatable)",
    )
    g.add_argument(
        "--listen",
        "-l",
        metavar="ENDPOINT",
        action="append",
        help="endpoint to listen on, e.g. tcp/0.0.0.0:7447 (repeatable)",
    )
    g.add_argument("--zenoh-config", metavar="FILE.json5", help="a Zenoh configuration file")
    g.add_argument("--mode", choices=["peer", "client"], help="Zenoh session mode (default peer)")
    g.add_argument("--scout", action="store_true", help="enable multicast scouting (off by default)")


def rig_name(text: str) -> str:
    """``--rig``: a valid rig name, or argparse's one line saying what a name may hold."""
    try:
        return check_rig(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


#: The transports an endpoint may name (Zenoh's ``<protocol>/<address>``).
PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws", "unixsock-stream", "unixpipe", "serial", "vsock")


def check_endpoints(flag: str, endpoints: list[str]) -> list[str]:
    """Endpoints as Zenoh takes them (``tcp/10.0.0.2:7447``); a missing or unknown protocol is one
    line with the corrected form, before Zenoh's own parser turns it into a traceback.

    Raises:
        ConfigError: The first endpoint that is not ``<protocol>/<address>``.
    """
    for ep in endpoints:
        proto, slash, address = ep.partition("/")
        if not slash or proto not in PROTOCOLS or not address:
            fixed = f"tcp/{ep}" if not slash and ep else "tcp/<host>:<port>"
            raise ConfigError(
                flag.lstrip("-"),
                f"{ep!r} is not an endpoint; write it as <protocol>/<host>:<port>, e.g. {fixed} "
                f"(protocols: {', '.join(PROTOCOLS[:4])}, ...)",
            )
    return endpoints


def default_endpoints(role: str, host: str = "127.0.0.1") -> tuple[list[str], list[str]]:
    """(listen, connect) endpoints of ``role`` on one host: master, slave, router or tool."""
    m, s = f"tcp/{host}:{DEFAULT_PORTS['master']}", f"tcp/{host}:{DEFAULT_PORTS['slave']}"
    if role == "master":
        return [m], [s]
    if role == "slave":
        return [s], [m]
    if role == "router":
        return [f"tcp/{host}:{DEFAULT_PORTS['router']}"], []
    return [], [m, s]


def make_config(args: argparse.Namespace, role: str) -> zenoh.Config:
    """A ``zenoh.Config`` for ``role`` from the parsed options.

    A config file is taken as the base; explicit ``--listen``/``--connect`` replace its endpoints;
    without either, the loopback defaults apply (unless the file sets its own).
    """
    path = getattr(args, "zenoh_config", None)
    conf = load_config_file(path) if path else zenoh.Config()
    listen, connect = default_endpoints(role)
    if getattr(args, "mode", None) == "client":
        listen = []  # a client only dials out (to a router)
    if role == "router":
        conf.insert_json5("mode", json.dumps("router"))
    elif args.mode:
        conf.insert_json5("mode", json.dumps(args.mode))
    elif not path:
        conf.insert_json5("mode", json.dumps("peer"))
    if args.listen is not None:
        conf.insert_json5("listen/endpoints", json.dumps(check_endpoints("--listen", args.listen)))
    elif not path:
        conf.insert_json5("listen/endpoints", json.dumps(listen))
    if args.connect is not None:
        conf.insert_json5("connect/endpoints", json.dumps(check_endpoints("--connect", args.connect)))
    elif not path:
        conf.insert_json5("connect/endpoints", json.dumps(connect))
    if not path or args.scout:
        conf.insert_json5("scouting/multicast/enabled", json.dumps(bool(args.scout)))
    return conf


def open_session(conf: zenoh.Config) -> Any:
    """Open a session; a refused or unreachable endpoint, a bad certificate or password, or a bad
    config raises :class:`SystemExit` with one readable line (and exit status 1), never a hang:
    a client gives up after its connect timeout. Zenoh only says it could not connect, so the
    line adds what :func:`diagnose` finds out about the first endpoint."""
    zenoh.try_init_log_from_env()  # type: ignore[no-untyped-call]  # Zenoh's own log, as RUST_LOG asks
    try:
        return zenoh.open(conf)
    except Exception as err:  # zenoh.ZError, and config errors surfacing as other types
        text = re.sub(r" at \S+\.rs:\d+\.?", "", " ".join(str(err).split()))
        raise SystemExit(f"teleop: cannot open the Zenoh session: {diagnose(conf) or text}") from None


def _cfg(conf: zenoh.Config, key: str) -> Any:
    try:
        return json.loads(conf.get_json(key))
    except Exception:
        return None


def listen_endpoints(conf: zenoh.Config) -> list[str]:
    """The endpoints ``conf`` listens on (the per-mode form flattened)."""
    endpoints = _cfg(conf, "listen/endpoints") or []
    if isinstance(endpoints, dict):
        endpoints = [e for v in endpoints.values() for e in (v or [])]
    return [str(e) for e in endpoints]


def _busy_listen_endpoint(conf: zenoh.Config) -> str:
    """The first TCP/TLS listen endpoint whose port something else already holds, or ''."""
    for ep in listen_endpoints(conf):
        m = re.match(r"^(tcp|tls)/\[?([^\]]+?)\]?:(\d+)", ep)
        if not m or int(m.group(3)) == 0:
            continue
        family = socket.AF_INET6 if ":" in m.group(2) else socket.AF_INET
        with socket.socket(family, socket.SOCK_STREAM) as sock:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # TIME_WAIT is not "in use"
            try:
                sock.bind((m.group(2), int(m.group(3))))
            except OSError as err:
                if err.errno == errno.EADDRINUSE:
                    return ep
    return ""


def diagnose(conf: zenoh.Config, timeout_s: float = 3.0) -> str:
    """Why a client could not connect: endpoint unreachable, TLS refused, or authentication.

    Returns an empty string when nothing more specific can be said.
    """
    busy = _busy_listen_endpoint(conf)
    if busy:
        return (
            f"cannot listen on {busy}: the port is already in use (another station, or `teleop demo`, "
            "running? `teleop status` shows the stations of a rig); stop it, or give this process another "
            "--listen endpoint: for a station that is a second rig (its own --rig), since a second master or "
            "slave of the same rig is refused"
        )
    endpoints = _cfg(conf, "connect/endpoints") or []
    if isinstance(endpoints, dict):  # per-mode form
        endpoints = [e for v in endpoints.values() for e in (v or [])]
    if not endpoints:
        return ""
    ep = str(endpoints[0])
    m = re.match(r"^(tcp|tls|udp|quic)/\[?([^\]]+?)\]?:(\d+)", ep)
    if not m:
        return ""
    proto, host, port = m.group(1), m.group(2), int(m.group(3))
    if proto in ("tcp", "tls"):
        try:
            sock = socket.create_connection((host, port), timeout=timeout_s)
        except OSError as err:
            return f"endpoint {ep} is not reachable ({err.strerror or err})"
        with sock:
            if proto == "tls":
                ca = _cfg(conf, "transport/link/tls/root_ca_certificate")
                cert = _cfg(conf, "transport/link/tls/connect_certificate")
                key = _cfg(conf, "transport/link/tls/connect_private_key")
                try:
                    ctx = ssl.create_default_context(cafile=ca) if ca else ssl.create_default_context()
                    ctx.check_hostname = bool(_cfg(conf, "transport/link/tls/verify_name_on_connect"))
                    if cert and key:
                        ctx.load_cert_chain(cert, key)
                    with ctx.wrap_socket(sock, server_hostname=host) as tls:
                        tls.settimeout(timeout_s)
                        tls.recv(1)  # a refused client certificate shows up as an alert here
                except ssl.SSLError as err:
                    reason = getattr(err, "reason", None) or str(err)
                    who = "this process's certificate" if "ALERT" in str(reason).upper() else "the server's certificate"
                    return f"TLS with {ep} failed: {who} was refused ({str(reason).lower().replace('_', ' ')})"
                except (OSError, ValueError) as err:
                    if isinstance(err, socket.timeout):
                        pass  # handshake done, nothing to read: TLS is fine
                    else:
                        return f"TLS setup for {ep} failed: {err}"
        user = _cfg(conf, "transport/auth/usrpwd/user")
        if user:
            return f"{ep} accepted the link but refused the session: check the user/password ({user!r})"
        return f"{ep} is reachable but refused the Zenoh session (mode, protocol or access rules)"
    return ""


#: Passwords no configuration may use: the templates' placeholder and those this project once shipped.
SHIPPED_PASSWORDS = frozenset(
    {
        "@PASSWORD@",
        *(f"change-me-{who}" for who in ("router", "master", "slave", "dashboard", "cli", "observer", "recorder")),
    }
)


def shipped_password(conf: zenoh.Config) -> str:
    """Which user of ``conf`` (its own, or one in its router's dictionary file) has a shipped
    password, or ''."""
    user = _cfg(conf, "transport/auth/usrpwd/user")
    if _cfg(conf, "transport/auth/usrpwd/password") in SHIPPED_PASSWORDS:
        return str(user)
    dictionary = _cfg(conf, "transport/auth/usrpwd/dictionary_file")
    if dictionary:
        try:
            with open(dictionary, encoding="utf-8") as f:
                for line in f:
                    name, _, password = line.strip().partition(":")
                    if password in SHIPPED_PASSWORDS:
                        return f"{name} (in {dictionary})"
        except OSError:
            pass  # Zenoh itself says it cannot read it
    return ""


def load_config_file(path: str) -> zenoh.Config:
    """A Zenoh config file, or one readable line naming the file and the problem; a file with a
    placeholder or shipped default password is refused (deploy/make-secure.sh generates them)."""
    try:
        conf = zenoh.Config.from_file(path)
    except Exception as err:
        raise SystemExit(f"teleop: cannot read Zenoh config {path}: {' '.join(str(err).split())}") from None
    who = shipped_password(conf)
    if who:
        raise SystemExit(
            f"teleop: {path} uses a placeholder or shipped default password for {who}: generate the "
            "credentials with deploy/make-secure.sh DIR and use DIR's configurations"
        )
    return conf


def undeclare_all(entities: Any) -> None:
    """Undeclare subscribers, publishers, tokens: each one, whatever the others do (a session
    already closing may refuse some)."""
    for e in entities:
        try:
            e.undeclare()
        except Exception:
            pass


def tool_session(args: argparse.Namespace) -> Any:
    """A tool's session (the CLI's commands, bag, replay --publish) from its Zenoh arguments."""
    return open_session(make_config(args, "tool"))
