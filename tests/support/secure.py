"""A ready copy of deploy/secure/ in a folder: certificates, credentials, absolute paths."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def make_certs(dest: Path, *sans: str) -> None:
    """Run deploy/make-certs.sh into ``dest`` (extra subjectAltNames such as ``IP:10.0.0.1``)."""
    subprocess.run(["bash", str(ROOT / "deploy" / "make-certs.sh"), str(dest), *sans], check=True, capture_output=True)


def setup_dir(tmp: Path, *sans: str) -> Path:
    """The deploy/secure files in ``tmp`` with absolute certificate paths, certs and credentials."""
    make_certs(tmp / "certs", *sans)
    for f in (ROOT / "deploy" / "secure").glob("*.json5"):
        text = f.read_text().replace('"certs/', f'"{tmp}/certs/')
        (tmp / f.name).write_text(text.replace('"credentials.txt"', f'"{tmp}/credentials.txt"'))
    shutil.copy(ROOT / "deploy" / "secure" / "credentials.txt.example", tmp / "credentials.txt")
    return tmp
