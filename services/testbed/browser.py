"""The headless Chromium the browser tests and ``teleop bench dashboard`` drive (Debian's, through
the PyPI playwright package; its own browser download is not used)."""

from __future__ import annotations

import os
import shutil

#: Debian's chromium, or $CHROMIUM.
CHROMIUM = os.environ.get("CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
#: Flags for a quiet headless page on a machine with no GPU and no outside network.
FLAGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
