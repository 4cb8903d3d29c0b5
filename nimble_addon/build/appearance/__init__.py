"""The appearance model: PCA diffuse, normal and specular maps built from a spectral
skin model and the hand's anatomy. See ``docs/APPEARANCE.md``.

    from nimble_addon.build.appearance import build_appearance
    textures, report = build_appearance(template, seed=0)
    # textures: {"diffuse", "normal", "spec": nimble_addon.model.TextureSpace}

Build-time only (numpy, scipy, colour-science, Pillow, matplotlib for figures); never imported
by the add-on at run time.
"""

from .builder import build_appearance, luminance_span, sample_texels  # noqa: F401
from .mesh_inputs import SkinMesh, from_glb, from_template, load_skin_mesh  # noqa: F401
