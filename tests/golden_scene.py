"""Golden summary of a seeded two-object scene: regenerate with ``python tests/golden_scene.py``.

The summary (settled poses, COCO boxes and areas, grasp counts, simulated trial outcomes, the best grasps) changes only when
scene generation changes on purpose; then bump ``SCENE_FORMAT_VERSION`` in scenegen/scene.py and
regenerate.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

GOLDEN = Path(__file__).resolve().parent / "golden" / "scene_cola_cup_seed3.json"


def summary() -> dict:
    from scenegen.config import SceneConfig
    from scenegen.scene import SCENE_FORMAT_VERSION, build_scene

    with tempfile.TemporaryDirectory() as tmp:
        out = build_scene(SceneConfig(objects=("cola", "cup"), seed=3), Path(tmp) / "scene")
        meta = json.loads((out / "meta.json").read_text())
        coco = json.loads((out / "coco.json").read_text())
        grasps = json.loads((out / "grasps.json").read_text())["grasps"]
    return {
        "format_version": SCENE_FORMAT_VERSION,
        "instances": [
            {"name": i["name"], "pos": [round(v, 4) for v in i["pos"]], "grasps": i["grasps"]}
            for i in meta["instances"]
        ],
        "annotations": [
            {"id": a["id"], "category_id": a["category_id"], "bbox": a["bbox"], "area": a["area"]}
            for a in coco["annotations"]
        ],
        "grasp_trials": meta["grasp_trials"],
        "best_grasps": [{k: round(v, 1) for k, v in g["rect"].items()} for g in grasps[:3]],
    }


if __name__ == "__main__":
    GOLDEN.write_text(json.dumps(summary(), indent=2, sort_keys=True) + "\n")
    print(f"wrote {GOLDEN}")
