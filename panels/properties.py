"""``Object.nimble``: the parameters of a NIMBLE hand, stored on its armature object (saved in
the .blend). The update callbacks call ``rig.params`` (pose, shape, measurements, correctives,
collision) and ``rendering`` (the skin material for α, the cloth for wrinkles)."""

import bpy
from bpy.props import BoolProperty, FloatProperty, FloatVectorProperty, StringProperty

from ..nimble_addon.constants import N_APPEARANCE_PCA, N_POSE_PCA, N_SHAPE_PCA
from ..nimble_addon.pose_controls import N_CONTROLS, VALUE_MAX, VALUE_MIN
from ..rendering import forearm as forearm_looks
from ..rendering import material as skin_material
from ..rendering import wrinkles
from ..rig import appearance_controls, forearm, ik, params
from ..rig.appearance_controls import sync_from_alpha
from ..rig.util import tag_hand


def _pose(self, context):
    params.on_pose_changed(self.id_data)


def _shape(self, context):
    params.on_shape_changed(self.id_data)


def _alpha(self, context):
    arm = self.id_data
    if self.suppress_updates:
        return
    try:
        skin_material.on_alpha_changed(arm)
        forearm_looks.update_rig_forearm_colour(arm)
    except Exception as exc:  # noqa: BLE001 - an update callback must not raise
        print(f"NIMBLE: {arm.name}: could not update the skin material: {exc}")
    sync_from_alpha(arm)
    tag_hand(arm)


def _correctives(self, context):
    params.on_correctives_changed(self.id_data)


def _collision(self, context):
    params.on_collision_changed(self.id_data)


def _wrinkles(self, context):
    arm = self.id_data
    try:
        wrinkles.set_wrinkles(arm, bool(self.use_wrinkles))
    except Exception as exc:  # noqa: BLE001 - an update callback must not raise
        print(f"NIMBLE: {arm.name}: could not toggle wrinkles: {exc}")
    tag_hand(arm)


def _forearm(self, context):
    forearm.on_forearm_changed(self.id_data)


def _semantic(self, context):
    params.on_semantic_changed(self.id_data)


def _appearance_controls(self, context):
    appearance_controls.on_controls_changed(self.id_data)


def _ik(self, context):
    ik.on_ik_changed(self.id_data)


class NimbleHandProperties(bpy.types.PropertyGroup):
    is_hand: BoolProperty(name="Is NIMBLE Hand", default=False, options={"HIDDEN"})
    suppress_updates: BoolProperty(default=False, options={"HIDDEN", "SKIP_SAVE"})
    model_path: StringProperty(
        name="Model",
        description="The model this hand was built from: empty for the packaged model, else a "
        "packaged .npz or the folder with the authors' NIMBLE files (re-loaded when needed)",
        default="",
    )
    theta: FloatVectorProperty(
        name="Pose",
        description="Pose components θ (normalized PCA coefficients: 0 is the mean pose, ±1 one "
        "standard deviation)",
        size=N_POSE_PCA, default=(0.0,) * N_POSE_PCA, soft_min=-3.0, soft_max=3.0,
        min=-10.0, max=10.0, step=10, update=_pose,
    )
    pose_controls: FloatVectorProperty(
        name="Finger Controls",
        description="Semantic pose controls (curl, spread, thumb, wrist; 1 = full range), "
        "added to the pose components' bone rotations",
        size=N_CONTROLS, default=(0.0,) * N_CONTROLS, min=VALUE_MIN, max=VALUE_MAX,
        step=5, update=_pose,
    )
    show_pose_components: BoolProperty(
        name="Advanced", description="Show the pose components θ", default=False,
        options={"SKIP_SAVE"},
    )
    use_fingertip_ik: BoolProperty(
        name="Fingertip IK",
        description="Fingertip targets and a pole per finger (empties) that move the finger "
        "bones by inverse kinematics; correctives and skin follow",
        default=False, update=_ik,
    )
    root_rotation: FloatVectorProperty(
        name="Wrist Rotation",
        description="Rotation of the whole hand about the wrist (axis-angle, model frame)",
        size=3, default=(0.0, 0.0, 0.0), subtype="XYZ", unit="ROTATION", update=_pose,
    )
    beta: FloatVectorProperty(
        name="Shape",
        description="Shape components β (normalized PCA coefficients: 0 is the mean hand, ±1 one "
        "standard deviation)",
        size=N_SHAPE_PCA, default=(0.0,) * N_SHAPE_PCA, soft_min=-5.0, soft_max=5.0,
        min=-10.0, max=10.0, step=10, update=_shape,
    )
    alpha: FloatVectorProperty(
        name="Appearance",
        description="Appearance components α (normalized PCA coefficients of the skin textures)",
        size=N_APPEARANCE_PCA, default=(0.0,) * N_APPEARANCE_PCA, soft_min=-3.0, soft_max=3.0,
        min=-10.0, max=10.0, step=10, update=_alpha,
    )
    appearance_controls: FloatVectorProperty(
        name="Appearance Controls",
        description="Skin tone (Fitzpatrick type I-VI), age (years) and sex (0 female, 1 male); "
        "they set α through the appearance population's regression",
        size=3, default=(3.5, 50.0, 0.5), update=_appearance_controls,
    )
    semantic: FloatVectorProperty(
        name="Measurements",
        description="Hand measurements in millimetres (e.g. length, breadth); they set the shape "
        "components through the model's regressor",
        size=4, default=(0.0,) * 4, update=_semantic,
    )
    use_correctives: BoolProperty(
        name="Pose Correctives",
        description="Apply the model's pose-dependent corrective shapes (driven by the bones)",
        default=True, update=_correctives,
    )
    use_collision: BoolProperty(
        name="Skin Collision",
        description="Keep the skin at least 2 mm outside the muscles (in renders; see 'In "
        "Viewport')",
        default=False, update=_collision,
    )
    collision_in_viewport: BoolProperty(
        name="In Viewport",
        description="Also apply skin collision in the viewport (slower interaction)",
        default=False, update=_collision,
    )
    forearm_mm: FloatProperty(
        name="Forearm (mm)",
        description="Forearm grown from the wrist: its reach past the wrist joint (0 = none, "
        "else at least 20 mm); skin only, rigid with the carpal bone past the wrist",
        default=0.0, min=0.0, max=1000.0, soft_max=400.0, step=100, precision=0,
        update=_forearm,
    )
    use_wrinkles: BoolProperty(
        name="Wrinkles",
        description="Pose-dependent skin wrinkles (rendering)",
        default=False, update=_wrinkles,
    )

    @classmethod
    def register(cls):
        bpy.types.Object.nimble = bpy.props.PointerProperty(type=cls)

    @classmethod
    def unregister(cls):
        del bpy.types.Object.nimble


classes = (NimbleHandProperties,)
