"""bilateral/ imports nothing but numpy, scipy and the standard library's pure modules."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ALLOWED = {
    "numpy",
    "scipy",
    "__future__",
    "dataclasses",
    "math",
    "typing",
    "collections",
    "random",
    "tomllib",
    "functools",
    "itertools",
    "enum",
    "abc",
    "bisect",
    "heapq",
    "operator",
    "contextlib",
    "hashlib",  # a study's identity
    "json",  # (pure text, no I/O)
    "numba",  # the optional compiler of bilateral.kernels (no I/O; absent, the kernels run as Python)
}
ROOT = Path(__file__).resolve().parents[1] / "bilateral"


def imported_roots(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names


def test_bilateral_is_pure() -> None:
    files = sorted(ROOT.glob("*.py"))
    assert len(files) >= 10
    bad = {f.name: sorted(imported_roots(f) - ALLOWED) for f in files if imported_roots(f) - ALLOWED}
    assert bad == {}


def test_bilateral_calls_no_clock_print_or_open() -> None:
    forbidden = {"print", "open", "input"}
    for f in ROOT.glob("*.py"):
        for node in ast.walk(ast.parse(f.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Name):
                assert node.func.id not in forbidden, f"{f.name}:{node.lineno} calls {node.func.id}()"


PROJECT = Path(__file__).resolve().parents[1]
THIRD_PARTY = {"zenoh", "viser", "msgpack", "numpy", "scipy", "matplotlib"}


def project_imports(package: str) -> dict[str, set[str]]:
    """File -> the top-level modules it imports, for every file of ``package`` (recursively)."""
    return {str(f.relative_to(PROJECT)): imported_roots(f) for f in sorted((PROJECT / package).rglob("*.py"))}


def test_layers_import_only_downwards() -> None:
    """bilateral <- protocol <- services; web_ui uses protocol (and the pure metrics), never services;
    nothing installed imports bench/, tests/ or examples/, and protocol opens no Zenoh itself.

    protocol may import bilateral (a choice, see docs/design.md): the control sample is defined once,
    in bilateral/sample.py, and its codec derives from that definition; bilateral stays the bottom
    layer and imports nothing of the project."""
    rules = {
        "protocol": {"zenoh", "viser", "services", "web_ui", "bench", "tests", "examples"},
        "services": {"bench", "tests", "examples", "viser"},
        "web_ui": {"services", "bench", "tests", "examples"},
        "bilateral": {"protocol", "services", "web_ui", "bench", "tests", "examples"}
        | (THIRD_PARTY - {"numpy", "scipy"}),
    }
    bad = {
        f: sorted(names & forbidden)
        for pkg, forbidden in rules.items()
        for f, names in project_imports(pkg).items()
        if names & forbidden
    }
    # the dashboard process itself is started by `teleop dashboard`, which is services/cli/dashboard.py
    # importing web_ui lazily; that is the one allowed edge from services to web_ui
    assert bad == {}
    services_to_web = {f for f, names in project_imports("services").items() if "web_ui" in names}
    assert services_to_web <= {"services/cli/dashboard.py"}, services_to_web


def _modules_imported(path: Path) -> set[str]:
    """Every module a file imports, in full (``services.cli.common``), wherever the import stands."""
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.add(node.module)
            out |= {f"{node.module}.{a.name}" for a in node.names}
    return out


def test_nothing_outside_the_cli_imports_the_cli() -> None:
    """The CLI is the top: recordings, bag, replay, the stations and the dashboard never import it
    (they once did, through a 15-module circle); the shared pieces live below it."""
    users = {
        str(f.relative_to(PROJECT)): sorted(m for m in _modules_imported(f) if m.split(".")[:2] == ["services", "cli"])
        for pkg in ("bilateral", "protocol", "services", "web_ui", "bench", "examples")
        for f in sorted((PROJECT / pkg).rglob("*.py"))
        if not str(f.relative_to(PROJECT)).startswith("services/cli/")
    }
    assert {f: m for f, m in users.items() if m} == {}


def test_bench_and_the_stations_never_import_the_tests() -> None:
    """What the suite and `teleop bench` share is services/testbed; bench imports no test module."""
    bad = {f: sorted(n & {"tests", "support", "conftest"}) for f, n in project_imports("bench").items()}
    assert {f: n for f, n in bad.items() if n} == {}


def test_the_cli_docstring_lists_every_command() -> None:
    import argparse
    import re

    import services.cli as cli

    sub = next(a for a in cli.build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    listed = set(re.findall(r"^    teleop (\S+)", cli.__doc__ or "", re.M))
    assert listed == set(sub.choices), (sorted(set(sub.choices) - listed), sorted(listed - set(sub.choices)))


def test_the_cli_starts_without_the_heavy_science() -> None:
    """`teleop --version` and every command's start import neither scipy.linalg nor scipy.integrate,
    viser nor matplotlib, nor numpy and the configuration's modules (bilateral.config, the station,
    the rig): each is imported where it is used (a filter's first discretisation, a reference run,
    the dashboard, a figure, a command that builds a configuration). numpy and the configuration were
    0.55 s of `teleop --help`'s 0.8 s on a slow VM; without them it takes 0.28 s there. (zenoh's
    binding itself costs 3 ms and comes with the connection arguments.)"""
    import subprocess
    import sys

    code = (
        "import sys, services.cli as c; c.build_parser(); "
        "print(' '.join(m for m in ('scipy.linalg', 'scipy.integrate', 'viser', 'matplotlib', 'numpy', "
        "'bilateral.config', 'bilateral.station', 'bilateral.plant') "
        "if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=PROJECT)
    assert out.stdout.strip() == "", out.stdout


def test_the_real_process_tests_run_in_one_lane_one_at_a_time(request: pytest.FixtureRequest) -> None:
    """The suite's choice (README, Layout): under pytest-xdist the tests that start real processes
    share one lane, so they run one at a time (two rigs at once broke their timing bands), and the
    in-process tests take the other. A `--dist` other than loadgroup, or a network test outside the
    lane, would put two rigs on the machine at once."""
    import tomllib

    pyproject = tomllib.loads((ROOT.parent / "pyproject.toml").read_text(encoding="utf-8"))
    addopts = pyproject["tool"]["pytest"]["ini_options"]["addopts"].split()
    assert addopts[addopts.index("--dist") + 1] == "loadgroup" and addopts[addopts.index("-n") + 1] == "2"
    for item in request.session.items:
        lanes = [m.args[0] for m in item.iter_markers("xdist_group")]
        assert lanes == ["realtime" if item.get_closest_marker("network") else "inprocess"], item.nodeid
