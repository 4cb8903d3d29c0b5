"""The forearm in Blender (mesh builder, rendering/forearm.py) against the core
(nimble_addon.forearm): geometry after a pose and shape change, its own object and pass
indices, the hand's stump hidden, the material fading from the hand's textures; a toy model
without a wrist loop renders the hand alone."""

import pytest
from render_support import run_blender

from nimble_addon.loading import PACKAGED_MODEL_PATH

CODE = r"""
import numpy as np
from nimble_hand.nimble_addon import forearm as core
from nimble_hand.nimble_addon import MODEL_TO_BLENDER
from nimble_hand.nimble_addon.loading import load_model
from nimble_hand.rendering.scene import HandScene
scene = bpy.context.scene
model = load_model(MODEL)
hand = HandScene(scene, model=model, tissues=("skin",), builder="mesh", forearm_mm=150.0)
r = {"has": hand.forearm is not None}
if hand.forearm is not None:
    rng = np.random.default_rng(3)
    theta, beta = rng.normal(size=30), rng.normal(size=20)
    root = np.array([0.4, -0.3, 0.8])
    hand.set_params(theta=theta, beta=beta, alpha=np.full(10, 0.7), root_rotation=root)
    obj = hand.forearm.obj
    co = np.empty(len(obj.data.vertices) * 3, np.float32)
    obj.data.vertices.foreach_get("co", co)
    out = model.forward(theta=theta, beta=beta, root_rotation=root)
    ref = core.forearm_from_forward(model, hand.forearm.layout, out, beta)[0]
    M = np.asarray(MODEL_TO_BLENDER)
    ref_bl = ref @ M[:3, :3].T + M[:3, 3]
    r["max_err_m"] = float(np.abs(co.reshape(-1, 3) - ref_bl).max())
    skin = hand.meshes["skin"]
    mask = [m for m in skin.modifiers if m.type == "MASK"]
    r["mask"] = bool(mask) and mask[0].invert_vertex_group
    g = skin.vertex_groups["NIMBLE stump"]
    hidden = [v.index for v in skin.data.vertices if any(x.group == g.index for x in v.groups)]
    r["hidden_ok"] = sorted(hidden) == np.nonzero(hand.forearm.layout.hidden)[0].tolist()
    r["object_index"] = obj.pass_index
    r["material_index"] = obj.data.materials[0].pass_index
    r["skin_material_index"] = hand.skin_material.pass_index
    col = np.empty(len(obj.data.vertices) * 4, np.float32)
    obj.data.attributes["nimble_forearm_colour"].data.foreach_get("color", col)
    rgb = col.reshape(-1, 4)[:, :3]
    r["colour_range"] = [float(rgb.min()), float(rgb.max())]
    def image_names(material):
        return sorted(n.image.name for n in material.node_tree.nodes
                      if n.type == "TEX_IMAGE" and n.image)
    r["shared_images"] = image_names(obj.data.materials[0]) == image_names(hand.skin_material)
    hand.set_side("left")
    hand.set_offset([0.1, 0.0, 0.0])
    obj.data.vertices.foreach_get("co", co)
    from nimble_hand.nimble_addon.handedness import forward_side
    out_l = forward_side(model, "left", theta=theta, beta=beta, root_rotation=root)
    ref_l = core.forearm_from_forward(model, hand.forearm.layout, out_l, beta)[0]
    r["left_err_m"] = float(np.abs(co.reshape(-1, 3) - (ref_l @ M[:3, :3].T + M[:3, 3])).max())
    loops = np.empty(len(obj.data.loops), np.int32)
    obj.data.loops.foreach_get("vertex_index", loops)
    left_faces = core.side_faces(hand.forearm.layout, "left")
    r["left_wound"] = loops.reshape(-1, 3).tolist() == left_faces.tolist()
    r["left_location"] = list(obj.location)
    hand.set_view("xray")
    r["hidden_in_xray"] = obj.hide_render and not mask[0].show_render
    hand.set_view("skin")
    r["shown_in_skin"] = (not obj.hide_render) and mask[0].show_render
    hand.remove()
    r["removed"] = not any(o.name.endswith("forearm") for o in bpy.data.objects)
print(json.dumps(r))
"""


@pytest.mark.skipif(not PACKAGED_MODEL_PATH.is_file(), reason="the packaged model is not built")
def test_forearm_object_matches_the_core():
    res, r = run_blender(f"MODEL = {str(PACKAGED_MODEL_PATH)!r}\n" + CODE)
    assert r is not None, res.stderr[-3000:]
    assert r["has"]
    assert r["max_err_m"] < 1e-6  # float32 metres
    assert r["mask"] and r["hidden_ok"]
    assert r["object_index"] == 4
    assert r["material_index"] == 210 and r["skin_material_index"] == 200
    lo, hi = r["colour_range"]
    assert 0.0 < lo < hi < 1.0  # a skin colour, not black or the attribute's default
    assert r["shared_images"]
    assert r["hidden_in_xray"] and r["shown_in_skin"] and r["removed"]
    assert r["left_err_m"] < 1e-6 and r["left_wound"]
    assert r["left_location"] == pytest.approx([0.1, 0.0, 0.0])


def test_toy_model_without_a_wrist_loop_renders_the_hand_alone(toy_official_folder):
    res, r = run_blender(f"MODEL = {str(toy_official_folder)!r}\n" + CODE)
    assert r is not None, res.stderr[-3000:]
    assert r == {"has": False}
