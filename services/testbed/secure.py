"""The secure setup as deploy/make-secure.sh makes it: certificates, generated credentials, a
configuration per identity with absolute paths."""

from __future__ import annotations

import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def make_certs(dest: Path, *sans: str) -> None:
    """Run deploy/make-certs.sh into ``dest`` (extra subjectAltNames such as ``IP:10.0.0.1``)."""
    subprocess.run(["bash", str(ROOT / "deploy" / "make-certs.sh"), str(dest), *sans], check=True, capture_output=True)


def setup_dir(tmp: Path, *sans: str) -> Path:
    """``tmp`` as deploy/make-secure.sh leaves it (certs/, credentials.txt, <who>.json5)."""
    subprocess.run(["bash", str(ROOT / "deploy" / "make-secure.sh"), str(tmp), *sans], check=True, capture_output=True)
    return tmp


def password(tmp: Path, who: str) -> str:
    """The generated password of ``who``."""
    for line in (tmp / "credentials.txt").read_text().splitlines():
        name, _, pw = line.partition(":")
        if name == who:
            return pw
    raise KeyError(who)
