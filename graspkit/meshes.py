"""Reading meshes from users' files, with one-line errors."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from graspkit.errors import UserError

if TYPE_CHECKING:
    import trimesh


def load_mesh(path: Path, process: bool = True) -> trimesh.Trimesh:
    """One triangle mesh from ``path`` (OBJ, STL, PLY, ...); UserError if unreadable or empty."""
    import trimesh

    try:
        mesh = trimesh.load_mesh(path, process=process)
    except Exception as exc:
        reason = " ".join(str(exc).split())[:200] or type(exc).__name__
        raise UserError(f"cannot read the mesh {path}: {reason}") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise UserError(f"{path} holds no triangle mesh")
    return mesh
