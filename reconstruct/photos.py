"""Photos as a phone or camera writes them -> one consistent set for SfM, the board and every later stage.

- **Orientation**: pixels as stored (the camera sensor's), never the EXIF orientation tag, which OpenCV
  applies and COLMAP does not (the copies carry no tag, so every stage sees the same pixels); a photo
  stored turned a quarter (as editing apps save a portrait photo) is turned back to the set's orientation,
  since SfM fits one camera to all photos.
- **Size**: photos larger than ``max_side`` on their long side are downsized (area interpolation), all by
  the same factor: SfM and stereo need ~1000-2000 px, and 4000x3000 photos cost minutes for nothing.
- **Focal length**: EXIF ``FocalLengthIn35mmFilm`` gives the focal length in pixels (f35 / 36 mm x the long
  side), SfM's starting value instead of COLMAP's guess.

Nothing is written when the photos need no change (no turn, no downsizing, no orientation tag); otherwise the prepared copies (same names, JPEG stays
JPEG at quality 95, PNG stays PNG) go to a scratch folder that the later stages read instead.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from graspkit.errors import UserError
from graspkit.files import imread, imwrite

MAX_SIDE = 1600  # px, the long side SfM and stereo get at most
_EXIF_IFD, _F35, _ORIENTATION = 0x8769, 0xA405, 0x0112


@dataclass(frozen=True)
class Prepared:
    """The photo folder the later stages read, what was done to get it, and SfM's focal prior."""

    folder: Path
    size: tuple[int, int]  # (width, height) of every photo
    focal_px: float | None  # from EXIF, at the prepared size; None: none of the photos say
    turned: tuple[str, ...] = ()  # photos turned a quarter to the set's orientation
    scale: float = 1.0  # the downsizing factor (1: none)
    notes: list[str] = field(default_factory=list)


def unreadable_photo(path: Path) -> UserError:
    """The one-line error for a photo that cannot be read."""
    return UserError(f"cannot read the photo {path} (corrupt or not an image); remove or replace it")


def read_photo(path: Path, flags: int = cv2.IMREAD_COLOR) -> np.ndarray:
    """A photo's pixels (BGR) during a run. The run checked every photo when it began, so one that cannot be
    read now was moved, deleted or rewritten since: a one-line error, not a crash or a silently smaller set."""
    then = "it was readable when the run began; leave the photo folder alone until the run ends, then run again"
    return imread(path, flags, "photo", missing=f"is gone: {then}", broken=f"cannot be read: {then}")


def _stored_pixels(path: Path) -> np.ndarray | None:
    """The photo's pixels as stored (the EXIF orientation tag ignored), BGR."""
    return cv2.imread(str(path), cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION)


def _header(path: Path) -> tuple[tuple[int, int], float | None, bool]:
    """From the file's header alone (no pixels decoded): ((width, height) as stored, EXIF
    FocalLengthIn35mmFilm in mm or None, whether an orientation tag asks readers to turn it)."""
    from PIL import Image

    try:
        with Image.open(path) as img:
            size = img.size
            exif = img.getexif()
    except (OSError, ValueError):
        raise unreadable_photo(path) from None
    try:
        value, tagged = exif.get_ifd(_EXIF_IFD).get(_F35), exif.get(_ORIENTATION, 1) not in (1, None)
    except (OSError, ValueError, AttributeError):
        return size, None, False
    return size, _focal(value), tagged


def _focal(value) -> float | None:
    try:
        value = float(value)
    except (TypeError, ValueError):
        return None
    return value if 8.0 <= value <= 800.0 else None  # a 35 mm equivalent from fisheye to long tele


def prepare_photos(images: Path, names: list[str], scratch: Path, max_side: int = MAX_SIDE) -> Prepared:
    """See the module docstring. ``names``: the photos of ``images`` to use (checked readable already)."""
    images = Path(images)
    headers = {n: _header(images / n) for n in names}
    shapes = {n: size for n, (size, _, _) in headers.items()}
    landscape = Counter(w >= h for w, h in shapes.values())
    wide = landscape[True] >= landscape[False]  # the set's orientation: most photos'
    turned = tuple(n for n, (w, h) in shapes.items() if (w > h) != wide and w != h)
    sizes = Counter((max(w, h), min(w, h)) if wide else (min(w, h), max(w, h)) for w, h in shapes.values())
    if len(sizes) > 1:
        listed = ", ".join(f"{w}x{h} ({c})" for (w, h), c in sizes.most_common())
        raise UserError(
            f"the photos in {images} come in several sizes ({listed}); take them all with one camera and zoom"
        )
    (w, h), _ = sizes.most_common(1)[0]
    scale = min(1.0, max_side / max(w, h))
    size = (round(w * scale), round(h * scale))
    f35 = [f for _, f, _ in headers.values() if f is not None]
    tagged = sum(t for _, _, t in headers.values())  # readers disagree on these (OpenCV turns them, COLMAP not)
    focal = float(np.median(f35)) / 36.0 * max(size) if f35 else None
    notes = []
    if turned:
        notes.append(f"{len(turned)} photo(s) stored a quarter turn from the others, turned back: {', '.join(turned)}")
    if scale < 1.0:
        notes.append(f"photos downsized from {w}x{h} to {size[0]}x{size[1]} px")
    if focal is not None:
        notes.append(f"focal length from EXIF: {np.median(f35):g} mm (35 mm equivalent) = {focal:.0f} px")
    if tagged:
        notes.append(f"{tagged} photo(s) with an EXIF orientation tag: used as stored, the tag dropped")
    if not turned and scale == 1.0 and not tagged:
        return Prepared(images, size, focal, (), 1.0, notes)
    scratch.mkdir(parents=True, exist_ok=True)
    for n in names:
        img = _stored_pixels(images / n)
        if img is None:  # a header PIL reads over pixels OpenCV cannot decode
            raise unreadable_photo(images / n)
        if n in turned:
            img = cv2.rotate(img, cv2.ROTATE_90_CLOCKWISE)  # either quarter turn: the same camera, turned 180 deg
        if scale < 1.0:
            img = cv2.resize(img, size, interpolation=cv2.INTER_AREA)
        params = [cv2.IMWRITE_JPEG_QUALITY, 95] if Path(n).suffix.lower() in (".jpg", ".jpeg") else []
        imwrite(scratch / n, img, params)
    return Prepared(scratch, size, focal, turned, scale, notes)
