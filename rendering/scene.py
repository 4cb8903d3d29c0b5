"""A render scene around one NIMBLE hand: build it (through the rig, or as plain meshes from
the core's forward pass), set θ/β/α/root, and report joints and skin points in world metres.

Builders:
- ``"rig"``: ``rig.hand.add_hand`` (armature, shape keys, drivers); parameters go through
  ``rig.params.set_hand_params``. What a Blender user gets.
- ``"mesh"``: one static mesh per tissue whose vertices are rewritten from
  ``NimbleModel.forward`` for every sample (exactly the core's geometry; no drivers to
  evaluate). The default for batches.
- ``"auto"``: the rig when it is available, else the meshes.
"""

import math

import numpy as np

import bpy
from mathutils import Vector

from ..nimble_addon.armature import part_labels
from ..nimble_addon.colour import kelvin_rgb
from ..nimble_addon.constants import (
    N_APPEARANCE_PCA,
    N_POSE_PCA,
    N_SHAPE_PCA,
    TISSUES_OUTSIDE_IN,
    model_to_blender,
)
from ..nimble_addon.forearm import forearm_supported
from ..nimble_addon.handedness import check_side
from ..nimble_addon.handedness import faces as side_faces
from ..nimble_addon.mano import has_mano
from ..nimble_addon.mesh import planar_uv
from ..rig.forearm import forearm_of
from ..rig.hand import add_hand
from ..rig.models import get_model
from ..rig.params import set_hand_params
from ..rig.pose import set_pose_aa
from ..rig.util import hand_meshes
from . import material as rmat
from .annotate import keypoint_visibility, skin_bvh
from .forearm import ForearmObject, RigForearm

TISSUES = TISSUES_OUTSIDE_IN
LIGHT_NAME = "NIMBLE Light"


def rig_available():
    """Whether hands can be rigged: the add-on's properties are registered."""
    return hasattr(bpy.types.Object, "nimble")


def load_model_for(path=""):
    """The model for ``path`` ("" = packaged), through the rig's model cache."""
    return get_model(path)


class HandScene:
    """One hand in ``scene``; see the module docstring for ``builder``."""

    def __init__(self, scene, model_path="", tissues=TISSUES, builder="auto",
                 name="NIMBLE Hand", model=None, collision=False, side="right",
                 forearm_mm=0.0):
        if builder not in ("auto", "rig", "mesh"):
            raise ValueError(f"builder: expected auto, rig or mesh, got {builder!r}")
        if builder == "auto":
            builder = "rig" if rig_available() else "mesh"
        if builder == "rig" and not rig_available():
            raise RuntimeError("the rig is not available (is the add-on registered?)")
        self.scene = scene
        self.builder = builder
        self.tissues = tuple(t for t in TISSUES if t in tissues)
        self.model_path = model_path
        self.model = model if model is not None else load_model_for(model_path)
        self.theta = np.zeros(N_POSE_PCA)
        self.beta = np.zeros(N_SHAPE_PCA)
        self.alpha = np.zeros(N_APPEARANCE_PCA)
        self.root_rotation = np.zeros(3)
        self.armature = None
        self.side = check_side(side)  # right or left (the mirror image; see set_side)
        self.name = name
        self.forearm_mm = float(forearm_mm or 0.0)
        self.offset = np.zeros(3)  # world metres (set_offset)
        self.mano = has_mano(self.model)  # annotate the skin in MANO's topology too
        # Skin-muscle collision handling in the core's forward pass (mesh builder; the rig
        # has its own collision modifier, armature.nimble.use_collision).
        self.collision = bool(collision) and self.model.muscle_tets is not None
        if builder == "rig":
            self._build_rig(name)
        else:
            self._build_meshes(name)
        # Not packed: headless renders never save the textures (``--blend`` packs them).
        self.skin_material = rmat.setup_hand_materials(self.meshes, self.model,
                                                       alpha=self.alpha, name=name, pack=False)
        self.forearm = None
        if builder == "rig" and getattr(self, "_rig_forearm", None) is not None:
            self.forearm = RigForearm(self.armature, self.model)
            self.forearm.set_alpha(self.alpha)
        elif forearm_mm and builder == "mesh" and "skin" in self.meshes:
            if forearm_supported(self.model):
                self.forearm = ForearmObject(self.scene, self.model, self.meshes["skin"],
                                             self.skin_material, forearm_mm, name, model_to_blender,
                                             side=self.side)
                self.forearm.set_alpha(self.alpha)
            else:
                print(f"{name}: this model's skin has no wrist loop to grow a forearm from; "
                      "rendering the hand alone")
        self._update_geometry()

    # ------------------------------------------------------------------ building
    def _build_rig(self, name):
        ctx = bpy.context
        self.armature = add_hand(ctx, model_path=self.model_path, tissues=self.tissues,
                                 name=name, side=self.side, forearm_mm=self.forearm_mm)
        self.armature.location = tuple(self.offset)
        self.meshes = hand_meshes(self.armature)
        self._rig_forearm = forearm_of(self.armature)

    def _build_meshes(self, name):
        model = self.model
        out = model.forward(side=self.side)
        self.meshes = {}
        coll = self.scene.collection
        for tissue in self.tissues:
            sl = model.tissue_slices[tissue]
            co = model_to_blender(out.vertices[0, sl])
            faces = np.asarray(side_faces(model, tissue, self.side), dtype=np.int32)
            me = bpy.data.meshes.new(f"{name} {tissue}")
            me.vertices.add(len(co))
            me.vertices.foreach_set("co", co.astype(np.float32).ravel())
            me.loops.add(faces.size)
            me.loops.foreach_set("vertex_index", faces.ravel())
            me.polygons.add(len(faces))
            me.polygons.foreach_set("loop_start", np.arange(0, faces.size, 3, dtype=np.int32))
            me.update(calc_edges=True)
            attr = me.attributes.new("nimble_vertex", "INT", "POINT")
            attr.data.foreach_set("value", np.arange(sl.start, sl.stop, dtype=np.int32))
            parts = part_labels(model, tissue)
            if tissue == "bone":
                n_slots = len(model.bone_names)
            elif tissue == "muscle":
                n_slots = len(model.muscle_group_names)
            if tissue != "skin":
                for i in range(n_slots):
                    me.materials.append(bpy.data.materials.new(f"{name} {tissue} {i}"))
                if parts is not None and len(faces):
                    me.polygons.foreach_set(
                        "material_index", np.asarray(parts, dtype=np.int32)[faces[:, 0]])
            else:
                uv = me.uv_layers.new(name="UVMap")
                if model.skin_uv is not None and model.skin_uv_f is not None \
                        and len(model.skin_uv_f) == len(faces):
                    uv_f = np.asarray(model.skin_uv_f, dtype=np.int64)
                    if self.side == "left":  # the faces are re-wound: so are their UVs
                        uv_f = uv_f[:, [0, 2, 1]]
                    loops_uv = np.asarray(model.skin_uv, dtype=np.float32)[uv_f]
                else:
                    loops_uv = planar_uv(co)[faces].astype(np.float32)
                uv.data.foreach_set("uv", loops_uv.ravel())
            me.polygons.foreach_set("use_smooth", np.ones(len(faces), dtype=bool))
            obj = bpy.data.objects.new(f"{name} {tissue}", me)
            obj["nimble_tissue"] = tissue
            obj.location = tuple(self.offset)
            coll.objects.link(obj)
            self.meshes[tissue] = obj

    # ------------------------------------------------------------------ parameters
    pose_aa = None

    def set_params(self, theta=None, beta=None, alpha=None, root_rotation=None, pose_aa=None):
        """θ (30), β (20), α (10), root rotation (3, model frame); or ``pose_aa`` (20, 3)
        per-bone axis-angles (e.g. a pose preset) instead of θ (row 0 is replaced by the root
        rotation). Giving θ clears a pose_aa."""
        if pose_aa is not None:
            self.pose_aa = np.asarray(pose_aa, dtype=np.float64).reshape(20, 3).copy()
        elif theta is not None:
            self.pose_aa = None
        if theta is not None:
            self.theta = np.asarray(theta, dtype=np.float64).reshape(N_POSE_PCA)
        if beta is not None:
            self.beta = np.asarray(beta, dtype=np.float64).reshape(N_SHAPE_PCA)
        if root_rotation is not None:
            self.root_rotation = np.asarray(root_rotation, dtype=np.float64).reshape(3)
        if alpha is not None:
            self.alpha = np.asarray(alpha, dtype=np.float64).reshape(N_APPEARANCE_PCA)
            if self.builder == "mesh" or self.skin_material is not None:
                rmat.set_skin_alpha(self.skin_material, self.model, self.alpha, exact=True)
            if getattr(self, "forearm", None) is not None:
                self.forearm.set_alpha(self.alpha)
        if self.builder == "rig":
            props = self.armature.nimble
            was = props.suppress_updates
            # α is already applied above; keep the rig from doing it twice.
            set_hand_params(self.armature, theta=self.theta, beta=self.beta,
                            root_rotation=self.root_rotation, update=False)
            props.suppress_updates = True
            props.alpha = [float(a) for a in self.alpha]
            props.suppress_updates = was
            if self.pose_aa is not None:
                set_pose_aa(self.armature, self._pose_aa_with_root())
            bpy.context.view_layer.update()
        self._update_geometry()

    def set_side(self, side):
        """Make this hand a right or a left hand (keeps θ, β, α, root and offset): the meshes
        are rebuilt for the side (the rig builder builds a new armature)."""
        side = check_side(side)
        if side == self.side:
            return
        self.side = side
        if self.builder == "mesh":  # same vertices and edges: re-wind the loops in place
            for tissue, obj in self.meshes.items():
                me = obj.data
                me.loops.foreach_set("vertex_index", np.asarray(
                    side_faces(self.model, tissue, side), dtype=np.int32).ravel())
                uv = me.uv_layers.get("UVMap")
                if uv is not None:
                    loops = np.empty(2 * len(me.loops), np.float32)
                    uv.data.foreach_get("uv", loops)
                    uv.data.foreach_set("uv", loops.reshape(-1, 3, 2)[:, [0, 2, 1]].ravel())
                me.update()
            if self.forearm is not None:
                self.forearm.set_side(side)
            self._update_geometry()
            return
        views = self.skin_material.get("nimble_view", "skin") if self.skin_material else "skin"
        self.remove()
        self._build_rig(self.name)
        self.skin_material = rmat.setup_hand_materials(self.meshes, self.model,
                                                       alpha=self.alpha, name=self.name,
                                                       pack=False)
        if self._rig_forearm is not None:
            self.forearm = RigForearm(self.armature, self.model)
        self.set_params(theta=None if self.pose_aa is not None else self.theta,
                        pose_aa=self.pose_aa, beta=self.beta, alpha=self.alpha,
                        root_rotation=self.root_rotation)
        if views != "skin":
            self.set_view(views)

    def set_offset(self, offset):
        """Place the hand at ``offset`` (3,) world metres."""
        self.offset = np.asarray(offset, dtype=np.float64).reshape(3).copy()
        targets = [self.armature] if self.armature is not None else self.meshes.values()
        for obj in targets:
            obj.location = tuple(self.offset)
        if getattr(self, "forearm", None) is not None:
            self.forearm.set_location(self.offset)
        bpy.context.view_layer.update()

    def _pose_aa_with_root(self):
        aa = self.pose_aa.copy()
        aa[0] = self.root_rotation
        return aa

    def _forward(self):
        coll = self.collision and self.builder == "mesh"
        if self.pose_aa is not None:
            return self.model.forward(pose_aa=self._pose_aa_with_root(), beta=self.beta,
                                      handle_collision=coll, side=self.side, mano=self.mano)
        return self.model.forward(theta=self.theta, beta=self.beta,
                                  root_rotation=self.root_rotation, handle_collision=coll,
                                  side=self.side, mano=self.mano)

    def _update_geometry(self):
        out = self._forward()
        self._out = out
        if self.builder == "mesh":
            for tissue, obj in self.meshes.items():
                sl = self.model.tissue_slices[tissue]
                co = model_to_blender(out.vertices[0, sl]).astype(np.float32)
                obj.data.vertices.foreach_set("co", co.ravel())
                obj.data.update()
            if getattr(self, "forearm", None) is not None:
                self.forearm.update(out, self.beta)

    def _matrix_world(self):
        if self.armature is not None:
            return np.array(self.armature.matrix_world)
        m = np.eye(4)
        m[:3, 3] = self.offset
        return m

    @property
    def output(self):
        """The core's ForwardOutput of the current parameters (what is rendered)."""
        return self._out

    def matrix_world(self):
        """(4, 4) the hand object's world matrix (model mm -> world via MODEL_TO_BLENDER)."""
        return self._matrix_world()

    def joints_world(self):
        """(25, 3) posed joints in world metres (the core's forward pass)."""
        return model_to_blender(self._out.joints[0], self._matrix_world())

    def skin_points_world(self):
        """(N, 3) world points that bound the visible hand (the skin's surface vertices, or
        every vertex of the tissues present if there is no skin)."""
        if "skin" in self.meshes:
            pts = self._out.skin_v[0][np.asarray(self.model.skin_v_surface_mask, dtype=bool)]
        else:
            pts = np.concatenate([self._out.vertices[0, self.model.tissue_slices[t]]
                                  for t in self.meshes])
        return model_to_blender(pts, self._matrix_world())

    def keypoint_visibility(self, camera_origin, keypoints):
        """(visible (K,), distance to the skin (K,)) for world keypoints (K, 3); see
        rendering.annotate. Uses the core's skin surface (what is rendered)."""
        skin = model_to_blender(self._out.skin_v[0], self._matrix_world())
        bvh = skin_bvh(skin, self.model.skin_f)
        return keypoint_visibility(bvh, camera_origin, keypoints)

    def set_view(self, mode, xray_strength=0.85):
        cut = None
        if mode == "cutaway":
            pts = self.skin_points_world()
            cut = tuple(0.5 * (pts.min(axis=0) + pts.max(axis=0)))
        rmat.set_view_mode(self.meshes, mode, xray_strength=xray_strength, scene=self.scene,
                           cut_location=cut)
        if getattr(self, "forearm", None) is not None:  # skin only: no tissues inside it
            self.forearm.set_visible(mode == "skin")

    def remove(self):
        if getattr(self, "forearm", None) is not None:
            self.forearm.remove()
            self.forearm = None
        for obj in list(self.meshes.values()):
            me = obj.data
            bpy.data.objects.remove(obj)
            if me.users == 0:
                bpy.data.meshes.remove(me)
        if self.armature is not None:
            bpy.data.objects.remove(self.armature)


def set_extra_light(scene, light, target=(0.0, 0.0, 0.0)):
    """An area light from sample parameters (power W, azimuth/elevation deg, distance m,
    size m, temperature K) aimed at ``target``; ``light=None`` hides it."""
    obj = scene.objects.get(LIGHT_NAME)
    if light is None:
        if obj is not None:
            obj.hide_render = True
        return None
    if obj is None:
        data = bpy.data.lights.new(LIGHT_NAME, "AREA")
        obj = bpy.data.objects.new(LIGHT_NAME, data)
        scene.collection.objects.link(obj)
    obj.hide_render = False
    data = obj.data
    data.shape = "DISK"
    data.size = light["size"]
    data.energy = light["power"]
    data.color = kelvin_rgb(light["temperature_k"])
    az, el = math.radians(light["azimuth"]), math.radians(light["elevation"])
    d = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    pos = np.asarray(target) + d * light["distance"]
    obj.location = pos.tolist()
    obj.rotation_mode = "QUATERNION"
    obj.rotation_quaternion = Vector((-d).tolist()).to_track_quat("-Z", "Y")
    return obj
