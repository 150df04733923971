"""reconstruct evaluate: metrics that are exact on known cases."""

import json
import subprocess
import sys

import numpy as np
import pytest
import trimesh

import assets
from reconstruct.evaluate import EvalConfig, compare_meshes

CFG = EvalConfig(samples=20_000)


def test_a_mesh_against_itself_is_perfect():
    mesh = assets.watertight_mesh("cola")
    m = compare_meshes(mesh, mesh, CFG)
    assert m["chamfer_mm"] < 1e-3  # point-to-surface: no sampling floor (float32 distances: ~0.1 um)
    assert m["fscore_2mm"] == 1.0
    assert m["volume_error"] == pytest.approx(0.0)
    assert m["watertight"]


def test_a_shifted_sphere_has_the_expected_errors():
    ref = trimesh.creation.icosphere(subdivisions=5, radius=0.04)
    shifted = ref.copy()
    shifted.apply_translation([0.003, 0, 0])  # 3 mm
    m = compare_meshes(shifted, ref, CFG)
    assert 1.0 < m["chamfer_mm"] < 3.0  # points move 0..3 mm off the surface, mean ~1.5 mm
    assert m["fscore_5mm"] == 1.0
    assert m["fscore_2mm"] < 0.9
    assert m["volume_error"] == pytest.approx(0.0, abs=1e-6)
    scaled = ref.copy()
    scaled.apply_scale(1.01)
    assert compare_meshes(scaled, ref, CFG)["volume_error"] == pytest.approx(1.01**3 - 1, rel=1e-3)
    # The unsigned error cannot tell a can carved 7% too small from a box 7% too large; the signed change can.
    smaller = ref.copy()
    smaller.apply_scale(0.99)
    m = compare_meshes(smaller, ref, CFG)
    assert m["volume_change"] == pytest.approx(0.99**3 - 1, rel=1e-3)
    assert m["volume_error"] == pytest.approx(-m["volume_change"])
    assert compare_meshes(scaled, ref, CFG)["volume_change"] > 0


def test_cli_writes_json(tmp_path):
    out = tmp_path / "m.json"
    ref = assets.ROOT / "pear" / "meshes" / "pear_watertight.obj"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "reconstruct.cli",
            "evaluate",
            str(assets.ROOT / "pear"),
            "--reference",
            str(ref),
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    data = json.loads(out.read_text())
    assert data["fscore_2mm"] == 1.0
    assert np.isfinite(data["chamfer_mm"])
    bad = subprocess.run(
        [sys.executable, "-m", "reconstruct.cli", "evaluate", str(tmp_path), "--reference", str(ref)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert bad.returncode == 2
    assert "is not an asset folder" in bad.stderr


def test_volume_error_against_a_textured_visual_mesh():
    """Issue 19: the shipped cola.obj is closed but split at its UV seams; its volume counts."""
    from graspkit.meshes import load_mesh

    visual = load_mesh(assets.ROOT / "cola" / "meshes" / "cola.obj")
    assert not visual.is_watertight  # as trimesh loads it: open along the texture seams
    m = compare_meshes(assets.watertight_mesh("cola"), visual, CFG)
    assert m["volume_error"] is not None
    assert m["volume_error"] < 0.01


def test_a_box_of_twelve_triangles_is_measured():
    """trimesh's closest-point search ran out of memory on a 12-triangle box (tens of millions of candidates)."""
    import trimesh

    box = trimesh.creation.box((0.06, 0.06, 0.06))
    bigger = box.copy()
    bigger.apply_scale(1.01)
    m = compare_meshes(bigger, box, CFG)
    assert m["chamfer_mm"] == pytest.approx(0.3, abs=0.02)  # faces 0.3 mm out
    assert m["volume_error"] == pytest.approx(1.01**3 - 1, rel=1e-6)


def test_the_surface_check_flags_a_mesh_that_disagrees_with_its_stereo():
    """No reference: the solid against the stereo surface it was carved with (issue 19, point 5)."""
    import trimesh

    from reconstruct.evaluate import stereo_agreement
    from reconstruct.pipeline import ReconstructConfig, surface_warnings

    cfg = ReconstructConfig(name="ball")
    solid = trimesh.creation.icosphere(subdivisions=4, radius=0.04)
    seen, _ = trimesh.sample.sample_surface(solid, 30_000, seed=1)
    good = stereo_agreement(seen, solid)
    assert good["stereo_off_surface"] < 0.01
    assert good["surface_unsupported"] < 0.05
    assert surface_warnings(good, cfg) == []
    # Carved 6 mm too deep all round: stereo saw the surface where the mesh has none.
    deep = stereo_agreement(seen, trimesh.creation.icosphere(subdivisions=4, radius=0.034))
    assert deep["stereo_off_surface"] > 0.95
    assert "missing or carved too deep" in surface_warnings(deep, cfg)[0]
    assert deep["median_stereo_depth_inside_mm"] == pytest.approx(-6.0, abs=0.1)  # outside the solid
    # 2.5 mm too large all round: every stereo point lies near enough for the unsigned figures, but inside.
    large = stereo_agreement(seen, trimesh.creation.icosphere(subdivisions=4, radius=0.0425))
    assert large["stereo_off_surface"] == 0.0
    assert large["surface_unsupported"] < 0.05
    assert large["median_stereo_depth_inside_mm"] == pytest.approx(2.5, abs=0.1)
    assert large["stereo_inside_1mm"] == 1.0
    assert abs(good["median_stereo_depth_inside_mm"]) < 0.01
    assert good["stereo_inside_1mm"] == 0.0
    (warning,) = surface_warnings(large, cfg)
    assert "2.50 mm inside the mesh" in warning
    assert "too large all round" in warning
    # 0.3 mm too large is within the bound (a carved hull keeps a little of its excess); carved too deep says
    # only that, not also "too large".
    slightly = stereo_agreement(seen, trimesh.creation.icosphere(subdivisions=4, radius=0.0403))
    assert surface_warnings(slightly, cfg) == []
    assert not any("too large" in w for w in surface_warnings(deep, cfg))
    # Stereo on the upper fifth only (a plain object): the rest comes from the silhouettes.
    cap = stereo_agreement(seen[seen[:, 2] > 0.024], solid)
    assert cap["stereo_off_surface"] < 0.01
    assert cap["surface_unsupported"] > 0.7
    assert any("silhouettes alone" in w for w in surface_warnings(cap, cfg))
    # The board's print held the shape: said once, and only where the final surface lacks stereo (the two-set
    # cola's sets had little stereo each, its mesh has it all round: no warning).
    (warning,) = [w for w in surface_warnings(cap, cfg, board_core=True) if "no stereo point" in w]
    assert "board's print and the silhouettes alone" in warning
    assert surface_warnings(good, cfg, board_core=True) == []
    # The run checks against its confirmed depths (here the cap) and counts every depth as support: the cap's
    # points then say nothing is off, and the whole surface is held.
    both = stereo_agreement(seen[seen[:, 2] > 0.024], solid, support=seen)
    assert both["stereo_off_surface"] < 0.01
    assert both["surface_unsupported"] < 0.05
    assert surface_warnings(both, cfg) == []


def test_a_plain_top_without_stereo_is_warned_about_though_the_walls_have_it():
    """A box printed on its walls only (held out: horizontal stripes, a plain top) had stereo on 46% of its mesh,
    within the 60% bound, and its plain top rose to an 8 mm roof without a word. The upward-facing surface is
    now checked on its own."""
    import trimesh

    from reconstruct.evaluate import stereo_agreement
    from reconstruct.pipeline import ReconstructConfig, surface_warnings

    cfg = ReconstructConfig(name="box")
    box = trimesh.creation.box((0.07, 0.055, 0.09))
    box.apply_translation([0, 0, 0.045])
    seen, faces = trimesh.sample.sample_surface(box, 30_000, seed=1)
    walls = seen[np.abs(box.face_normals[faces][:, 2]) < 0.5]
    plain_top = stereo_agreement(walls, box)
    assert plain_top["surface_unsupported"] < cfg.max_surface_unsupported
    assert plain_top["top_unsupported"] > 0.75  # the top within 3 mm of a wall counts as held
    (warning,) = surface_warnings(plain_top, cfg)
    assert "upward-facing surface has no stereo point" in warning
    assert "rise to a roof" in warning
    # A top lowered to what the silhouettes allow (HullConfig.lower_tops) says by how much, and how to keep the roof.
    (warning,) = surface_warnings(plain_top, cfg, lowered={"max_mm": 9.6, "share_over_2mm": 0.6, "voxels": 9000})
    assert "lowered by up to 10 mm" in warning
    assert "--plain-tops roof" in warning
    assert "rise to a roof" not in warning
    # A top the lowering hardly moved (within the check's own tolerance) keeps the roof's wording.
    (warning,) = surface_warnings(plain_top, cfg, lowered={"max_mm": 1.0, "share_over_2mm": 0.0, "voxels": 20})
    assert "rise to a roof" in warning
    printed = stereo_agreement(seen[box.face_normals[faces][:, 2] > -0.5], box)  # walls and top: no warning
    assert printed["top_unsupported"] < 0.05
    assert surface_warnings(printed, cfg) == []


def test_a_reference_anywhere_is_measured_in_the_assets_frame_and_a_turned_one_is_warned_about(tmp_path, capsys):
    """A reference file centred at the origin (as a mesh file often is, and an asset is not) measured the offset:
    a perfect capsule reconstruction gave 12 mm Chamfer and F@2mm 0.07 against its own file, and no warning. Now
    both are compared with their footprint centres at the origin; a reference lying on another side (y up) gets
    a WARNING, since no shift can fix that."""
    from reconstruct.cli import main

    ref = trimesh.load(assets.ROOT / "handset" / "meshes" / "handset_watertight.obj", force="mesh")
    centred = ref.copy()
    centred.apply_translation(-centred.bounds.mean(axis=0) + [0.03, -0.02, 0.0])
    centred.export(tmp_path / "centred.stl")
    ref.export(tmp_path / "same.stl")
    turned = ref.copy()
    turned.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))  # y up
    turned.export(tmp_path / "turned.stl")
    figures = []
    for name in ("same.stl", "centred.stl"):
        out = tmp_path / f"{name}.json"
        assert (
            main(["evaluate", str(assets.ROOT / "handset"), "--reference", str(tmp_path / name), "--out", str(out)])
            == 0
        )
        assert "WARNING" not in capsys.readouterr().err
        figures.append(json.loads(out.read_text()))
    assert figures[0]["chamfer_mm"] < 0.01
    assert figures[0]["fscore_2mm"] == 1.0
    assert figures[1]["frame"] == "footprint centres at the origin"  # no capture knows where it stood
    assert figures[1]["chamfer_mm"] == pytest.approx(figures[0]["chamfer_mm"], abs=1e-6)
    assert figures[1]["reference_shift_mm"][:2] != pytest.approx(figures[0]["reference_shift_mm"][:2], abs=1.0)
    assert main(["evaluate", str(assets.ROOT / "handset"), "--reference", str(tmp_path / "turned.stl")]) == 0
    err = capsys.readouterr().err
    assert (
        "reconstruct evaluate: WARNING: the asset is 203 x 56 x 42 mm (x, y, z) and turned.stl 203 x 42 x 56 mm" in err
    )
    assert "probably turned" in err
