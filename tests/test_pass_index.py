"""The render's pass indices (``nimble_addon.pass_index``): what the Blender side writes on
objects and materials decodes back to the same hand, tissue, bone part and muscle group."""

import numpy as np

from nimble_addon import pass_index as P
from nimble_addon.constants import MUSCLE_GROUP_NAMES


def test_object_indices_are_distinct_and_name_hand_and_tissue():
    indices = {(k, t): P.object_index(k, t) for k in range(4) for t in P.TISSUE_INDEX}
    values = list(indices.values()) + [P.OCCLUDER_INDEX]
    assert len(set(values)) == len(values) and min(values) > 0
    for (k, t), i in indices.items():
        assert i // P.HAND_STRIDE == k
    assert P.hand_object_indices(2) == {t: P.object_index(2, t) for t in ("skin", "muscle", "bone")}


def test_skin_mask_finds_every_hands_skin_only():
    skins = [P.object_index(k, "skin") for k in range(3)]
    others = [P.object_index(k, t) for k in range(3) for t in ("muscle", "bone", "forearm")]
    image = np.array([skins + others + [P.OCCLUDER_INDEX, 0]])
    mask = P.skin_mask(image)
    assert mask.shape == image.shape
    assert mask[0].tolist() == [True] * len(skins) + [False] * (len(others) + 2)


def test_material_masks_decode_parts_and_groups():
    parts = [P.bone_material_index(p) for p in range(P.BONE_PARTS)]
    groups = [P.muscle_material_index(g) for g in range(len(MUSCLE_GROUP_NAMES))]
    assert len(set(parts + groups + [P.SKIN_MATERIAL, P.FOREARM_MATERIAL])) == \
        len(parts) + len(groups) + 2
    assert P.bone_part_mask(np.array([parts + [0]])).tolist() == \
        [list(range(1, P.BONE_PARTS + 1)) + [0]]
    assert P.muscle_group_mask(np.array([groups + [0]])).tolist() == \
        [list(range(1, len(groups) + 1)) + [0]]
    skin = P.skin_material_mask(np.array([[P.SKIN_MATERIAL, P.FOREARM_MATERIAL, 1]]))
    assert skin.dtype == np.uint32 and skin.tolist() == [[1, 0, 0]]


def test_annotation_description_follows_the_indices():
    with_arm, without = P.describe(True), P.describe(False)
    assert with_arm["tissue_index"] == P.TISSUE_INDEX
    assert without["tissue_index"] == P.hand_object_indices(0)
    assert with_arm["occluder_index"] == P.OCCLUDER_INDEX
    assert str(P.SKIN_MATERIAL) in with_arm["bone_index"]
