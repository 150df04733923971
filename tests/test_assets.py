"""Every asset folder: Menagerie layout, compiles, steps without warnings, rests upright, sane hulls."""

import dataclasses
import json
from pathlib import Path

import mujoco
import numpy as np
import pytest
import trimesh

import assets
from assets.build import build_asset
from graspkit.errors import UserError
from graspkit.provenance import dumps

ASSET_DIRS = sorted(p for p in assets.ROOT.iterdir() if (p / f"{p.name}.xml").is_file())
# Assets made by `reconstruct run` from photos (benchmarks/reconstruct_accuracy.py --keep): the same tests.
RECONSTRUCTED = sorted(p for p in (assets.ROOT / "reconstructed").glob("*") if (p / f"{p.name}.xml").is_file())
ALL_DIRS = ASSET_DIRS + RECONSTRUCTED


def _id(folder: Path) -> str:
    return f"{folder.parent.name}/{folder.name}" if folder.parent.name == "reconstructed" else folder.name


def test_registry_lists_every_folder():
    assert [p.name for p in ASSET_DIRS] == sorted(assets.names())
    assert [p.name for p in RECONSTRUCTED] == ["cola", "handset"]
    for folder in RECONSTRUCTED:
        assert "reconstructed from" in (folder / "README.md").read_text()
    assert assets.path("cola") == assets.ROOT / "cola" / "cola.xml"
    with pytest.raises(UserError, match="unknown object 'colaa'"):
        assets.path("colaa")


@pytest.mark.parametrize("folder", ALL_DIRS, ids=_id)
def test_layout(folder: Path):
    name = folder.name
    for rel in (f"{name}.xml", "scene.xml", "README.md", "LICENSE", "asset.json", "meshes"):
        assert (folder / rel).exists(), f"{folder / rel} missing"
    assert "## Provenance" in (folder / "README.md").read_text()
    assert '<include file="' + name + '.xml"/>' in (folder / "scene.xml").read_text()


@pytest.mark.parametrize("folder", ALL_DIRS, ids=_id)
def test_default_classes(folder: Path):
    model = mujoco.MjModel.from_xml_path(str(folder / f"{folder.name}.xml"))
    visual = [g for g in range(model.ngeom) if model.geom_group[g] == 2]
    collision = [g for g in range(model.ngeom) if model.geom_group[g] == 3]
    assert visual
    assert collision
    assert all(model.geom_contype[g] == 0 and model.geom_conaffinity[g] == 0 for g in visual)
    assert all(model.geom_contype[g] == 1 and model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH for g in collision)
    info = assets.read_info(folder)
    assert len(collision) == info.hull_count
    assert model.body_mass[1] == pytest.approx(info.mass, rel=1e-5)


@pytest.mark.parametrize("folder", ALL_DIRS, ids=_id)
def test_rests_upright_without_warnings(folder: Path):
    model = mujoco.MjModel.from_xml_path(str(folder / "scene.xml"))
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    data.qpos[2] += 0.01  # drop from 1 cm
    body = model.body(folder.name).id
    steps = int(2.0 / model.opt.timestep)
    for step in range(steps):
        # Noise: random horizontal pushes (about 0.2 g) during the first 0.5 s, then let it settle.
        if step < int(0.5 / model.opt.timestep):
            data.xfrc_applied[body, :2] = rng.normal(0, 0.2 * 9.81 * model.body_mass[body] / 2, 2)
        else:
            data.xfrc_applied[body] = 0.0
        if step == steps - int(0.5 / model.opt.timestep):
            pos0, rot0 = data.xpos[body].copy(), data.xmat[body].reshape(3, 3).copy()
        mujoco.mj_step(model, data)
    assert not np.any(data.warning.number), f"MuJoCo warnings: {data.warning.number}"
    z_axis = data.xmat[body].reshape(3, 3)[:, 2]
    assert z_axis[2] > np.cos(np.deg2rad(5)), f"tilted by {np.degrees(np.arccos(z_axis[2])):.1f} deg"
    # At rest: over the last 0.5 s it moved less than 0.1 mm and turned less than 0.1 degree
    # (contact chatter leaves instantaneous velocities of ~1e-2 rad/s on flat hull faces).
    turn = np.arccos(np.clip((np.trace(rot0.T @ data.xmat[body].reshape(3, 3)) - 1) / 2, -1, 1))
    assert np.linalg.norm(data.xpos[body] - pos0) < 1e-4
    assert np.degrees(turn) < 0.1
    assert abs(data.xpos[body, 2]) < 2e-3, "not resting on the floor"


@pytest.mark.parametrize("folder", ALL_DIRS, ids=_id)
def test_hulls_and_mesh(folder: Path):
    name = folder.name
    info = assets.read_info(folder)
    mesh = trimesh.load_mesh(folder / "meshes" / f"{name}_watertight.obj", process=False)
    assert mesh.is_watertight
    assert mesh.is_winding_consistent
    assert mesh.volume == pytest.approx(info.volume, rel=1e-4)
    hull_files = sorted((folder / "meshes").glob(f"{name}_collision_*.obj"))
    assert 1 <= len(hull_files) == info.hull_count <= 32
    hulls = [trimesh.load_mesh(p) for p in hull_files]
    for h in hulls:  # convex: every vertex on the inner side of every face plane (1 um tolerance)
        assert h.is_watertight
        heights = (h.vertices[None, :, :] - h.triangles[:, :1, :]) @ h.face_normals[:, :, None]
        assert heights.max() < 1e-6
    ratio = sum(h.volume for h in hulls) / mesh.volume
    # Hulls must cover the mesh (up to CoACD's approximation) without much excess volume.
    assert 0.98 <= ratio <= info.hull_volume_ratio_max
    assert ratio == pytest.approx(info.hull_volume_ratio, rel=1e-3)


def test_build_is_deterministic(tmp_path: Path):
    """Rebuilding an asset gives the committed bytes (pear: the quickest decomposition)."""
    build_asset("pear", tmp_path)
    committed = assets.ROOT / "pear"
    rebuilt = tmp_path / "pear"
    names = sorted(p.relative_to(committed) for p in committed.rglob("*") if p.is_file())
    assert names == sorted(p.relative_to(rebuilt) for p in rebuilt.rglob("*") if p.is_file())
    record = json.loads((rebuilt / "asset.json").read_text())
    assert record.pop("provenance")["versions"]["coacd"]  # what rebuilt it; the committed files' commit is their own
    (rebuilt / "asset.json").write_text(dumps(record))
    changed = [str(n) for n in names if (committed / n).read_bytes() != (rebuilt / n).read_bytes()]
    assert not changed, f"rebuild differs in {changed}; regenerate with `python -m assets.build`"


def test_cola_ends_carry_print_that_stereo_can_match():
    """The can's lid and base show texture at a capture's scale (photos from 0.25 m, 640x480): SIFT finds
    keypoints inside both ends, as on a real can's tab, lettering and stamped rings (207 on the lid, 96 on
    the base). Plain aluminium grain finer than a pixel (the ends before 2026-12-15) gave 0 and 8 here, and
    the reconstruction's stereo nothing to match."""
    import cv2

    model = mujoco.MjModel.from_xml_path(str(assets.ROOT / "cola" / "scene.xml"))
    model.mat_specular[:] = 0  # matte, dimmer light: a highlight would saturate the lid
    model.light_specular[:] = 0
    model.vis.headlight.specular[:] = 0
    model.vis.headlight.diffuse[:] = 0.4
    model.vis.headlight.ambient[:] = 0.3
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    option = mujoco.MjvOption()
    option.geomgroup[:] = 0
    option.geomgroup[2] = 1  # the visual meshes only: no floor in front of the base
    disc = np.zeros((480, 640), np.uint8)
    cv2.circle(disc, (320, 240), 80, 255, -1)  # inside either end: its rim is ~100 px from the centre
    sift = cv2.SIFT_create()
    found = {}
    with mujoco.Renderer(model, 480, 640) as renderer:
        for end, elevation in (("lid", -89.9), ("base", 89.9)):
            cam = mujoco.MjvCamera()
            cam.lookat[:] = model.stat.center
            cam.distance, cam.elevation, cam.azimuth = 0.25, elevation, 90.0
            renderer.update_scene(data, cam, option)
            found[end] = len(sift.detect(cv2.cvtColor(renderer.render(), cv2.COLOR_RGB2GRAY), disc))
    assert found["lid"] >= 20, found
    assert found["base"] >= 20, found


def test_a_nearly_convex_solid_collides_as_its_one_hull_and_a_concave_one_as_coacd_parts(tmp_path: Path):
    """Reconstructions carry dents of stereo noise: CoACD cut such a ball into 16 parts in 117 s. Within
    ``single_hull_within`` of its convex hull a solid gets that hull; a concave solid still gets CoACD's parts."""
    import time

    from assets.mjcf import AssetSpec, Material, convex_hulls, write_asset

    ball = trimesh.creation.icosphere(subdivisions=4, radius=0.04)
    rng = np.random.default_rng(3)
    ball.vertices *= 1.0 - 0.03 * rng.random((len(ball.vertices), 1))  # dents of up to 1.2 mm
    ball.apply_translation([0, 0, 0.04])
    assert ball.is_watertight
    assert 1.0 < ball.convex_hull.volume / ball.volume < 1.05
    spec = AssetSpec("dented", 0, 500.0, (0.8, 0.01, 0.001), "a dented ball", hull_volume_ratio_max=1.2)
    t0 = time.perf_counter()
    write_asset(
        dataclasses.replace(spec, single_hull_within=0.05),
        ball,
        [("dented", ball.vertices, ball.faces, None, "dented")],
        {"dented": Material(rgba=(0.8, 0.2, 0.2, 1.0))},
        tmp_path / "dented",
        ["a test"],
    )
    assert time.perf_counter() - t0 < 30
    test_hulls_and_mesh(tmp_path / "dented")  # convex, covering, within the bound
    facts = json.loads((tmp_path / "dented" / "asset.json").read_text())
    assert facts["hull_count"] == 1
    assert facts["coacd"]["single_hull_within"] == 0.05
    assert facts["coacd"]["one_hull"]
    assert "the solid's own convex hull" in (tmp_path / "dented" / "README.md").read_text()
    test_rests_upright_without_warnings(tmp_path / "dented")
    # An L-shaped bar: its convex hull is 40% larger, so it is cut, whatever the setting.
    import shapely

    ell = shapely.Polygon([(0, 0), (0.06, 0), (0.06, 0.02), (0.02, 0.02), (0.02, 0.06), (0, 0.06)])
    ell = trimesh.creation.extrude_polygon(ell, 0.02)
    assert ell.convex_hull.volume / ell.volume > 1.2
    assert len(convex_hulls(ell, 0.05, 16, single_within=0.05)) >= 2


def test_a_very_fine_mesh_is_decomposed_from_a_decimated_copy():
    """CoACD took over 10 min on a 328k-triangle sphere: above COACD_MAX_FACES it gets a watertight
    decimation of COACD_FACES, and the hull still holds the fine solid."""
    from assets.mjcf import COACD_FACES, COACD_MAX_FACES, coacd_input, convex_hulls

    coarse = trimesh.creation.icosphere(4, radius=0.04)  # 5120 triangles: left as it is
    assert len(coarse.faces) <= COACD_MAX_FACES
    assert coacd_input(coarse) is coarse
    fine = trimesh.boolean.union(
        [trimesh.creation.icosphere(5, radius=0.03), trimesh.creation.cylinder(0.008, 0.07, sections=96)],
        engine="manifold",
    )  # a ball with a stub: 20k+ triangles
    assert len(fine.faces) > COACD_MAX_FACES
    small = coacd_input(fine)
    assert len(small.faces) <= COACD_FACES
    assert small.is_watertight
    assert small.volume == pytest.approx(fine.volume, rel=0.005)
    (hull,) = convex_hulls(fine, 0.05, 16, max_vertices=256, single_within=0.05)  # the one-hull path: quick
    assert hull.is_convex
    assert hull.volume / fine.volume >= 0.98
    assert trimesh.proximity.signed_distance(hull, fine.vertices[::50]).min() > -1e-3  # covers it within 1 mm


def test_coacd_search_and_input_size_are_spec_fields_and_recorded(tmp_path: Path):
    """Reconstructions cut their hulls with fewer search iterations on a decimated copy (AssetSpec's
    coacd_iterations / coacd_faces): the hulls still hold the solid, the record says how they were made, and a
    spec that leaves both alone writes neither (the shipped assets' records keep their bytes)."""
    import shapely

    from assets.mjcf import AssetSpec, Material, coacd_input, write_asset

    ell = shapely.Polygon([(0, 0), (0.06, 0), (0.06, 0.02), (0.02, 0.02), (0.02, 0.06), (0, 0.06)])
    ell = trimesh.creation.extrude_polygon(ell, 0.02)
    for _ in range(3):
        ell = ell.subdivide()
    assert len(ell.faces) > 1000
    small = coacd_input(ell, 600)
    assert len(small.faces) <= 600
    assert small.is_watertight
    assert small.volume == pytest.approx(ell.volume, rel=0.005)
    assert coacd_input(ell) is ell  # under COACD_MAX_FACES: as it is
    spec = AssetSpec("ell", 0, 500.0, (0.8, 0.01, 0.001), "an L-shaped bar", hull_volume_ratio_max=1.2)
    for label, s in (("fast", dataclasses.replace(spec, coacd_iterations=40, coacd_faces=600)), ("plain", spec)):
        out = tmp_path / label / "ell"
        write_asset(s, ell, [("ell", ell.vertices, ell.faces, None, "ell")], {"ell": Material()}, out, ["a test"])
        test_hulls_and_mesh(out)  # convex, covering, within the bound
        facts = json.loads((out / "asset.json").read_text())["coacd"]
        assert facts.get("mcts_iterations") == (40 if label == "fast" else None)
        assert facts.get("input_faces") == (600 if label == "fast" else None)
        assert json.loads((out / "asset.json").read_text())["hull_count"] >= 2  # an L is cut either way


def test_hulls_over_their_bound_are_written_with_a_warning(tmp_path: Path):
    """A reconstruction's hulls can hold more than the stated bound (a dented can's convex hull: 1.26x): the
    asset says so in asset.json's warnings and the README, instead of only a number in a table."""
    from assets.mjcf import AssetSpec, Material, write_asset

    box = trimesh.creation.box((0.04, 0.03, 0.02))
    box.apply_translation([0, 0, 0.01])
    spec = AssetSpec("boxy", 0, 500.0, (0.8, 0.01, 0.001), "a box", hull_volume_ratio_max=1.2)
    for bound, warned in ((1.2, False), (0.9, True)):
        out = tmp_path / f"b{bound}" / "boxy"
        write_asset(
            dataclasses.replace(spec, hull_volume_ratio_max=bound, single_hull_within=0.05),
            box,
            [("boxy", box.vertices, box.faces, None, "boxy")],
            {"boxy": Material()},
            out,
            ["a test"],
        )
        facts = json.loads((out / "asset.json").read_text())
        said = [w for w in facts.get("warnings", []) if "collision hulls hold" in w]
        assert bool(said) == warned, facts.get("warnings")
        assert ("collision hulls hold" in (out / "README.md").read_text()) == warned
