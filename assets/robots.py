"""Robot models from MuJoCo Menagerie, with the fixes they need to grasp in our scenes.

The files come through the ``mujoco-menagerie`` package: it downloads a model at first use, or reads
``$MENAGERIE_ROOT`` (a folder in the Menagerie layout) on offline machines. Nothing here copies the
models into this repository.

Frames: the Robotiq 2F-85's ``base`` body has +z along the approach (from the palm towards the
fingertips) and +y along the closing axis (the right finger sits at +y); its ``pinch`` site lies
0.145 m along +z, between the pads.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from graspkit.errors import UserError

#: Distance from the 2F-85 ``base`` body to its ``pinch`` site, metres (Menagerie's 2f85.xml).
PINCH_OFFSET = 0.145
#: The 2F-85's actuator: 0 = open (85 mm), 255 = closed.
GRIPPER_OPEN, GRIPPER_CLOSED = 0.0, 255.0


# Closed fingertips reach this far beyond the pinch site along the approach, open ones 4.5 mm (measured
# on the Menagerie model); in between it is close to linear in the opening.
_TIP_CLOSED, _TIP_OPEN, _FULL_OPENING = 0.0177, 0.0045, 0.085
_PAD_HALF_WIDTH = 0.011


TABLE_CLEARANCE = 0.002  # metres the fingertips of an executed grasp stay above the table


def clear_of_table(
    pinch: np.ndarray, rot: np.ndarray, width: float, table_z: float, clearance: float = TABLE_CLEARANCE
) -> np.ndarray:
    """The pinch position moved back along the approach (``rot[:, 2]``) just enough that the 2F-85's
    fingertips, closed on an object ``width`` metres wide, stay ``clearance`` above the plane z = table_z.
    All in one frame whose z is up (the world or a robot frame standing on the same floor)."""
    z, y, x = rot[:, 2], rot[:, 1], rot[:, 0]
    tip = _TIP_CLOSED - (_TIP_CLOSED - _TIP_OPEN) * min(width / _FULL_OPENING, 1.0)
    lowest = pinch[2] + tip * z[2] - width / 2 * abs(y[2]) - _PAD_HALF_WIDTH * abs(x[2])
    short = table_z + clearance - lowest
    if short > 0 and z[2] < 0:
        return pinch + short / -z[2] * -z
    return pinch


def menagerie_xml(robot: str, entry: str) -> Path:
    """Path of a Menagerie model file, e.g. ``menagerie_xml("robotiq_2f85", "2f85")``."""
    try:
        import mujoco_menagerie
    except ImportError as e:
        raise UserError("mujoco-menagerie is not installed; pip install 'graspkit[grasp]'") from e
    try:
        return Path(mujoco_menagerie.get(robot).xml(entry))
    except Exception as e:  # the package raises its own errors for downloads, checksums, unknown names
        raise UserError(
            f"cannot get the Menagerie model {robot}/{entry} ({type(e).__name__}: {e}); "
            "connect to the internet once, or point MENAGERIE_ROOT at a local MuJoCo Menagerie copy"
        ) from e


GRIPPER_MODEL = ("robotiq_2f85", "2f85")
ARM_MODEL = ("kinova_gen3", "gen3")


def check_menagerie(*models: tuple[str, str]) -> None:
    """Raise the one-line UserError of :func:`menagerie_xml` now, before any work, where a (robot, entry) of
    ``models`` cannot be had or its file is missing (a scene's trials found out after settling and rendering it)."""
    for robot, entry in models:
        path = menagerie_xml(robot, entry)
        if not path.is_file():
            raise UserError(
                f"the Menagerie model {robot}/{entry} should be at {path}, which is not a file; "
                "point MENAGERIE_ROOT at a complete local MuJoCo Menagerie copy"
            )


def apply_grasp_options(spec: mujoco.MjSpec) -> None:
    """Solver options a scene needs for the 2F-85 to hold objects.

    Attaching a model with MjSpec keeps the parent's <option>, not the child's, so the options of
    Menagerie's 2f85.xml must be set on the scene: elliptic friction cones (pyramidal ones let the
    pads creep) and impratio 10 (stiffer friction than normal forces, so held objects do not slip
    out while they are lifted and shaken).
    """
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = 10.0


def robotiq_2f85() -> mujoco.MjSpec:
    """Menagerie's Robotiq 2F-85 as a spec. Attach ``spec.body("base")`` (not ``base_mount``: that is
    the coupling used on UR/Franka arms, and the Kinova Gen3 has it built in)."""
    return mujoco.MjSpec.from_file(str(menagerie_xml(*GRIPPER_MODEL)))


def kinova_gen3() -> mujoco.MjSpec:
    """Menagerie's Kinova Gen3 (7 DoF) as a spec."""
    return mujoco.MjSpec.from_file(str(menagerie_xml(*ARM_MODEL)))
