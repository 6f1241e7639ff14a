"""The compiled core (_moddm) and the skeleton it defines; nothing here re-implements it."""
import glob
import os
import sys

import numpy as np

_HERE = os.path.dirname(os.path.abspath(__file__))
# The extension package carries the skeleton presets and phrase tables in data/ (scripts/build_extension.sh); from
# the source tree the module finds native/data by itself.
if os.path.isdir(os.path.join(_HERE, "data")):
    os.environ.setdefault("MODDM_DATA_DIR", os.path.join(_HERE, "data"))
    os.environ.setdefault("MODDM_PHRASES_DIR", os.path.join(_HERE, "data", "phrases"))

# What the module links that a Blender install lacks: Debian's LibTorch (its package pulls in the rest).
LIBTORCH_PACKAGE = "libtorch1.13"


class ModdmError(RuntimeError):
    """Bad input or a missing piece, explained to the user (the operators report it, batch prints it)."""


def _import_problem(error):
    """What to do about an ImportError of _moddm, in words."""
    text = str(error)
    if "libtorch" in text or "libc10" in text:
        return (f"moddm needs LibTorch, which is not installed ({text}). On Debian 12 (x86-64) run "
                f"`sudo apt-get install {LIBTORCH_PACKAGE}` (add libopenblas0-pthread: generation is about 20x "
                "faster with it) and restart Blender.")
    python = f"{sys.version_info.major}.{sys.version_info.minor}"
    built = sorted(os.path.basename(path) for path in glob.glob(os.path.join(_HERE, "_moddm*.so")))
    if not any(f"cpython-{python.replace('.', '')}-" in name for name in built):
        return (f"The compiled module _moddm is not built for this Blender's Python {python} (found: "
                f"{', '.join(built) or 'none'}). Build it with scripts/build.sh, which makes it for CPython 3.11 "
                "(Blender 3.4-5.0) and 3.13 (Blender 5.1 and later), then reinstall the add-on.")
    return (f"The compiled module _moddm could not be loaded ({text}). Build it with "
            "`cmake --build <build dir> --target _moddm` (it is placed in addon/moddm/), "
            "then reinstall with scripts/install_addon.sh.")


def module():
    try:
        from . import _moddm
    except ImportError as error:
        raise ModdmError(_import_problem(error)) from None
    return _moddm


def load_problem():
    """None when the compiled module loads, else what to do about it."""
    try:
        module()
    except ModdmError as error:
        return str(error)
    return None


def require(name):
    """A native function or constant by name, or a ModdmError naming what is missing."""
    m = module()
    if not hasattr(m, name):
        raise ModdmError(f"The compiled module _moddm has no '{name}'; rebuild it from a newer source tree.")
    return getattr(m, name)


# HumanML3D is Y-up facing +Z, Blender Z-up facing -Y: (x, y, z) -> (x, -z, y). A proper rotation.
H3D_TO_BLENDER = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def to_blender(points):
    return np.asarray(points, dtype=np.float64) @ H3D_TO_BLENDER.T


def to_h3d(points):
    return np.asarray(points, dtype=np.float64) @ H3D_TO_BLENDER


class Skeleton:
    """The reference skeleton as the native module defines it (names, parents, rest pose in metres)."""

    def __init__(self):
        self.joint_names = list(require("JOINT_NAMES"))
        self.parents = [int(p) for p in require("PARENTS")]
        self.rest_positions = np.asarray(require("REFERENCE_REST_POSITIONS"), dtype=np.float64)
        self.fps = int(require("FPS"))
        self.count = len(self.joint_names)

    def children(self, joint):
        return [j for j, p in enumerate(self.parents) if p == joint]

    def primary_child(self, joint):
        """The child a joint's bone points at: the only one, or where it branches (pelvis, chest) the upper."""
        children = self.children(joint)
        return max(children, key=lambda c: self.rest_positions[c, 1]) if children else None

    def carried_bone(self, joint):
        """The solver's bone (indexed by child joint) whose rotation a joint-rotation rig gives `joint`: the
        bone leaving it, for chain ends the bone arriving at it, for the pelvis its own orientation (hip line
        and spine, which keeps the hips on a rig whose pelvis geometry differs from the data's)."""
        child = self.primary_child(joint)
        return joint if child is None or self.parents[joint] < 0 else child


def feature_slice(name):
    begin, end = require("FEATURE_LAYOUT")[name]
    return slice(int(begin), int(end))


def pin_feet(joints, contacts):
    """The native foot cleanup: joints (T, 22, 3) with planted feet held where they landed (contacts (T, 4)
    L_ankle, L_foot, R_ankle, R_foot), knees re-solved by two-bone IK."""
    try:
        return np.asarray(require("pin_feet")(np.ascontiguousarray(joints, dtype=np.float64),
                                              np.ascontiguousarray(contacts, dtype=np.float64)))
    except (RuntimeError, ValueError) as error:
        raise ModdmError(f"foot cleanup failed: {error}") from None


def features_to_joints(features):
    features = np.ascontiguousarray(features, dtype=np.float32)
    dim = int(require("FEATURE_DIM"))
    if features.ndim != 2 or features.shape[1] != dim or features.shape[0] < 1:
        raise ModdmError(f"motion features must have shape (frames, {dim}), got {features.shape}")
    return np.asarray(require("features_to_joints")(features), dtype=np.float64)
