"""``python -m nimble_addon.build.appearance``: build the appearance model on its own (the
packaged model's assembly, ``python -m nimble_addon.build``, calls ``build_appearance`` itself).

Writes the population cache, ``build_cache/appearance/<key>/textures.npz`` (the packaged
``tex_*`` entries), ``report.json`` there, and the figures (docs/images/, or ``--images-dir``).
``--write-packaged`` then replaces only the texture arrays of ``nimble_addon/data/nimble_model.npz``
(and the ``appearance`` section of its ``build_report.json``). The skin mesh is the cached build
template if there is one, else the packaged model's own skin (the same mesh and UV layout).
"""

import argparse
import json
import sys
import warnings


def main(argv=None):
    warnings.filterwarnings("ignore", module="colour")
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--resolution", type=int, default=None, help="mean-map size (default: the built-in)"
    )
    p.add_argument("--basis-resolution", type=int, default=None)
    p.add_argument("--hands", type=int, default=42)
    p.add_argument(
        "--glb", action="store_true", help="use the WebXR glb even if a template is cached"
    )
    p.add_argument("--no-figures", action="store_true")
    p.add_argument("--images-dir", default=None, help="where the figures go (default docs/images)")
    p.add_argument("--write-packaged", action="store_true",
                   help="replace the texture arrays of the packaged model with the result")
    args = p.parse_args(argv)
    from . import build_appearance
    from .builder import write_packaged
    from .mesh_inputs import from_glb

    kw = {}
    if args.resolution:
        kw["resolution"] = args.resolution
    if args.basis_resolution:
        kw["basis_resolution"] = args.basis_resolution
    if args.write_packaged and (kw or args.hands != 42):
        print("--write-packaged needs the default resolution and population", file=sys.stderr)
        return 2
    textures, report = build_appearance(None, seed=args.seed, n_hands=args.hands,
                                        mesh=from_glb() if args.glb else None,
                                        figures=not args.no_figures, images_dir=args.images_dir,
                                        **kw)
    if args.write_packaged:
        print("[appearance] wrote", write_packaged(textures, report))
    print(json.dumps({k: v for k, v in report.items() if k != "maps"}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
