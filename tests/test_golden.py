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


def test_five_objects_give_the_same_bytes():
    """Every file of two seeded scenes and a small dataset, byte for byte (tests/golden_bytes.py)."""
    from golden_bytes import GOLDEN as BYTES
    from golden_bytes import scenes

    new, old = scenes(), json.loads(BYTES.read_text())
    assert new.keys() == old.keys()
    for key in old:
        changed = sorted(f for f in old[key].keys() | new[key].keys() if old[key].get(f) != new[key].get(f))
        assert not changed, f"{key}: {len(changed)} files differ, e.g. {changed[:5]}"
