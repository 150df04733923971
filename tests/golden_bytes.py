"""Golden bytes: sha256 of every file of seeded scenes and a small dataset of the shipped five objects.

Catalogue changes (new objects, distractor choices) must leave these bytes alone, so the shipped datasets and
weights stay valid. Regenerate with ``python tests/golden_bytes.py`` only when scene generation changes on
purpose (and bump ``SCENE_FORMAT_VERSION``).
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import tempfile
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

GOLDEN = Path(__file__).resolve().parent / "golden" / "bytes_sha256.json"
SKIP = {".graspkit-output", "provenance.json"}  # the output marker and the commit that wrote it


def hashes(folder: Path) -> dict[str, str]:
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file() and p.name not in SKIP and "logs" not in p.relative_to(folder).parts
    }


def scenes() -> dict[str, dict[str, str]]:
    from scenegen.config import SceneConfig
    from scenegen.dataset import DatasetConfig, build_dataset
    from scenegen.scene import build_scene

    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for objects, seed, clutter in ((("cola", "cup"), 3, 0), (("handset", "pear"), 1, 3)):
            cfg = SceneConfig(objects=objects, seed=seed, clutter=clutter, grasp_trials=1, grasp_turned_trials=0)
            key = f"scene-{'-'.join(objects)}-seed{seed}-clutter{clutter}"
            out[key] = hashes(build_scene(cfg, Path(tmp) / key))
        cfg = DatasetConfig(
            objects=("cola", "apple"),
            scenes=3,
            seed=4,
            split=(0.34, 0.33, 0.33),
            shard_size=2,
            grasp_trials=0,
            grasp_turned_trials=0,
        )
        build_dataset(cfg, Path(tmp) / "ds")
        out["dataset-cola-apple-seed4"] = hashes(Path(tmp) / "ds")
    return out


if __name__ == "__main__":
    GOLDEN.write_text(json.dumps(scenes(), indent=1, sort_keys=True) + "\n")
    print(f"wrote {GOLDEN}")
