"""Dense surface (SGBM pairs fused in a TSDF), its cleaning into a watertight mesh, and the visual hull
carved by the stereo free space, against the reference, on a capture with the true camera poses."""

import json
from pathlib import Path

import numpy as np
import pytest

import assets
from reconstruct.capture import CaptureConfig, capture
from reconstruct.evaluate import EvalConfig, compare_meshes

pytest.importorskip("open3d")


@pytest.fixture(scope="module")
def cola_stereo(tmp_path_factory):
    """(photos folder, K, poses, stereo depths, fused surface) of a 48-view capture of the cola."""
    from reconstruct.dense import DenseConfig, fuse, stereo_depths

    cfg = CaptureConfig(width=640, height=480, elevations_deg=(25.0, 50.0), views_per_ring=24, seed=2)
    photos = capture(cfg, assets.ROOT / "cola" / "meshes" / "cola.obj", tmp_path_factory.mktemp("cola") / "photos")
    views = json.loads((photos / "cameras.json").read_text())["views"]
    poses = {Path(v["image"]).name: np.array(v["world_from_camera"]) for v in views}
    K = np.array(views[0]["K"])
    dense = DenseConfig(baseline=(0.05, 0.20), block=3)
    stereo = stereo_depths(photos / "images", K, 0.0, poses, dense)
    return photos, K, poses, stereo, fuse(stereo, dense)


def test_fused_surface_lies_on_the_reference(cola_stereo):
    from reconstruct.clean import clean_mesh

    _photos, _K, _poses, stereo, mesh = cola_stereo
    assert len(stereo) >= 20
    big = max(mesh.split(only_watertight=False), key=lambda m: len(m.faces))
    m = compare_meshes(big, assets.watertight_mesh("cola"), EvalConfig(samples=20_000))
    # What is fused lies on the can (precision); the hidden bottom keeps recall lower until cleaning closes it.
    assert m["precision_2mm"] > 0.8
    assert m["fscore_5mm"] > 0.7
    solid = clean_mesh(mesh)
    assert solid.is_watertight
    assert solid.bounds[0, 2] == pytest.approx(0.0, abs=1e-6)  # stands on the board plane
    c = compare_meshes(solid, assets.watertight_mesh("cola"), EvalConfig(samples=20_000))
    assert c["recall_2mm"] > m["recall_2mm"]  # the closed bottom is found
    assert c["chamfer_mm"] < 2.5
    assert c["volume_error"] < 0.10


@pytest.mark.slow
def test_visual_hull_carved_by_stereo_closes_the_can_where_stereo_has_holes(cola_stereo):
    from reconstruct.hull import HullConfig, carve

    photos, K, poses, stereo, mesh = cola_stereo
    seen = max(mesh.split(only_watertight=False), key=lambda m: len(m.faces))
    ref = assets.watertight_mesh("cola")
    stereo_only = compare_meshes(seen, ref, EvalConfig(samples=20_000))
    hull, used = carve(photos / "images", K, 0.0, poses, stereo, seen.vertices, HullConfig())
    assert used == len(poses)  # every photo gave a silhouette
    assert hull.is_watertight
    assert hull.bounds[0, 2] == pytest.approx(0.0, abs=1e-6)
    q = compare_meshes(hull, ref, EvalConfig(samples=20_000))
    assert q["recall_2mm"] > stereo_only["recall_2mm"] + 0.2  # the plain red paint stereo missed is there
    assert q["chamfer_mm"] < 1.0
    assert q["volume_error"] < 0.05
    # GrabCut draws from OpenCV's global RNG: a silhouette must not depend on what ran before it.
    import cv2

    from reconstruct.hull import silhouette

    name = sorted(poses)[5]
    image = cv2.imread(str(photos / "images" / name))
    box = (seen.vertices.min(axis=0) - 0.01, seen.vertices.max(axis=0) + 0.01)
    first = silhouette(image, K, np.zeros(5), poses[name], seen.vertices, None, box)
    cv2.randu(np.zeros((100, 100)), 0, 1)
    assert np.array_equal(first, silhouette(image, K, np.zeros(5), poses[name], seen.vertices, None, box))
    # The stereo free space carves the lid's recess, 4 mm below the rim, that the silhouettes roof over.
    # Measured at 44999ad (the hull, the silhouettes alone, the can): 117.9 / 124.7 / 118.0 mm at the centre,
    # 117.8 / 121.5 / 118.0 mm at (15, 10) mm; carving without stereo is not repeated here (95 s).
    for x, y in ((0.0, 0.0), (0.01, 0.0), (0.0, -0.012), (0.015, 0.01)):
        tops = [m.ray.intersects_location([[x, y, 0.3]], [[0, 0, -1.0]])[0][:, 2].max() for m in (hull, ref)]
        assert abs(tops[0] - tops[1]) < 0.0015


@pytest.mark.slow
def test_texture_baked_from_the_photos_renders_like_them(cola_stereo, tmp_path):
    """Bake a texture onto the reference can from its photos, photograph the result the same way (same
    poses, same light): it must look like the photos, far more than the can in one flat colour does."""
    import cv2

    from assets.mjcf import write_obj
    from reconstruct.texture import bake_texture

    photos, K, poses, _stereo, _mesh = cola_stereo
    ref = assets.watertight_mesh("cola")
    baked = bake_texture(ref, photos / "images", K, 0.0, poses)
    assert baked.texture.shape == (1024, 1024, 3)
    assert baked.seen_fraction > 0.7  # all but the bottom and the grazing texels
    flat = np.full_like(baked.texture, np.median(baked.texture.reshape(-1, 3), axis=0).astype(np.uint8))
    cfg = CaptureConfig(width=640, height=480, elevations_deg=(25.0, 50.0), views_per_ring=24, seed=2)
    errors = {}
    for name, tex in (("baked", baked.texture), ("flat", flat)):
        write_obj(tmp_path / f"{name}.obj", baked.vertices, baked.faces, baked.uv)
        cv2.imwrite(str(tmp_path / f"{name}.png"), cv2.cvtColor(tex, cv2.COLOR_RGB2BGR))
        again = capture(cfg, tmp_path / f"{name}.obj", tmp_path / f"photos_{name}", texture=tmp_path / f"{name}.png")
        diffs = []
        for view in sorted(poses)[::6]:
            a = cv2.imread(str(photos / "images" / view)).astype(float)
            b = cv2.imread(str(again / "images" / view)).astype(float)
            changed = np.abs(a - b).max(axis=2) > 0  # the object (board and background render the same)
            diffs.append(np.abs(a - b)[changed].mean())
        errors[name] = float(np.mean(diffs))
    assert errors["baked"] < 0.5 * errors["flat"], errors


def test_board_print_mask_marks_the_visible_board_and_never_the_can(cola_stereo):
    import cv2

    from graspkit.charuco import BoardConfig
    from reconstruct.dense import project_points
    from reconstruct.hull import board_print_mask

    photos, K, poses, _stereo, _mesh = cola_stereo
    board = BoardConfig.load(photos / "board.json")
    can = assets.watertight_mesh("cola")
    for name in sorted(poses)[::8]:
        image = cv2.cvtColor(cv2.imread(str(photos / "images" / name)), cv2.COLOR_BGR2RGB)
        shows = board_print_mask(image, K, np.zeros(5), poses[name], board)
        # The can is convex: its image is the convex hull of its projected vertices (less its blurred rim).
        uv = project_points(can.vertices, K, np.zeros(5), poses[name])
        can_px = np.zeros(shows.shape, np.uint8)
        cv2.fillConvexPoly(can_px, cv2.convexHull(np.round(uv).astype(np.int32)), 1)
        can_px = cv2.erode(can_px, np.ones((3, 3), np.uint8)) > 0
        assert (shows & can_px).sum() <= 0.0005 * can_px.sum()  # 0-2 of ~15,000 pixels here
        # The board's edges and markers show (0.7-3.8% of a photo here; plain squares never do).
        assert shows.mean() > 0.005
        # Against a camera 1 cm off, the print no longer lines up.
        moved = poses[name].copy()
        moved[:3, 3] += [0.01, 0.0, 0.0]
        assert board_print_mask(image, K, np.zeros(5), moved, board).mean() < 0.2 * shows.mean()


def test_object_part_joins_the_pieces_of_one_object_and_drops_what_stands_apart():
    import trimesh

    from reconstruct.clean import CleanConfig, object_part

    def sphere(centre, radius, subdivisions):
        return trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius).apply_translation(centre)

    body = sphere([0, 0, 0.05], 0.03, 4)  # 5,120 faces
    lid = sphere([0, 0, 0.0835], 0.003, 3)  # 1,280 faces, 0.5 mm above the body: split off by a stereo gap
    speck = sphere([0.0, 0.031, 0.05], 0.0005, 1)  # 80 faces, touching: too small to count
    far = sphere([0.1, 0, 0.05], 0.01, 3)  # 1,280 faces, 6 cm away: something else on the board
    part = object_part(trimesh.util.concatenate([body, lid, speck, far]), CleanConfig(min_faces=200))
    assert len(part.faces) == len(body.faces) + len(lid.faces)
    assert part.bounds[1, 2] == pytest.approx(0.0865)
    assert part.bounds[1, 0] < 0.031


def test_multi_view_agreement_drops_a_map_matched_off_and_keeps_what_the_others_confirm(cola_stereo):
    """A repeating print lets SGBM match one period off in one pair: such depths have no other map that sees
    the same point, so the agreement check drops them, keeps the board and makes the rest more precise."""
    import dataclasses

    import trimesh

    from reconstruct.dense import DenseConfig, StereoDepth, agreeing

    _photos, _K, _poses, stereo, _mesh = cola_stereo
    cfg = DenseConfig(baseline=(0.05, 0.20), block=3, agree_maps=2)

    def object_pixels(s):
        pw = s.world_points()
        return (pw[:, 2] > cfg.min_height) & (np.hypot(pw[:, 0], pw[:, 1]) < cfg.radius)

    wrong = stereo[0]
    v, u = np.nonzero(wrong.depth > 0)
    on = object_pixels(wrong)
    depth = wrong.depth.copy()
    depth[v[on], u[on]] *= 1.04  # 2-3 cm behind the can: what a one-period mismatch does
    maps = [dataclasses.replace(wrong, depth=depth), *stereo[1:]]
    kept = agreeing(maps, cfg)
    assert len(kept) == len(maps)
    # The wrong map keeps next to none of its depths that lie off the can (a shifted depth near the can's
    # outline slides along its side and stays on it), and every board depth.
    ref = trimesh.proximity.ProximityQuery(assets.watertight_mesh("cola"))
    shifted = maps[0].world_points()[on]
    # (Shifted below the board, a point agrees with the board's depth in the other maps: fusion drops it.)
    off = (ref.on_surface(shifted)[1] > 0.005) & (shifted[:, 2] > 0.005)
    assert off.mean() > 0.5
    still = kept[0].depth[v[on], u[on]] > 0
    assert still[off].mean() < 0.02
    assert still.mean() < 0.2
    assert np.array_equal(kept[0].depth[v[~on], u[~on]], depth[v[~on], u[~on]])
    # The right maps keep most of theirs, and what they keep lies on the can more often than before.

    def points(ss):
        return np.concatenate([s.world_points()[object_pixels(s)] for s in ss])

    before, after = points(stereo[1:]), points(kept[1:])
    assert len(after) > 0.5 * len(before)
    rng = np.random.default_rng(0)
    near = [(ref.on_surface(p[rng.choice(len(p), 20_000, replace=False)])[1] < 0.002).mean() for p in (before, after)]
    assert near[1] > near[0]
    assert isinstance(kept[1], StereoDepth)
    assert kept[1].depth.dtype == stereo[1].depth.dtype
    # The run checks its finished mesh against the surface fused from the confirmed depths
    # (reconstruct.pipeline._carve): the true can lies far closer to that one than to the one of every depth.
    from reconstruct.clean import CleanConfig, object_part
    from reconstruct.dense import fuse
    from reconstruct.evaluate import stereo_agreement

    off = [
        stereo_agreement(np.asarray(object_part(fuse(m, cfg), CleanConfig()).vertices), assets.watertight_mesh("cola"))[
            "stereo_off_surface"
        ]
        for m in (maps, kept)
    ]
    assert off[1] < 0.5 * off[0], off


def test_a_depth_no_other_map_can_check_is_kept_or_dropped_as_asked(cola_stereo):
    """``keep_unchecked``: a map whose object no other map saw keeps its object depths by default, and drops
    them when every depth must be confirmed; its board depths stay either way."""
    import dataclasses

    from reconstruct.dense import DenseConfig, agreeing, object_region

    _photos, _K, _poses, stereo, _mesh = cola_stereo
    first = stereo[0]
    blind = []  # the other maps with no object depth: nothing can check the first map's object
    for s in stereo[1:4]:
        depth = s.depth.copy()
        v, u = np.nonzero(depth > 0)
        on = object_region(s.world_points(), DenseConfig())
        depth[v[on], u[on]] = 0
        blind.append(dataclasses.replace(s, depth=depth))
    v, u = np.nonzero(first.depth > 0)
    on = object_region(first.world_points(), DenseConfig())
    assert on.sum() > 1000
    assert (~on).sum() > 1000
    kept = {}
    for keep in (True, False):
        out = agreeing([first, *blind], DenseConfig(agree_maps=1, keep_unchecked=keep))[0]
        kept[keep] = (out.depth[v[on], u[on]] > 0).mean()
        assert np.array_equal(out.depth[v[~on], u[~on]], first.depth[v[~on], u[~on]])  # the board's
    # (Either way, a few at the object's foot land on a board depth of another map: dropped, or kept as agreeing.)
    assert kept[True] > 0.9, kept
    assert kept[False] < 0.01, kept


def test_local_contrast_is_blind_to_a_gain_and_offset_between_two_photos_of_a_texture():
    """DenseConfig.contrast_sigma (an option, off by default): the same texture at another exposure gives the
    same SGBM input, where the raw grey levels differ by a third."""
    import cv2

    from reconstruct.dense import local_contrast

    rng = np.random.default_rng(0)
    texture = cv2.GaussianBlur(rng.normal(120, 30, (120, 160)).astype(np.float32), (0, 0), 1.0)
    brighter = np.clip(texture * 1.3 + 5, 0, 255).astype(np.uint8)
    texture = np.clip(texture, 0, 255).astype(np.uint8)
    raw = np.abs(texture.astype(int) - brighter).mean()
    normalised = np.abs(local_contrast(texture, 15, 4).astype(int) - local_contrast(brighter, 15, 4)).mean()
    assert raw > 30
    assert normalised < 2.5
    plain = np.full((120, 160), 90, np.uint8)  # plain paint stays plain: no texture made of nothing
    assert np.ptp(local_contrast(plain, 15, 4)) <= 1


def test_dense_changes_from_the_command_line_are_typed_and_a_wrong_one_is_one_line():
    from graspkit.errors import UserError
    from reconstruct.dense import DenseConfig, with_changes

    cfg = with_changes(DenseConfig(pair_gain=True), "pair_gain=false,contrast_sigma=15,agree_maps=2")
    assert (cfg.pair_gain, cfg.contrast_sigma, cfg.agree_maps) == (False, 15.0, 2)  # "false" is not truthy
    for bad, says in (("nope=1", "DenseConfig field"), ("pair_gain=maybe", "true or false"), ("block=x", "number")):
        with pytest.raises(UserError, match=says):
            with_changes(DenseConfig(), bad)
