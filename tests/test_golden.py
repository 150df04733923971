"""The seeded two-object scene still comes out as recorded (see tests/golden_scene.py)."""

import json

from golden_scene import GOLDEN, summary


def test_scene_matches_golden_summary():
    new = summary()
    old = json.loads(GOLDEN.read_text())
    assert new == old, (
        "scene generation changed; if on purpose, bump SCENE_FORMAT_VERSION and run `python tests/golden_scene.py`.\n"
        f"new values:\n{json.dumps(new, indent=2, sort_keys=True)}"
    )
