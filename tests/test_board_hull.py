"""The object from the board's print alone (reconstruct.hull.board_hull): a plain grey block, on which
stereo finds next to nothing, on a capture with the true camera poses."""

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh

from reconstruct.capture import CaptureConfig, capture

pytest.importorskip("open3d")


@pytest.fixture(scope="module")
def block(tmp_path_factory):
    """(photos, K, poses, reference mesh in the board frame, the mesh file) of a plain grey 50 x 40 x 45 mm block,
    two rings of 12 photos."""
    root = tmp_path_factory.mktemp("block")
    mesh = trimesh.creation.box((0.05, 0.04, 0.045))
    mesh.apply_translation([0, 0, 0.0225])
    mesh.export(root / "block.obj")
    cfg = CaptureConfig(width=640, height=480, elevations_deg=(25.0, 50.0), views_per_ring=12, seed=4)
    photos = capture(cfg, root / "block.obj", root / "photos")
    data = json.loads((photos / "cameras.json").read_text())
    poses = {Path(v["image"]).name: np.array(v["world_from_camera"]) for v in data["views"]}
    mesh.apply_transform(np.array(data["world_from_object"]))
    return photos, np.array(data["views"][0]["K"]), poses, mesh, root / "block.obj"


def test_the_print_holds_a_plain_block_that_stereo_cannot_see(block):
    from graspkit.charuco import BoardConfig
    from reconstruct.hull import HullConfig, PhotoSet, board_hull, stereo_cover

    photos, K, poses, ref, _ = block
    ps = PhotoSet(photos / "images", K, 0.0, poses, [], np.zeros((0, 3)), BoardConfig.load(photos / "board.json"))
    found = board_hull(ps, HullConfig())
    assert len(found.prints) == 24
    core = found.core
    # Inside the block, but for the roof over its plain top: no photo sees the board through the space just
    # above the top's middle (the views look down at 25-50 degrees).
    below_top = core[core[:, 2] < ref.bounds[1, 2] - 0.002]
    assert len(below_top) > 0.8 * len(core)
    depth = trimesh.proximity.signed_distance(ref, below_top)  # > 0 inside
    assert np.mean(depth > 0) > 0.97  # 1.0 here (24 photos; with two photos to free a voxel, 0.90)
    assert depth.min() > -0.003
    lo, hi = ref.bounds
    assert np.all(core[:, :2].min(axis=0) > lo[:2] - 0.006)
    assert np.all(core[:, :2].max(axis=0) < hi[:2] + 0.006)
    # It fills the block, not a sliver: its layers 10-30 mm up hold most of the footprint (the erosion
    # leaves the lowest 5 mm out).
    for z in (0.01, 0.02, 0.03):
        layer = core[np.abs(core[:, 2] - z) < found.voxel / 2]
        assert len(layer) * found.voxel**2 > 0.5 * 0.05 * 0.04, z
    # Stereo's cover of the core: none without points, all with the block's own surface.
    assert stereo_cover(core, found.voxel, np.zeros((0, 3))) == 0.0
    assert stereo_cover(core, found.voxel, ref.sample(20_000, seed=0)) > 0.9  # 0.94: the core stops 10 mm below the top
    # Nothing stands on an empty board: no core. Photos too small to match the print on (320x240) would
    # leave the whole board standing: no core either, rather than the board for the object.
    for size, views_per_ring in (((640, 480), 12), ((320, 240), 8)):
        empty = capture(
            CaptureConfig(width=size[0], height=size[1], elevations_deg=(40.0,), views_per_ring=views_per_ring, seed=5),
            _tiny_mesh(photos.parent),
            photos.parent / f"empty_{size[0]}",
        )
        views = json.loads((empty / "cameras.json").read_text())["views"]
        poses = {Path(v["image"]).name: np.array(v["world_from_camera"]) for v in views}
        board = BoardConfig.load(empty / "board.json")
        none = board_hull(PhotoSet(empty / "images", np.array(views[0]["K"]), 0.0, poses, [], np.zeros((0, 3)), board))
        assert len(none.core) * none.voxel**3 < 0.05 * 0.05 * 0.04 * 0.045, size


def _tiny_mesh(folder: Path) -> Path:
    """A 3 mm cube: next to nothing on the board (a capture needs a mesh)."""
    m = trimesh.creation.box((0.003, 0.003, 0.003))
    m.apply_translation([0, 0, 0.0015])
    m.export(folder / "tiny.obj")
    return folder / "tiny.obj"


@pytest.mark.slow
def test_reconstruct_run_keeps_a_plain_block_and_says_where_its_shape_came_from(block, tmp_path):
    """Before the print hull, the benchmark's plain grey block came out as a sliver (F@2mm 0.005, 99% of its
    volume lost) and nothing said so. Run as a user runs it, in its own process: its warnings reach the
    terminal (threads reading photos once left fd 2 on /dev/null, and the warnings with it)."""
    import subprocess
    import sys

    from reconstruct.evaluate import EvalConfig, compare_meshes

    _photos, _K, _poses, ref, mesh = block
    # The default capture (two rings of 24): a set too sparse for stereo pairs is refused, print hull or not.
    photos = capture(CaptureConfig(seed=4), mesh, tmp_path / "photos")
    cli = [str(Path(sys.executable).with_name("reconstruct")), "run", str(photos), "--name", "block"]
    cli += ["--density", "500", "--out", str(tmp_path / "block"), "--poses", str(photos / "cameras.json")]
    done = subprocess.run(cli, capture_output=True, text=True, timeout=600, check=False)
    assert done.returncode == 0, done.stderr[-2000:]
    facts = json.loads((tmp_path / "block" / "asset.json").read_text())
    assert "reconstruct: WARNING: " in done.stderr
    assert "collision hulls (CoACD)" in done.stderr  # the progress line after the silhouettes' threads
    hull = facts["reconstruction"]["board_hull"][0]
    assert hull["core_used"]
    assert hull["stereo_cover"] < 0.5
    assert any("comes from the board's print and the silhouettes alone" in w for w in facts["warnings"])
    assert "comes from the board's print and the silhouettes alone" in (tmp_path / "block" / "README.md").read_text()
    import trimesh

    solid = trimesh.load(tmp_path / "block" / "meshes" / "block_watertight.obj", force="mesh")
    q = compare_meshes(solid, ref, EvalConfig(samples=20_000))
    assert abs(q["volume_error"]) < 0.3
    assert q["fscore_5mm"] > 0.7


def _plain_box(folder: Path, size: tuple[float, float, float], kd: str, seed: int):
    """A box of one colour (``kd``, the MTL's diffuse) photographed with 12 views a ring: (its mesh in the board
    frame, K, poses, the print hull, the PhotoSet with the print hull's core, known poses, no stereo)."""
    mesh = trimesh.creation.box(size)
    mesh.apply_translation([0, 0, size[2] / 2])
    return _plain_object(folder, mesh, kd, seed)


def _plain_object(folder: Path, mesh: trimesh.Trimesh, kd: str, seed: int):
    """:func:`_plain_box` for any ``mesh`` standing on z = 0."""
    from graspkit.charuco import BoardConfig
    from reconstruct.hull import PhotoSet, board_hull

    mesh.export(folder / "box.obj")
    (folder / "box.mtl").write_text(f"newmtl plain\nKd {kd}\nKs 0.05 0.05 0.05\nNs 20\n")
    (folder / "box.obj").write_text("mtllib box.mtl\nusemtl plain\n" + (folder / "box.obj").read_text())
    photos = capture(CaptureConfig(views_per_ring=12, seed=seed), folder / "box.obj", folder / "photos")
    data = json.loads((photos / "cameras.json").read_text())
    poses = {Path(v["image"]).name: np.array(v["world_from_camera"]) for v in data["views"]}
    K = np.array(data["views"][0]["K"])
    mesh.apply_transform(np.array(data["world_from_object"]))
    board = BoardConfig.load(photos / "board.json")
    found = board_hull(PhotoSet(photos / "images", K, 0.0, poses, [], np.zeros((0, 3)), board))
    ps = PhotoSet(photos / "images", K, 0.0, poses, [], np.zeros((0, 3)), board, board_core=found.core)
    return mesh, K, poses, found, ps


def test_shared_colours_keep_a_plain_top_that_the_low_photos_lose(tmp_path):
    """The benchmark's plain grey block (a 60 mm cube, albedo 0.5) lost its top: against the board in the high photos
    GrabCut kept the light top face, against the light table in the low ones it gave it away (it had seen only the
    darker sides there), and the hull came out 18.8% too small. Shared colours give each photo's GrabCut the
    colours the others show for certain."""
    from reconstruct.dense import project_points
    from reconstruct.hull import HullConfig, set_silhouettes

    mesh, K, poses, found, ps = _plain_box(tmp_path, (0.06, 0.06, 0.06), "0.5 0.5 0.5", seed=2)
    lo, hi = mesh.bounds
    g = np.linspace(0.003, 0.057, 15)  # the top face, 3 mm in from its edges
    top = np.array([[lo[0] + x, lo[1] + y, hi[2]] for x in g for y in g])
    lost = {}
    for shared in (False, True):
        sils = set_silhouettes(ps, HullConfig(shared_colours=shared), prints=found.prints)
        kept = []
        for name in sorted(poses)[:12]:  # the 25-degree ring
            uv = np.round(project_points(top, K, np.zeros(5), poses[name])).astype(int)
            kept.append(sils[name][uv[:, 1], uv[:, 0]].mean())
        lost[shared] = sum(k < 0.5 for k in kept)
    assert lost[False] >= 5  # 7 of the 12 low photos gave the top away
    assert lost[True] <= 1  # 1


def test_lower_tops_takes_a_plain_flat_top_down_from_its_roof(tmp_path):
    """Photos from 25 degrees up or more bound a plain flat top only by the rays that graze its far edges, and
    those meet over the middle in a roof (the benchmark's black remote: 31 mm high against 20). With
    ``lower_tops`` the top flows down to what its edges hold while every silhouette keeps its voxels; the sides
    stay where the silhouettes put them."""
    from reconstruct.evaluate import EvalConfig, compare_meshes
    from reconstruct.hull import HullConfig, carve_sets, set_silhouettes

    mesh, _K, _poses, found, ps = _plain_box(tmp_path, (0.04, 0.12, 0.018), "0.08 0.08 0.09", seed=5)
    sils = set_silhouettes(ps, HullConfig(), prints=found.prints)
    lo, hi = mesh.bounds
    g = np.stack(
        np.meshgrid(np.linspace(lo[0] + 0.005, hi[0] - 0.005, 7), np.linspace(lo[1] + 0.005, hi[1] - 0.005, 21))
    )
    down = np.column_stack([g[0].ravel(), g[1].ravel(), np.full(g[0].size, 0.2)])  # rays down onto the top
    got = {}
    for lower in (False, True):
        solid, _ = carve_sets([ps], HullConfig(lower_tops=lower), silhouettes=[sils])
        q = compare_meshes(solid, mesh, EvalConfig(samples=20_000))
        at, ray, _ = solid.ray.intersects_location(down, np.tile([0.0, 0.0, -1.0], (len(down), 1)))
        tops = np.full(len(down), -np.inf)
        np.maximum.at(tops, ray, at[:, 2])
        got[lower] = (
            float(np.median(tops)) - hi[2],
            q["fscore_2mm"],
            q["volume_error"],
            solid.metadata.get("top_lowered"),
        )
    # The top's median height over the slab, from above: off 5.7 mm too high (a roof), lowered 1.0 mm too low.
    assert got[False][0] > 0.004
    assert abs(got[True][0]) < 0.0025
    assert got[True][1] > got[False][1] + 0.1  # F@2mm 0.725 -> 0.933
    assert abs(got[True][2]) < abs(got[False][2]) / 2  # volume +31% -> +4.7%
    assert got[False][3] is None
    assert got[True][3]["max_mm"] > 5  # 14 mm, as the run's asset.json and README say
    assert not got[True][3]["undone"]  # a roof goes leaving the silhouettes whole
    assert got[True][3]["bare_per_voxel"] < HullConfig().top_round_bare / 2


def test_lower_tops_leaves_a_plain_round_top_at_the_silhouettes_bound(tmp_path):
    """A plain ball's top, lowered like a roof, comes out flat (the benchmark's red ball: volume 4.4% -> 6.2% small):
    taking it down bares the silhouettes along every outline, which a roof's going does not, so the lowering is
    undone and the hull is the one without it, to the byte."""
    from reconstruct.hull import HullConfig, carve_sets, set_silhouettes

    ball = trimesh.creation.icosphere(subdivisions=4, radius=0.03)
    ball.apply_translation([0, 0, 0.03])
    _mesh, _K, _poses, found, ps = _plain_object(tmp_path, ball, "0.55 0.08 0.06", seed=3)
    sils = set_silhouettes(ps, HullConfig(), prints=found.prints)
    kept, _ = carve_sets([ps], HullConfig(), silhouettes=[sils])
    off, _ = carve_sets([ps], HullConfig(lower_tops=False), silhouettes=[sils])
    facts = kept.metadata["top_lowered"]
    assert facts["undone"]
    assert facts["bare_per_voxel"] > HullConfig().top_round_bare
    assert facts["max_mm"] > 2  # it would have come down, flattening the top
    assert np.array_equal(kept.vertices, off.vertices)
    assert np.array_equal(kept.faces, off.faces)
