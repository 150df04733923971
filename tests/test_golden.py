"""The seeded two-object scene still comes out as recorded (see tests/golden_scene.py)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from golden_bytes import hashes
from golden_scene import GOLDEN, summary

REPO = Path(__file__).resolve().parents[1]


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


def test_a_scene_has_the_same_bytes_whatever_vector_code_the_cpu_runs(tmp_path):
    """numpy and OpenBLAS pick AVX2 or AVX-512 code at run time, and their results differ in the last bit.
    The same seeded dataset scene built with that code switched off (the baseline SSE code) gives the same
    files: the labels keep fixed decimals (graspkit.formats.grasp), coarser than those bits, and scene.xml leaves
    out the identity body poses MuJoCo prints or not by those bits (the handset scene: quat="1 0 0 0" on obj3)."""
    from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__

    found = [f for f in __cpu_dispatch__ if __cpu_features__.get(f)]
    if not found:
        pytest.skip("this CPU runs numpy's baseline code only: nothing to switch off")
    script = (
        "import sys; from pathlib import Path; from scenegen.config import SceneConfig; "
        "from scenegen.scene import build_scene; "
        "build_scene(SceneConfig(objects=('cola', 'apple'), seed=1490961094, clutter=2, grasp_trials=0, "
        "grasp_turned_trials=0), Path(sys.argv[1]) / 'a'); "
        "build_scene(SceneConfig(objects=('handset', 'pear'), seed=1, clutter=3, grasp_trials=1, "
        "grasp_turned_trials=0), Path(sys.argv[1]) / 'b')"
    )
    runs = {}
    for name, env in (
        ("native", {}),
        ("baseline", {"NPY_DISABLE_CPU_FEATURES": " ".join(found), "OPENBLAS_CORETYPE": "Nehalem"}),
    ):
        out = tmp_path / name
        subprocess.run([sys.executable, "-c", script, str(out)], check=True, env={**os.environ, **env}, cwd=REPO)
        runs[name] = hashes(out)
    differ = sorted(f for f in runs["native"] if runs["native"][f] != runs["baseline"].get(f))
    assert runs["native"].keys() == runs["baseline"].keys()
    assert not differ, f"{differ} differ with numpy's {found} code switched off"
