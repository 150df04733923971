"""The open catalogue: import meshes in the formats users bring, find them by name across roots, put them
in scenes, draw distractors from them, and keep the five objects' bytes (tests/test_golden.py)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import meshes_for_import as makers
import numpy as np
import pytest
import test_assets

import assets
from assets.cli import main as assets_main
from graspkit.provenance import source
from scenegen.cli import main as scenegen_main

IMPORTS = {
    "soap": (makers.textured_box_obj, []),
    "bottle": (makers.bottle_stl, []),
    "toy": (makers.toy_glb, ["--up", "y"]),
    "mallet": (makers.mjcf_object, []),
}


@pytest.fixture(autouse=True)
def _own_catalogue_roots(monkeypatch):
    """--assets adds roots to GRASPKIT_ASSETS for the process (and its workers): undo it after each test."""
    monkeypatch.delenv(assets.ENV, raising=False)


@pytest.fixture(scope="module")
def library(tmp_path_factory) -> Path:
    """A user's catalogue root holding the four imported objects."""
    src, lib = tmp_path_factory.mktemp("src"), tmp_path_factory.mktemp("lib")
    for name, (make, extra) in IMPORTS.items():
        mesh = make(src / name)
        rc = assets_main(
            ["import", str(mesh), "--name", name, "--out", str(lib / name), "--license", "CC0-1.0", *extra]
        )
        assert rc == 0, name
    return lib


@pytest.mark.parametrize("name", list(IMPORTS))
def test_imported_asset_passes_the_asset_tests(library, name):
    folder = library / name
    test_assets.test_layout(folder)
    test_assets.test_default_classes(folder)
    test_assets.test_rests_upright_without_warnings(folder)
    test_assets.test_hulls_and_mesh(folder)
    facts = json.loads((folder / "asset.json").read_text())
    assert facts["license"] == "CC0-1.0"
    assert facts["source"].startswith("imported from ")
    assert facts["provenance"]["commit"] == source()["commit"]  # which graspkit made it
    assert (folder / "LICENSE").read_text().strip() == "CC0-1.0"


def test_auto_scale_takes_the_unit_that_gives_a_size_a_hand_grasps():
    from assets.importer import choose_scale

    assert choose_scale(0.08, "auto") == (1.0, "metres")
    assert choose_scale(80, "auto") == (0.001, "millimetres")  # not 800 mm
    assert choose_scale(10, "auto") == (0.01, "centimetres")  # a 10 cm box, not a 10 mm one (was millimetres)
    assert choose_scale(3, "auto") == (0.01, "centimetres")  # 3 mm is too small to be an object at all
    assert choose_scale(1000, "auto") == (0.001, "millimetres")  # 1 m; 10 m in centimetres is out of range


def test_units_up_axis_texture_and_footprint(library):
    soap = assets.read_info(library / "soap")  # made in millimetres: scaled, with a notice in its README
    assert sorted(round(1000 * e) for e in soap.extents) == [30, 50, 80]
    assert "read best as millimetres" in (library / "soap" / "README.md").read_text()  # 800 mm in centimetres
    assert (library / "soap" / "meshes" / "soap.png").is_file()  # the texture the MTL points at, elsewhere
    toy = assets.read_info(library / "toy")  # y up in the file: long axis vertical before the rest pose
    assert max(toy.extents) == pytest.approx(0.11, abs=2e-3)
    bottle = assets.read_info(library / "bottle")  # offset in the file: origin at the footprint's centre
    import trimesh

    mesh = trimesh.load_mesh(library / "bottle" / "meshes" / "bottle_watertight.obj", process=False)
    assert mesh.bounds[0, 2] == pytest.approx(0.0, abs=1e-9)
    assert abs(mesh.bounds.mean(0)[0]) < 1e-6
    assert abs(mesh.bounds.mean(0)[1]) < 1e-6
    assert bottle.extents[2] == pytest.approx(0.15, abs=1e-3)  # stands on its base


def test_a_texture_whose_name_has_spaces_is_found(tmp_path):
    """Blender writes ``map_Kd`` names with spaces as they are (after any options): the importer took the last word."""
    import cv2
    import numpy as np
    import trimesh

    box = trimesh.creation.box((0.06, 0.04, 0.03))
    img = np.zeros((64, 64, 3), np.uint8)
    img[:, :32] = (40, 200, 30)
    folder = tmp_path / "my exports"
    folder.mkdir()
    cv2.imwrite(str(folder / "Material Base Color.png"), img)
    uv = (box.vertices[:, :2] - box.vertices[:, :2].min(0)) / np.ptp(box.vertices[:, :2], axis=0)
    obj = makers.write_obj_mtl(
        folder / "soap box.obj", "mat", box.vertices, uv, box.faces, "-s 1 1 1 Material Base Color.png"
    )
    assert assets_main(["import", str(obj), "--name", "soapbox", "--out", str(tmp_path / "lib" / "soapbox")]) == 0
    written = cv2.imread(str(tmp_path / "lib" / "soapbox" / "meshes" / "soapbox.png"))
    assert written is not None
    assert np.array_equal(written, img)


def test_import_into_the_shipped_catalogue_is_refused(tmp_path, capsys):
    """`--overwrite` replaced the shipped cola (what the golden scenes and the shipped weights were made from)."""
    import hashlib

    import assets

    box = makers.bad_meshes(tmp_path / "src")["50m"]  # any mesh: refused before it is read
    before = {p: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted((assets.ROOT / "cola").rglob("*.*"))}
    for out in (assets.ROOT / "cola", assets.ROOT):
        rc = assets_main(["import", str(box), "--name", "cola", "--out", str(out), "--overwrite"])
        assert rc == 2
        assert "lies in graspkit's own catalogue" in capsys.readouterr().err
    assert before == {
        p: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted((assets.ROOT / "cola").rglob("*.*"))
    }


@pytest.mark.parametrize(
    ("case", "extra", "message"),
    [
        ("empty", [], "holds no triangles"),
        ("not-a-mesh", [], "holds no triangles"),
        ("open", [], "the surface is open"),
        ("zero-volume", [], "encloses no volume"),
        ("flat-box", [], "it is flat"),
        ("inverted", [], "inverted"),
        ("50m", ["--scale", "1"], "50 m across"),
        ("mtl-missing", [], "(mtllib), which is not in"),
        ("texture-missing", [], "(map_Kd) is missing"),
    ],
)
@pytest.mark.filterwarnings("error::RuntimeWarning")  # a numpy warning would be a second line on the terminal
def test_bad_meshes_are_refused_and_leave_nothing(tmp_path, capsys, case, extra, message):
    bad = makers.bad_meshes(tmp_path / "src")[case]
    out = tmp_path / "lib" / "bad"
    rc = assets_main(["import", str(bad), "--name", "bad", "--out", str(out), *extra])
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert rc == 2
    assert len(err) == 1
    assert err[0].startswith("assets: error: ")
    assert message in err[0]
    assert not (tmp_path / "lib").exists()


def test_an_open_sheet_given_a_wall_becomes_a_bowl_of_that_wall(tmp_path, capsys):
    """A bowl as one sheet is refused, saying --thickness; with it, the solid is the sheet and a 3 mm wall inside
    it: its mass is the hemispherical shell's, and the bowl stays open (a ray down its middle meets its floor)."""
    import trimesh

    sheet = makers.bowl_sheet_stl(tmp_path / "src", radius=0.05)
    lib = tmp_path / "lib"
    assert assets_main(["import", str(sheet), "--name", "bowl", "--out", str(lib)]) == 2
    assert "--thickness MM" in capsys.readouterr().err
    args = ["import", str(sheet), "--name", "bowl", "--out", str(lib), "--thickness", "3", "--density", "1000"]
    assert assets_main([*args, "--max-hulls", "64", "--hull-volume-ratio-max", "1.6"]) == 0
    assert "given a 3 mm wall" in capsys.readouterr().err
    meta = json.loads((lib / "bowl" / "asset.json").read_text())
    r, t = 0.05, 0.003
    shell = 2 / 3 * np.pi * (r**3 - (r - t) ** 3)
    assert abs(meta["mass_kg"] - 1000 * shell) / (1000 * shell) < 0.03
    solid = trimesh.load(lib / "bowl" / "meshes" / "bowl_watertight.obj", force="mesh")
    assert solid.is_watertight
    assert solid.is_winding_consistent
    assert solid.volume > 0
    visual = trimesh.load(lib / "bowl" / "meshes" / "bowl.obj", force="mesh")
    centre = visual.bounds.mean(axis=0)
    hits, _, _ = visual.ray.intersects_location([[centre[0], centre[1], 1.0]], [[0, 0, -1.0]])
    depths = sorted(1.0 - hits[:, 2])
    assert len(depths) == 2  # the inner floor, then the outer bottom: nothing over the opening
    assert abs(depths[1] - depths[0] - t) < 0.0005
    assert visual.bounds[1, 2] - max(hits[:, 2]) > 0.04  # the floor lies deep inside


def test_a_textured_sheet_with_a_uv_seam_keeps_its_texture_and_closes(tmp_path, capsys):
    """An open tube whose seam vertices are stored twice (UVs wrap round): the wall must close along the seam,
    not open a slit there, and the texture stays on both faces of the wall."""
    import trimesh

    obj = makers.sleeve_obj(tmp_path / "src")
    out = tmp_path / "lib" / "sleeve"
    assert assets_main(["import", str(obj), "--name", "sleeve", "--out", str(out), "--thickness", "2"]) == 0
    assert "given a 2 mm wall" in capsys.readouterr().err
    solid = trimesh.load(out / "meshes" / "sleeve_watertight.obj", force="mesh")
    assert solid.is_watertight
    r_o, r_i, h = 0.030, 0.028, 0.090
    polygon = 32 / 2 * np.sin(2 * np.pi / 32)  # a 32-gon's area over r^2
    assert abs(solid.volume - polygon * (r_o**2 - r_i**2) * h) / solid.volume < 0.05
    assert (out / "meshes" / "sleeve.png").is_file()
    visual = trimesh.load(out / "meshes" / "sleeve.obj", force="mesh", process=False)
    assert visual.visual.uv is not None
    assert len(visual.faces) == 2 * 64 + 2 * 64  # outer, inner, a strip of two on each of the 64 border edges


def test_a_wall_thicker_than_the_sheet_bends_is_refused(tmp_path, capsys):
    """A 5 mm tube given an 8 mm wall would fold the wall through the axis: refused, not a self-crossing solid."""
    obj = makers.sleeve_obj(tmp_path / "src", radius_mm=5.0, height_mm=40.0)
    out = tmp_path / "lib" / "straw"
    assert assets_main(["import", str(obj), "--name", "straw", "--out", str(out), "--thickness", "8"]) == 2
    assert "folds the wall into itself" in capsys.readouterr().err
    assert not out.exists()


def test_thickness_leaves_a_closed_mesh_as_it_is(tmp_path, capsys):
    box = makers.textured_box_obj(tmp_path / "src")
    out = tmp_path / "lib" / "soap"
    assert assets_main(["import", str(box), "--name", "soap", "--out", str(out), "--thickness", "2"]) == 0
    assert "--thickness 2 left unused: the surface is closed" in capsys.readouterr().err
    meta = json.loads((out / "asset.json").read_text())
    assert abs(meta["volume_m3"] - 0.08 * 0.05 * 0.03) < 1e-7


def test_a_50m_gltf_is_refused_glTF_is_in_metres(tmp_path, capsys):
    import trimesh

    trimesh.creation.box(extents=(50.0, 40.0, 12.0)).export(tmp_path / "hangar.glb")
    assert (
        assets_main(["import", str(tmp_path / "hangar.glb"), "--name", "hangar", "--out", str(tmp_path / "lib")]) == 2
    )
    assert "50 m across" in capsys.readouterr().err
    assert not (tmp_path / "lib").exists()


def test_new_objects_in_a_scene_as_objects_and_distractors(library, tmp_path, capsys):
    """All four imports (OBJ, STL, GLB, MJCF) in one scene by name, two of them also the distractors."""
    out = tmp_path / "scene"
    args = ["build", "--assets", str(library), "--objects", "soap,bottle,toy,mallet,cola", "--clutter", "2"]
    rc = scenegen_main([*args, "--distractors", "bottle,toy", "--grasp-trials", "1", "--out", str(out)])
    assert rc == 0, capsys.readouterr().err
    coco = json.loads((out / "coco.json").read_text())
    ids = {c["name"]: c["id"] for c in coco["categories"]}
    assert ids["cola"] == 1  # the five keep their ids; new classes follow, by name
    assert [ids[n] for n in ("bottle", "mallet", "soap", "toy")] == [6, 7, 8, 9]
    meta = json.loads((out / "meta.json").read_text())
    names = [i["name"] for i in meta["instances"]]
    assert names[:5] == ["soap", "bottle", "toy", "mallet", "cola"]
    assert set(names[5:]) <= {"bottle", "toy"}
    assert len(names) == 7
    assert meta["config"]["distractors"] == ["bottle", "toy"]
    assert set(meta["assets"]) == {"soap", "bottle", "toy", "mallet"}  # where each came from
    by_id = {a["instance_id"]: a["category_id"] for a in coco["annotations"]}
    assert len(by_id) >= 5  # the objects are seen
    for inst in meta["instances"]:
        if inst["instance_id"] in by_id:
            assert by_id[inst["instance_id"]] == ids[inst["name"]]


def test_reconstructed_assets_enter_scenes_as_their_class(tmp_path):
    out = tmp_path / "scene"
    rc = scenegen_main(["build", "--objects", "reconstructed/cola,cup", "--grasp-trials", "0", "--out", str(out)])
    assert rc == 0
    coco = json.loads((out / "coco.json").read_text())
    meta = json.loads((out / "meta.json").read_text())
    assert meta["instances"][0]["name"] == "reconstructed/cola"
    first = next(a for a in coco["annotations"] if a["instance_id"] == 1)
    assert first["category_id"] == 1  # a cola


def test_name_clash_across_roots_needs_a_qualified_name(library, tmp_path, monkeypatch, capsys):
    other = tmp_path / "mine"
    shutil.copytree(library / "soap", other / "soap")
    monkeypatch.setenv(assets.ENV, f"{library}:{other}")
    with pytest.raises(assets.UserError, match=r"object 'soap' is in two catalogue roots .*qualify it"):
        assets.path("soap")
    assert assets.path("mine/soap") == other / "soap" / "soap.xml"
    assert assets.path(f"{library.name}/soap") == library / "soap" / "soap.xml"
    rc = scenegen_main(["build", "--objects", "soap", "--out", str(tmp_path / "s")])
    assert rc == 2
    assert "two catalogue roots" in capsys.readouterr().err


def test_an_object_named_like_a_shipped_one_leaves_the_default_distractors_working(tmp_path, monkeypatch, capsys):
    """A user's `pear` made every scene with the default distractors fail ("'pear' is in two catalogue roots"),
    even one that did not name it; `assets import` then suggested the plain name, which fails too."""
    import trimesh

    monkeypatch.setenv(assets.ENV, "")
    trimesh.creation.box((0.04, 0.05, 0.06)).export(tmp_path / "box.obj")
    mine = tmp_path / "mine"
    assert assets_main(["import", str(tmp_path / "box.obj"), "--name", "pear", "--out", str(mine)]) == 0
    io = capsys.readouterr()
    assert "already has an object 'pear'" in io.err
    assert "--objects mine/pear" in io.out
    monkeypatch.setenv(assets.ENV, str(mine))
    assert assets.names() == ("cola", "cup", "handset", "apple", "assets/pear")
    rc = scenegen_main(
        ["build", "--objects", "cup,mine/pear", "--clutter", "4", "--grasp-trials", "0", "--out", str(tmp_path / "s")]
    )
    assert rc == 0, capsys.readouterr().err
    meta = json.loads((tmp_path / "s" / "meta.json").read_text())
    assert {i["name"] for i in meta["instances"]} <= {"cup", "mine/pear", *assets.names()}
    with pytest.raises(assets.UserError, match="qualify it: assets/pear or mine/pear"):
        assets.path("pear")


def test_an_asset_folder_named_otherwise_than_its_model_is_found(tmp_path, monkeypatch):
    """`reconstruct run --name bottle --out x/asset` writes asset/bottle.xml: the catalogue looked for asset.xml
    and knew no such object ("unknown object asset")."""
    lib = tmp_path / "lib"
    shutil.copytree(assets.ROOT / "pear", lib / "thing")
    monkeypatch.setenv(assets.ENV, str(lib))
    assert "thing" in assets.all_names()
    assert assets.path("thing") == lib / "thing" / "pear.xml"
    assert assets.class_of("thing") == "pear"
    rc = scenegen_main(["build", "--objects", "thing", "--grasp-trials", "0", "--out", str(tmp_path / "s")])
    assert rc == 0
    meta = json.loads((tmp_path / "s" / "meta.json").read_text())
    assert meta["instances"][0]["name"] == "thing"


def test_an_unknown_object_names_the_missing_graspkit_assets_entry(library, tmp_path, monkeypatch, capsys):
    """A typo in GRASPKIT_ASSETS is skipped (as PATH skips one), so its objects were just "unknown"."""
    monkeypatch.setenv(assets.ENV, f"{tmp_path / 'libary'}:{library}")
    assert scenegen_main(["build", "--objects", "spoon", "--out", str(tmp_path / "s")]) == 2
    err = capsys.readouterr().err
    assert "unknown object spoon" in err
    assert f"GRASPKIT_ASSETS names {tmp_path / 'libary'}, which is not a folder" in err
    with pytest.raises(assets.UserError, match="which is not a folder"):
        assets.entry("spoon")
    monkeypatch.setenv(assets.ENV, str(library))  # every entry a folder: no such clause
    assert scenegen_main(["build", "--objects", "spoon", "--out", str(tmp_path / "s")]) == 2
    assert "not a folder" not in capsys.readouterr().err


def test_assets_list_shows_every_root(library, capsys):
    assert assets_main(["list", "--assets", str(library), "--json"]) == 0
    rows = {r["name"]: r for r in json.loads(capsys.readouterr().out)}
    assert {"cola", "reconstructed/cola", "soap", "bottle", "toy", "mallet"} <= set(rows)
    assert rows["soap"]["root"] == str(library.resolve())
    assert rows["soap"]["hulls"] >= 1
    assert rows["cola"]["license"] == "CC0-1.0"
    assert rows["cola"]["source"].startswith("procedural")
    assert rows["reconstructed/cola"]["class"] == "cola"


def test_unknown_objects_and_roots_are_one_line_errors(tmp_path, capsys):
    assert scenegen_main(["build", "--objects", "spoon", "--out", str(tmp_path / "s")]) == 2
    assert "unknown object spoon in --objects" in capsys.readouterr().err
    assert scenegen_main(["build", "--objects", "cola", "--distractors", "fork", "--out", str(tmp_path / "s")]) == 2
    assert "unknown object fork in --distractors" in capsys.readouterr().err
    assert (
        scenegen_main(["build", "--objects", "cola", "--assets", str(tmp_path / "none"), "--out", str(tmp_path / "s")])
        == 2
    )
    assert "--assets" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    ("damage", "message"),
    [
        ("meshes/soap_collision_0.obj", "Error opening file 'meshes/soap_collision_0.obj'"),
        ("meshes/soap_watertight.obj", "meshes/soap_watertight.obj is missing"),
        ("soap.xml", "XML parse error"),
    ],
)
def test_a_damaged_asset_folder_is_a_one_line_error(library, tmp_path, capsys, damage, message):
    """A file of an asset deleted or cut short was an internal error (MuJoCo's or trimesh's ValueError)."""
    root = tmp_path / "lib"
    shutil.copytree(library / "soap", root / "soap")
    f = root / "soap" / damage
    if f.suffix == ".xml":
        f.write_text(f.read_text()[:200])
    else:
        f.unlink()
    for cli, args in (
        (scenegen_main, ["build", "--out", str(tmp_path / "s")]),
        (scenegen_main, ["dataset", "--scenes", "1", "--out", str(tmp_path / "d")]),
    ):
        assert cli([*args[:1], "--assets", str(root), "--objects", "soap", *args[1:]]) == 2
        err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
        assert len(err) == 1
        assert f"the asset folder {root / 'soap'} is damaged" in err[0]
        assert message in err[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["lib"]


def test_pieces_apart_are_said_and_touching_geoms_are_not(library, tmp_path, capsys):
    import trimesh

    box = trimesh.creation.box(extents=(0.04, 0.03, 0.05))
    trimesh.util.concatenate([box, box.copy().apply_translation([0.1, 0, 0])]).export(tmp_path / "pair.obj")
    assert assets_main(["import", str(tmp_path / "pair.obj"), "--name", "pair", "--out", str(tmp_path / "lib")]) == 0
    said = "the solid falls into 2 groups of pieces at least 1 mm apart"
    assert said in capsys.readouterr().err
    assert said in (tmp_path / "lib" / "pair" / "README.md").read_text().lower()
    assert "groups of pieces" not in (library / "mallet" / "README.md").read_text()  # a handle and a head that touch


def test_an_import_into_another_assets_folder_is_refused(library, tmp_path, capsys):
    """``--out LIB/soap --name tall`` wrote LIB/soap/tall/ inside the soap asset."""
    shutil.copytree(library / "soap", tmp_path / "soap")
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    mesh = makers.bottle_stl(tmp_path / "src")
    assert assets_main(["import", str(mesh), "--name", "tall", "--out", str(tmp_path / "soap")]) == 2
    assert f"--out {tmp_path / 'soap'} is the asset folder of 'soap'" in capsys.readouterr().err
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*") if "src" not in p.parts) == before


def test_an_object_longer_than_the_table_is_refused_before_the_scene(tmp_path, capsys):
    """A 1.4 m crate fell off the table and the scene of the bare table was written, exit 0."""
    import trimesh

    trimesh.creation.box(extents=(0.8, 0.4, 0.3)).export(tmp_path / "crate.obj")
    assert assets_main(["import", str(tmp_path / "crate.obj"), "--name", "crate", "--out", str(tmp_path / "lib")]) == 0
    for extra in (["--objects", "crate"], ["--objects", "cola", "--distractors", "crate", "--clutter", "1"]):
        capsys.readouterr()
        assert scenegen_main(["build", "--assets", str(tmp_path / "lib"), *extra, "--out", str(tmp_path / "s")]) == 2
        assert "crate is 800 mm long, more than the 700 x 550 mm table" in capsys.readouterr().err
    assert not (tmp_path / "s").exists()


def test_a_dataset_resumed_after_its_object_was_reimported_is_refused(library, tmp_path, capsys):
    """The resumed shards would hold the new object and the finished ones the old, under one name."""
    root = tmp_path / "lib"
    shutil.copytree(library / "soap", root / "soap")
    args = ["dataset", "--assets", str(root), "--objects", "soap", "--scenes", "2", "--shard-size", "1"]
    args += ["--grasp-trials", "0", "--turned-trials", "0", "--out", str(tmp_path / "d")]
    assert scenegen_main(args) == 0
    shutil.rmtree(tmp_path / "d" / "shards" / "shard-00001")  # as if interrupted
    record = root / "soap" / "asset.json"  # re-imported meanwhile: another record
    record.write_text(record.read_text().replace('"density_kg_m3": 1000.0', '"density_kg_m3": 900.0'))
    capsys.readouterr()
    assert scenegen_main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert "was begun with another 'soap'" in err[0]
    assert not (tmp_path / "d" / "shards" / "shard-00001").exists()


@pytest.mark.parametrize("hulls", ["0", "-1", "1000"])
def test_a_max_hulls_coacd_cannot_take_is_refused_before_the_work(tmp_path, capsys, hulls):
    import trimesh

    trimesh.creation.box(extents=(0.05, 0.05, 0.1)).export(tmp_path / "box.obj")
    rc = assets_main(
        ["import", str(tmp_path / "box.obj"), "--name", "box", "--out", str(tmp_path / "lib"), "--max-hulls", hulls]
    )
    assert rc == 2
    assert f"--max-hulls must be 1 to 256 convex parts, got {hulls}" in capsys.readouterr().err
    assert not (tmp_path / "lib").exists()


def test_dgbcm_on_an_object_the_detector_was_not_trained_on_is_refused_before_any_trial(library, tmp_path, capsys):
    """Every trial would end in 'no detection': a figure about the weights, not about grasping."""
    import time

    from grasp_eval.cli import main as eval_main
    from grasp_eval.planners import make_planner

    t0 = time.perf_counter()
    out = tmp_path / "r"
    args = ["run", "--objects", "cola,soap", "--trials", "1", "--clutter", "0", "--assets", str(library)]
    assert eval_main([*args, "--planner", "oracle,dgbcm-box", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert "trained on cola, cup, handset, apple, pear, not on soap" in err[0]
    assert "--planner oracle or dgbcm-box-gt" in err[0]
    assert not out.exists()  # not even the oracle's half of the report
    assert time.perf_counter() - t0 < 30
    make_planner("dgbcm-mask-gt").check_targets(["soap", "cola"])  # the true detections name any class
    make_planner("oracle").check_targets(["soap"])


def test_the_hulls_written_are_the_hulls_checked(tmp_path):
    """The importer checked CoACD's hulls at 1024 vertices and wrote them again at 256: a scan-like ball then held
    96.1% of its solid, under the 98% the asset tests ask for, and was imported without a word."""
    import trimesh

    ball = trimesh.creation.icosphere(4, radius=0.035)  # 5k triangles, 2.6k vertices: far more than a hull keeps
    ball.export(tmp_path / "ball.stl")
    assert assets_main(["import", str(tmp_path / "ball.stl"), "--name", "ball", "--out", str(tmp_path / "ball")]) == 0
    test_assets.test_hulls_and_mesh(tmp_path / "ball")


def test_an_object_no_grasp_fits_is_said_by_the_scene_and_the_benchmark(library, tmp_path, capsys):
    """A 100 mm cube: no 2F-85 grasp from above on any side. Its scene had no grasp label and the oracle's
    benchmark 0% ('no grasp in box', as if a planner had failed), without a word."""
    import trimesh

    from grasp_eval.cli import main as eval_main

    trimesh.creation.box(extents=(0.1, 0.1, 0.1)).export(tmp_path / "crate.stl")
    lib = tmp_path / "lib"
    assert assets_main(["import", str(tmp_path / "crate.stl"), "--name", "crate", "--out", str(lib / "crate")]) == 0
    capsys.readouterr()
    assert scenegen_main(["build", "--assets", str(lib), "--objects", "crate", "--out", str(tmp_path / "scene")]) == 0
    err = capsys.readouterr().err
    assert "notice: no grasp of crate in this scene: crate lies 100 x 100 mm wide and 100 mm tall and the 2F-85" in err
    data = ["dataset", "--assets", str(lib), "--objects", "crate", "--scenes", "1", "--clutter", "0"]
    assert scenegen_main([*data, "--out", str(tmp_path / "data")]) == 0
    assert "warning: no grasp of crate in any of the 1 scenes: crate is 100 x 100 x 100 mm" in capsys.readouterr().err
    report = tmp_path / "report"
    args = ["run", "--objects", "crate,soap", "--trials", "1", "--clutter", "0", "--out", str(report)]
    assert eval_main([*args, "--assets", str(lib), "--assets", str(library)]) == 0
    err = capsys.readouterr().err
    assert err.count("warning: no scene had a labelled grasp of") == 1  # the crate's, not the soap's
    assert "grasp of crate (crate is 100 x 100 x 100 mm and the 2F-85 opens 85 mm: too wide to grasp from above" in err
    summary = json.loads((report / "summary.json").read_text())
    assert len(summary["warnings"]) == 1
    assert "Warning: no scene had a labelled grasp of crate" in (report / "report.html").read_text()
    assert json.loads((report / "results.jsonl").read_text().splitlines()[0])["no_grasp_label"] is True
    net = ["run", "--objects", "crate", "--planner", "dgbcm-mask-gt", "--trials", "1", "--clutter", "0"]
    assert eval_main([*net, "--assets", str(lib), "--out", str(tmp_path / "net")]) == 0  # the grasp network's 0%
    assert "warning: no scene had a labelled grasp of crate" in capsys.readouterr().err
    assert scenegen_main(["build", "--assets", str(library), "--objects", "soap", "--out", str(tmp_path / "s2")]) == 0
    assert "no grasp of" not in capsys.readouterr().err  # a soap bar fits


def test_pieces_passing_into_each_other_become_one_solid(tmp_path, capsys):
    """Two boxes sunk 30 x 30 x 20 mm into each other (as CAD parts are): their shared space counted twice, the
    mass came out 25% high and the import was refused ("CoACD's hulls hold 0.85x the solid's volume")."""
    import trimesh

    a = trimesh.creation.box(extents=(0.05, 0.03, 0.03))
    b = a.copy().apply_translation([0.02, 0.0, 0.01])
    trimesh.util.concatenate([a, b]).export(tmp_path / "pair.obj")
    assert assets_main(["import", str(tmp_path / "pair.obj"), "--name", "pair", "--out", str(tmp_path / "pair")]) == 0
    assert "2 pieces pass into each other (20.0% of their summed volume shared)" in capsys.readouterr().err
    info = assets.read_info(tmp_path / "pair")
    assert info.volume == pytest.approx(2 * 45e-6 - 18e-6, rel=1e-6)  # the union: 72 cm^3, not 90
    test_assets.test_hulls_and_mesh(tmp_path / "pair")


def test_eval_detector_says_which_classes_it_did_not_score(library, tmp_path, capsys):
    """The mAP over the classes the detector knows read as the split's: the soap's instances went unscored
    with only a JSON field saying so."""
    from perception.cli import main as perception_main

    data = ["dataset", "--assets", str(library), "--objects", "soap,cola", "--scenes", "4", "--clutter", "0"]
    data += ["--split", "0.5,0.25,0.25", "--grasp-trials", "0", "--turned-trials", "0", "--out", str(tmp_path / "d")]
    assert scenegen_main(data) == 0
    capsys.readouterr()
    assert perception_main(["eval-detector", "--data", str(tmp_path / "d" / "test")]) == 0
    out, err = capsys.readouterr()
    assert json.loads(out)["classes_the_model_lacks"] == ["soap"]
    assert "perception: warning: the detector was not trained on soap: not scored" in err


def test_a_flat_object_gets_grasps_raised_off_the_table(tmp_path):
    """A 50 x 150 x 16 mm box lying flat: its contacts lie 8 mm above the table, less than the fingertips
    reach below them, so every grasp was dropped (the table "in the way") although every executor raises
    a grasp until the tips clear the table (assets.robots.clear_of_table). Now they are kept, raised, and
    the simulated 2F-85 lifts the box with them."""
    import trimesh

    trimesh.creation.box(extents=(0.05, 0.15, 0.016)).export(tmp_path / "remote.stl")
    lib = tmp_path / "lib"
    assert assets_main(["import", str(tmp_path / "remote.stl"), "--name", "remote", "--out", str(lib / "remote")]) == 0
    for seed in (1, 2):
        out = tmp_path / f"scene{seed}"
        args = ["build", "--assets", str(lib), "--objects", "remote", "--clutter", "0", "--seed", str(seed)]
        assert scenegen_main([*args, "--out", str(out)]) == 0
        meta = json.loads((out / "meta.json").read_text())
        assert meta["instances"][0]["pos"][2] < 0.76  # lying flat on the 0.75 m table
        assert meta["instances"][0]["grasps"] >= 3, seed
        assert meta["grasp_trials"]["remote"].get("success", 0) >= 1, meta["grasp_trials"]
