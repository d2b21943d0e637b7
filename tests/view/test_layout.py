"""The shipped Foxglove layout: valid, every panel placed, on topics the view serves."""

from __future__ import annotations

import json
from pathlib import Path

from diffmas.recorder.foxglove import TOPIC_FIELD, TOPIC_POLLUTION, TOPIC_SCENE, VIEWS

LAYOUT = Path(__file__).resolve().parents[2] / "docs" / "foxglove" / "diffmas-layout.json"


def _placed(node: object) -> list[str]:
    if isinstance(node, str):
        return [node]
    assert isinstance(node, dict)
    return _placed(node["first"]) + _placed(node["second"])


def test_the_layout_shows_the_field_the_scene_p_of_t_and_raw_messages():
    layout = json.loads(LAYOUT.read_text())
    panels = layout["configById"]
    assert sorted(_placed(layout["layout"])) == sorted(panels)
    kinds = {name.split("!")[0]: cfg for name, cfg in panels.items()}
    assert set(kinds) == {"3D", "Plot", "RawMessages"}
    three_d = kinds["3D"]
    assert {TOPIC_FIELD, TOPIC_SCENE} <= set(three_d["topics"])
    assert three_d["cameraState"]["perspective"] is False and three_d["cameraState"]["phi"] == 0  # top-down
    assert three_d["followTf"] == "world"
    assert kinds["Plot"]["paths"][0]["value"] == f'"{TOPIC_POLLUTION}".P'
    raw = kinds["RawMessages"]["topicPath"].strip('"')
    assert raw in VIEWS
