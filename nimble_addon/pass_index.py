"""The pass indices of a render, in one place: what the Blender side writes on objects and
materials and what the dataset readers decode from the index passes (numpy only).

- Object pass index (the ``tissue_index`` pass, Cycles' Object Index): hand k's tissue objects
  carry ``HAND_STRIDE * k + TISSUE_INDEX[tissue]``; occluders carry ``OCCLUDER_INDEX``, below
  the stride, so every index says which hand and which tissue a pixel shows.
- Material pass index (the ``bone_index`` pass, Material Index): bone part p has ``p + 1``
  (1..20), muscle group g ``MUSCLE_BASE + g + 1`` (101..107), the skin ``SKIN_MATERIAL`` and
  the forearm ``FOREARM_MATERIAL`` (so a skin mask leaves the forearm out).
"""

import numpy as np

from .constants import MUSCLE_GROUP_NAMES, TISSUES_OUTSIDE_IN

#: Object pass index of each tissue of hand 0.
TISSUE_INDEX = {**{t: i + 1 for i, t in enumerate(TISSUES_OUTSIDE_IN)}, "forearm": 4}
#: Hand k's objects have index HAND_STRIDE * k + their tissue's.
HAND_STRIDE = 10
#: Object pass index of the occluders (below the stride, beside the tissues).
OCCLUDER_INDEX = 9

#: Material pass indices.
SKIN_MATERIAL = 200
FOREARM_MATERIAL = 210
MUSCLE_BASE = 100
BONE_PARTS = 20


def hand_object_indices(hand):
    """{tissue: object pass index} of the three tissues of hand ``hand``."""
    return {t: object_index(hand, t) for t in TISSUES_OUTSIDE_IN}


def object_index(hand, tissue):
    """Object pass index of ``tissue`` ("skin", "muscle", "bone", "forearm") of hand ``hand``."""
    return HAND_STRIDE * int(hand) + TISSUE_INDEX[tissue]


def bone_material_index(part):
    """Material pass index of bone part ``part`` (0..19)."""
    return int(part) + 1


def muscle_material_index(group):
    """Material pass index of muscle group ``group`` (0..6)."""
    return MUSCLE_BASE + int(group) + 1


def skin_mask(index):
    """(H, W) bool: the pixels of an Object Index image (H, W) that show any hand's skin."""
    index = np.asarray(index)
    return (index > 0) & (index % HAND_STRIDE == TISSUE_INDEX["skin"])


def skin_material_mask(index):
    """(H, W) uint32: 1 where a Material Index image (H, W) shows the skin, else 0."""
    return (np.asarray(index) == SKIN_MATERIAL).astype(np.uint32)


def muscle_group_mask(index):
    """(H, W) uint32: muscle group + 1 (1..7) of a Material Index image (H, W) of the muscles
    alone, 0 elsewhere."""
    index = np.asarray(index)
    return np.where(index > MUSCLE_BASE, index - MUSCLE_BASE, 0).astype(np.uint32)


def bone_part_mask(index):
    """(H, W) uint32: bone part + 1 (1..20) of a Material Index image (H, W) of the bones
    alone, 0 elsewhere."""
    index = np.asarray(index)
    return np.where((index >= 1) & (index <= BONE_PARTS), index, 0).astype(np.uint32)


def describe(with_forearm):
    """The ``passes`` entries of a sample's annotation that document these indices."""
    tissues = dict(TISSUE_INDEX) if with_forearm else hand_object_indices(0)
    muscles = f"{MUSCLE_BASE + 1}..{MUSCLE_BASE + len(MUSCLE_GROUP_NAMES)}"
    return {
        "tissue_index": tissues,
        "tissue_index_per_hand": f"{HAND_STRIDE} * hand index + tissue index",
        "occluder_index": OCCLUDER_INDEX,
        "bone_index": f"material pass index: bone part + 1 (1..{BONE_PARTS}); muscle group "
                      f"{muscles}; skin {SKIN_MATERIAL}; forearm {FOREARM_MATERIAL}",
    }
