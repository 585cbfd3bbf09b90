"""docs/foxglove-layout.json opens a recording and the live rig alike: every topic it reads is a
recording's (with the field in that topic's schema) or one the live server adds."""

from __future__ import annotations

import json
from typing import Any

from services.recording import SCHEMAS, TOPICS
from services.testbed.rig import ROOT

LIVE_ONLY = {"/scene", "/master/status", "/slave/status"}  # services/foxglove_live.py


def paths(config: dict[str, Any]) -> list[str]:
    out = [p["value"] for p in config.get("paths", [])]
    out += [config["topicPath"]] if "topicPath" in config else []
    out += list(config.get("topics", {}))
    return out


def test_every_topic_and_field_of_the_layout_exists() -> None:
    layout = json.loads((ROOT / "docs" / "foxglove-layout.json").read_text())
    panels = layout["configById"]
    # the layout tree names only configured panels, and every configured panel is placed
    placed: list[str] = []

    def walk(node: Any) -> None:
        if isinstance(node, str):
            placed.append(node)
        else:
            walk(node["first"])
            walk(node["second"])

    walk(layout["layout"])
    assert sorted(placed) == sorted(panels)
    seen = 0
    for config in panels.values():
        for path in paths(config):
            topic, _, field = path.partition(".")
            if topic in LIVE_ONLY:
                continue
            assert topic in TOPICS, path
            if field:
                assert field in SCHEMAS[TOPICS[topic]]["properties"], path
            seen += 1
    assert seen >= 10
