"""reconstruct.photos: photos as phones write them -> one consistent set (issue 19, point 4)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from PIL import Image

from graspkit.errors import UserError
from reconstruct.photos import prepare_photos


def _texture(rng, w=640, h=480) -> np.ndarray:
    return cv2.resize(rng.integers(0, 256, (h // 8, w // 8, 3), dtype=np.uint8), (w, h), interpolation=cv2.INTER_CUBIC)


def _jpeg(path, bgr: np.ndarray, orientation: int | None = None, f35: float | None = None) -> None:
    exif = Image.Exif()
    if orientation is not None:
        exif[0x0112] = orientation
    if f35 is not None:
        exif.get_ifd(0x8769)[0xA405] = f35
    Image.fromarray(bgr[..., ::-1]).save(path, quality=98, exif=exif.tobytes())


def test_photos_that_need_nothing_are_used_where_they_are(tmp_path):
    rng = np.random.default_rng(0)
    for k in range(3):
        cv2.imwrite(str(tmp_path / f"p{k}.png"), _texture(rng))
    prepared = prepare_photos(tmp_path, ["p0.png", "p1.png", "p2.png"], tmp_path / "scratch")
    assert prepared.folder == tmp_path
    assert prepared.size == (640, 480)
    assert prepared.focal_px is None
    assert not (tmp_path / "scratch").exists()


def test_a_mixed_set_comes_out_one_orientation_without_tags(tmp_path):
    """Portrait-stored photos (turned by an editor) and an EXIF-tagged one among landscape photos."""
    rng = np.random.default_rng(1)
    originals = {f"IMG_{k}.jpg": _texture(rng) for k in range(6)}
    for name, img in originals.items():
        if name in ("IMG_1.jpg", "IMG_4.jpg"):  # stored a quarter turn away, no tag
            _jpeg(tmp_path / name, cv2.rotate(img, cv2.ROTATE_90_COUNTERCLOCKWISE))
        elif name == "IMG_2.jpg":  # stored landscape, tagged "turn 90 deg to show": OpenCV turns it, COLMAP not
            _jpeg(tmp_path / name, img, orientation=6)
        else:
            _jpeg(tmp_path / name, img)
    assert cv2.imread(str(tmp_path / "IMG_2.jpg")).shape[:2] == (640, 480)  # OpenCV applies the tag
    prepared = prepare_photos(tmp_path, sorted(originals), tmp_path / "scratch")
    assert prepared.folder == tmp_path / "scratch"
    assert prepared.turned == ("IMG_1.jpg", "IMG_4.jpg")
    assert any("orientation tag" in n for n in prepared.notes)
    for name, img in originals.items():
        out = cv2.imread(str(prepared.folder / name))  # any reader, tag or not: the same pixels
        assert out.shape[:2] == (480, 640), name
        err = min(np.abs(out.astype(int) - ref.astype(int)).mean() for ref in (img, cv2.rotate(img, cv2.ROTATE_180)))
        assert err < 8.0, name  # the photo itself (or the same camera turned half a turn), JPEG aside
        assert np.abs(out.astype(int) - cv2.flip(img, 1).astype(int)).mean() > 4 * err  # and not some other one
        with Image.open(prepared.folder / name) as im:
            assert im.getexif().get(0x0112, 1) == 1


def test_large_photos_are_downsized_and_exif_gives_the_focal_length(tmp_path):
    rng = np.random.default_rng(2)
    names = []
    for k in range(3):
        names.append(f"DSC{k}.jpg")
        _jpeg(tmp_path / names[-1], _texture(rng, 4000, 3000), f35=26.0)
    prepared = prepare_photos(tmp_path, names, tmp_path / "scratch")
    assert prepared.size == (1600, 1200)
    assert prepared.scale == pytest.approx(0.4)
    assert cv2.imread(str(prepared.folder / "DSC0.jpg")).shape[:2] == (1200, 1600)
    assert prepared.focal_px == pytest.approx(26.0 / 36.0 * 1600)


def test_photos_of_several_sizes_are_refused(tmp_path):
    rng = np.random.default_rng(3)
    cv2.imwrite(str(tmp_path / "a.png"), _texture(rng, 640, 480))
    cv2.imwrite(str(tmp_path / "b.png"), _texture(rng, 800, 600))
    with pytest.raises(UserError, match=r"several sizes \(.*640x480 \(1\).*800x600 \(1\)|several sizes"):
        prepare_photos(tmp_path, ["a.png", "b.png"], tmp_path / "scratch")


def test_a_photo_gone_or_broken_during_a_run_is_a_one_line_error(tmp_path):
    """The run checks every photo when it begins; one deleted or rewritten after that is named, with what to
    do, where a step reads it (here the board detection), instead of an AttributeError or a skipped view."""
    from graspkit.charuco import BoardConfig
    from reconstruct.photos import read_photo
    from reconstruct.sfm import detect_board

    rng = np.random.default_rng(3)
    names = [f"p{k}.png" for k in range(3)]
    for n in names:
        cv2.imwrite(str(tmp_path / n), _texture(rng))
    assert read_photo(tmp_path / "p0.png").shape == (480, 640, 3)
    (tmp_path / "p1.png").unlink()
    with pytest.raises(UserError, match=r"p1\.png is gone: it was readable when the run began"):
        detect_board(tmp_path, names, BoardConfig())
    (tmp_path / "p2.png").write_bytes(b"\x89PNG\r\n\x1a\n broken")
    with pytest.raises(UserError, match=r"p2\.png cannot be read"):
        read_photo(tmp_path / "p2.png")
