"""Registration and UI: operators, the Add menu entry, preferences, and the N-panel's draw
code (run against a recording layout, headless)."""

import pytest

from blender_helpers import addon, addon_zip, clear_scene, requires_bpy, rig, toy_packaged_file  # noqa: F401

pytestmark = requires_bpy


class RecordingLayout:
    """Stands in for bpy.types.UILayout: records prop / operator calls and checks that
    every property exists."""

    def __init__(self, log=None):
        self.log = [] if log is None else log
        self.enabled = True
        self.alert = False

    def _child(self, *a, **k):
        return RecordingLayout(self.log)

    row = column = box = split = grid_flow = column_flow = _child

    def prop(self, data, name, **kw):
        assert hasattr(data, name), name
        self.log.append(("prop", name, kw.get("text")))

    def operator(self, idname, **kw):
        import bpy

        mod, _, fn = idname.partition(".")
        assert hasattr(getattr(bpy.ops, mod), fn), idname
        self.log.append(("operator", idname, kw.get("text")))

        class Props:
            pass

        return Props()

    def label(self, **kw):
        self.log.append(("label", kw.get("text")))

    def separator(self, **kw):
        pass


def test_registered(addon):
    import bpy

    for op in ("add_hand", "add_hand_from_files", "apply_pose", "randomize", "reset",
               "keyframe_pose", "animate_presets", "bake_slerp", "pose_from_sliders"):
        assert hasattr(bpy.ops.nimble, op)
        rna = getattr(bpy.ops.nimble, op).get_rna_type()
        assert rna.description, op  # a tooltip
        assert {"REGISTER", "UNDO"} <= set(getattr(bpy.ops.nimble, op).bl_options)
    assert hasattr(bpy.types.Object, "nimble")
    assert addon.__name__ in bpy.context.preferences.addons
    prefs = bpy.context.preferences.addons[addon.__name__].preferences
    assert hasattr(prefs, "default_model_path")
    # the Add menu entry
    draw_funcs = bpy.types.VIEW3D_MT_add._dyn_ui_initialize()
    assert any(getattr(f, "__name__", "") == "_menu_add" for f in draw_funcs)
    panels = [c for c in bpy.types.Panel.__subclasses__()
              if getattr(c, "bl_category", "") == "NIMBLE"]
    assert {p.bl_label for p in panels} >= {"Model", "Pose", "Shape", "Appearance", "Animation"}


def test_panels_draw(addon, toy_packaged_file):
    import bpy

    clear_scene()
    assert bpy.ops.nimble.add_hand(model_path=str(toy_packaged_file)) == {"FINISHED"}
    panels = [c for c in bpy.types.Panel.__subclasses__()
              if getattr(c, "bl_category", "") == "NIMBLE"]
    from nimble_addon.pose_controls import CONTROLS

    def draw_all():
        log = []
        for cls in panels:
            if hasattr(cls, "poll"):
                assert cls.poll(bpy.context)
            cls.draw(type("P", (), {"layout": RecordingLayout(log)})(), bpy.context)
        return log

    arm = bpy.context.view_layer.objects.active
    hidden = draw_all()
    assert not any(e[0] == "prop" and e[1] == "theta" for e in hidden)  # θ is under Advanced
    drawn = {e[2] for e in hidden if e[0] == "prop" and e[1] == "pose_controls"}
    assert drawn == {c[1] for c in CONTROLS}
    arm.nimble.show_pose_components = True
    labels = [e[2] for e in draw_all() if e[0] == "prop" and e[1] in ("theta", "beta")]
    assert labels and not any("Component" in (t or "") for t in labels)
    log = []
    for cls in panels:
        if hasattr(cls, "poll"):
            assert cls.poll(bpy.context)
        layout = RecordingLayout(log)
        cls.draw(type("P", (), {"layout": layout})(), bpy.context)
    ops = {e[1] for e in log if e[0] == "operator"}
    assert {"nimble.add_hand", "nimble.apply_pose", "nimble.keyframe_pose",
            "nimble.randomize", "nimble.reset", "nimble.animate_presets"} <= ops
    props = [e for e in log if e[0] == "prop"]
    assert sum(1 for e in props if e[1] == "theta") == 30
    assert sum(1 for e in props if e[1] == "beta") == 20
    assert sum(1 for e in props if e[1] == "alpha") == 10
    assert any(e[1] == "semantic" and "mm" in (e[2] or "") for e in props)
    # the library's poses are offered by name
    assert any(e[0] == "operator" and e[1] == "nimble.apply_pose" and e[2] == "Fist" for e in log)
    clear_scene()


def test_get_model_cache_and_preference_fallback(addon, toy_packaged_file, monkeypatch, tmp_path):
    import importlib

    import bpy

    nimble_addon = importlib.import_module(addon.__name__ + ".nimble_addon")  # the add-on's copy
    models = rig(addon, "models")
    m1 = models.get_model(str(toy_packaged_file))
    assert models.get_model(str(toy_packaged_file)) is m1  # cached per resolved path
    assert isinstance(m1, type(m1)) and m1.n_vertices > 0
    monkeypatch.setattr(models, "PACKAGED_MODEL_PATH", tmp_path / "missing.npz")
    prefs = bpy.context.preferences.addons[addon.__name__].preferences
    old = prefs.default_model_path
    try:
        prefs.default_model_path = ""
        with pytest.raises(nimble_addon.ModelNotFoundError, match="preferences"):
            models.get_model("")
        prefs.default_model_path = str(toy_packaged_file)
        assert models.get_model("") is m1  # falls back to the preference's default
        assert models.stored_path("") == str(toy_packaged_file.resolve())
    finally:
        prefs.default_model_path = old
