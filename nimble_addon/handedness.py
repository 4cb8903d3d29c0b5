"""Left hands: the mirror image of the right-hand model across its sagittal plane.

The model frame has the fingers along +x, the palm normal along -y and the thumb towards -z,
so the sagittal plane of the hand (the plane through the middle ray, splitting the radial from
the ulnar side) is the x-y plane and the mirror is z -> -z. Mirroring flips orientation, so the
faces are re-wound (two indices swapped) to keep their normals outward.

θ keeps its anatomical meaning on a left hand: the right hand is posed with θ and the result is
mirrored, so flexion stays flexion and abduction towards the thumb stays towards the thumb.
The UV layout and the texture maps are shared by both sides (with re-wound faces the
tangent-space normal map still decodes to the mirrored normal). A translation is added after
the mirror: it places the left hand, it is not mirrored.
"""

from dataclasses import replace

import numpy as np

from .constants import BONE_NAMES, MODEL_TO_BLENDER_ROTATION
from .parameters import parameter_batch

SIDES = ("right", "left")

#: The mirror (3, 3) taking the right hand to the left hand, in model coordinates.
MIRROR = np.diag([1.0, 1.0, -1.0])
MIRROR.setflags(write=False)


def check_side(side):
    """'right' | 'left' (any case; Blender's 'RIGHT'/'LEFT' too) -> 'right' | 'left'."""
    s = side.lower() if isinstance(side, str) else side
    if s not in SIDES:
        raise ValueError(f"side: expected 'right' or 'left', got {side!r}")
    return s


def mirror_points(points):
    """(..., 3) model points -> their mirror images (a new array of the same float dtype)."""
    p = np.array(points)
    if not np.issubdtype(p.dtype, np.floating):
        p = p.astype(np.float64)
    p[..., 2] = -p[..., 2]
    return p


def mirror_rotations(rotations):
    """(..., 3, 3) rotations of the right hand -> the left hand's: M R M."""
    return MIRROR @ np.asarray(rotations) @ MIRROR


def mirror_transforms(transforms):
    """(..., 4, 4) rigid transforms of the right hand -> the left hand's (M T M)."""
    m = np.eye(4)
    m[:3, :3] = MIRROR
    return m @ np.asarray(transforms) @ m


def rewind_faces(faces):
    """(F, 3) triangles -> the same triangles with the opposite orientation."""
    f = np.asarray(faces)
    return f[:, [0, 2, 1]].copy()


def faces(model, tissue, side="right"):
    """One tissue's faces for a side: the model's faces, re-wound for a left hand."""
    f = model.faces(tissue)
    return rewind_faces(f) if check_side(side) == "left" else f


def mirror_output(out, translation=None):
    """A right hand's ForwardOutput (without translation) -> the left hand's, with
    ``translation`` (B, 3) or None added after the mirror."""
    dtype = out.vertices.dtype
    t = (np.zeros((1, 1, 3), dtype) if translation is None
         else np.asarray(translation).astype(dtype)[:, None])
    verts = mirror_points(out.vertices) + t
    nb, nm = out.bone_v.shape[1], out.muscle_v.shape[1]
    fields = dict(
        vertices=verts,
        bone_v=verts[:, :nb],
        muscle_v=verts[:, nb:nb + nm],
        skin_v=verts[:, nb + nm:],
        joints=mirror_points(out.joints) + t,
        rest_joints=mirror_points(out.rest_joints),
        side="left",
    )
    if getattr(out, "mano_v", None) is not None:
        fields["mano_v"] = mirror_points(out.mano_v) + t
    return replace(out, **fields)


def forward_side(model, side, mano=False, translation=None, **inputs):
    """``model.forward`` for either side; see ``NimbleModel.forward``."""
    side = check_side(side)
    if side == "right":
        raise ValueError("forward_side: the right hand is model.forward itself")
    trans = parameter_batch("translation", translation, 3)
    # zeros (not None) keep the right hand's batch broadcasting and checks; x + 0 is exact
    out = model.forward(translation=None if trans is None else np.zeros_like(trans), mano=mano,
                        **inputs)
    return mirror_output(out, trans)


# --------------------------------------------------------------------------- Blender frame
#: The model's sagittal mirror in Blender coordinates: C diag(1, 1, -1) C^T.
MIRROR_BLENDER = np.diag([1.0, -1.0, 1.0])
LEFT_SUFFIX = ".L"


def axes_for(side):
    """(3, 3) model -> Blender rotation (or reflection) for a side."""
    return (MIRROR_BLENDER @ MODEL_TO_BLENDER_ROTATION if check_side(side) == "left"
            else MODEL_TO_BLENDER_ROTATION)


def names_for(side):
    """The 20 bone (and vertex group) names of a side."""
    if check_side(side) == "left":
        return tuple(n + LEFT_SUFFIX for n in BONE_NAMES)
    return BONE_NAMES


def mirror_blender(points, side):
    """Blender-frame points/vectors (..., 3) of the right hand -> the side's."""
    p = np.asarray(points, dtype=np.float64)
    return p @ MIRROR_BLENDER if check_side(side) == "left" else p
