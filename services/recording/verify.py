"""``replay --verify``: every station recorded in a file re-run offline against its record."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from .reader import config_of, load


def verify_file(path: str | Path) -> list[dict[str, Any]]:
    """Replay every station recorded in ``path``; one result per side (see :func:`bilateral.replay.verify`)."""
    from bilateral.replay import verify

    msgs = load(path)
    cfg = config_of(msgs)
    if msgs["/config"][0].get("mode") == "recorder":
        raise ValueError(
            "a network recording (teleop record) holds telemetry, not each station's inputs: "
            "replay --verify needs a station's own recording (teleop master|slave --record)"
        )
    out = []
    for side in ("master", "slave"):
        if not msgs.get(f"/{side}/input"):
            continue
        out.append(
            verify(
                side,
                cfg,
                msgs[f"/{side}/input"],
                msgs.get(f"/{side}/received", []),
                msgs.get(f"/{side}/op", []),
                msgs.get(f"/{side}/state", []),
            )
        )
    return out
