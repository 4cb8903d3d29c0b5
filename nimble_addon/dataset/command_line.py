"""The ``nimble_render`` command line's arguments, without Blender: the parser of its three
subcommands (``render``, ``batch``, ``list``) and how ``render`` combines its flags with a
``--params`` file. The flags' values are checked by ``settings.RenderFlags``, the job keys' rules;
``rendering/cli.py`` runs the commands."""

import argparse
import sys

import numpy as np

from ..constants import N_APPEARANCE_PCA, N_POSE_PCA, N_SHAPE_PCA
from ..convert import convert

PROG = "nimble_render"


class CliError(Exception):
    """A bad command line: the message names the flag; the command exits with code 2."""


class Parser(argparse.ArgumentParser):
    """An argument parser that raises (CliError, ParserExit) instead of exiting the process:
    inside Blender the caller decides the exit code."""

    def error(self, message):
        raise CliError(f"{self.prog}: {message}")

    def exit(self, status=0, message=None):
        if message:
            print(message, file=sys.stderr if status else sys.stdout, end="")
        raise ParserExit(status)


class ParserExit(Exception):
    """--help or --version: stop with ``status``."""

    def __init__(self, status):
        self.status = status


def build_parser():
    p = Parser(prog=PROG, description="Render NIMBLE hands headless with Cycles.")
    sub = p.add_subparsers(dest="command", parser_class=Parser, required=True)

    def common(sp, preset):
        sp.add_argument("--model", help="model path ('' = the packaged model; batch: replaces "
                                        "the job's model)")
        sp.add_argument("--device", help="Cycles device: auto (default: the best GPU back-end, "
                                         "else the CPU), cpu, optix, cuda, hip, oneapi, metal "
                                         "(batch: overrides the job's 'device')")
        sp.add_argument("--builder", choices=("auto", "rig", "mesh"), default=None,
                        help="build the hand with the rig or as plain meshes (render: auto, "
                             "batch: mesh)")

    # The render flags are read as words and checked by nimble_addon.dataset.RenderFlags,
    # whose rules are the job keys' (one declaration, one message for a bad value).
    r = sub.add_parser("render", help="render one image")
    common(r, "preview")
    r.add_argument("--out", required=True, help="output .png")
    r.add_argument("--params", help="JSON with theta/beta/alpha/root_rotation/side (e.g. a batch "
                                    "annotation); flags override it")
    r.add_argument("--theta", nargs="+", help=f"up to {N_POSE_PCA} pose PCA values")
    r.add_argument("--beta", nargs="+", help=f"up to {N_SHAPE_PCA} shape values")
    r.add_argument("--alpha", nargs="+", help=f"up to {N_APPEARANCE_PCA} appearance values")
    r.add_argument("--root-rotation", nargs=3, help="root axis-angle (model frame)")
    r.add_argument("--side", help="right (default) or left (the mirror image)")
    r.add_argument("--pose", help="a pose preset of the model (e.g. rest, fist, point) "
                                  "instead of --theta")
    r.add_argument("--preset")
    r.add_argument("--resolution", nargs=2, metavar=("W", "H"))
    r.add_argument("--samples", help="Cycles samples (overrides the preset)")
    r.add_argument("--hdri")
    r.add_argument("--hdri-rotation", help="degrees about z")
    r.add_argument("--hdri-strength")
    r.add_argument("--azimuth", help="camera azimuth (deg; random with --seed)")
    r.add_argument("--elevation", help="camera elevation (deg)")
    r.add_argument("--roll")
    r.add_argument("--focal-mm")
    r.add_argument("--margin")
    r.add_argument("--seed", help="random camera direction from this seed")
    r.add_argument("--view", help="skin, xray or cutaway")
    r.add_argument("--tissues", nargs="+", help="any of skin, muscle, bone")
    r.add_argument("--annotate", action="store_true",
                   help="also write <out>.json (joints, keypoints, camera)")
    r.add_argument("--wrinkles", action="store_true",
                   help="cloth wrinkles on the skin, simulated before rendering (rig builder)")
    r.add_argument("--blend", help="also save the scene as this .blend")
    r.add_argument("--forearm-mm", help="grow a forearm this long (mm, at least 20) from the "
                                        "wrist")
    r.add_argument("--capture", help="camera effects as JSON with a job's capture keys, e.g. "
                                     "'{\"jpeg_probability\": 1, \"dof_probability\": 1}' "
                                     "(over the preset's and the defaults; drawn from --seed)")

    b = sub.add_parser("batch", help="render a dataset job (JSON or TOML)")
    common(b, "dataset")
    b.add_argument("--job", required=True)
    b.add_argument("--out", required=True, help="output folder")
    b.add_argument("--shard", default="0/1",
                   help="i/N: render every N-th sample from the i-th; auto: from a Slurm "
                        "job array or a Kubernetes Indexed Job")
    b.add_argument("--workers", type=int, default=1,
                   help="CPU worker processes sharing the folder (claims split the samples)")
    b.add_argument("--gpus", help="all or 0,1,...: one worker process per GPU")
    b.add_argument("--threads", type=int, default=0, help="Cycles CPU threads (0 = all)")
    b.add_argument("--no-manifest", action="store_true",
                   help="leave the manifest to a coordinator (the Ray runner's last task)")
    b.add_argument("--only", nargs="+", metavar="ID", help="render just these sample ids")
    b.add_argument("--force", action="store_true", help="re-render complete samples too")
    b.add_argument("--dry-run", action="store_true", help="print the samples, render nothing")

    v = sub.add_parser("verify", help="check a batch folder (exit 0 OK, 1 problems listed)")
    v.add_argument("--out", required=True, help="the batch folder")
    m = sub.add_parser("merge", help="combine shard folders of one job into one folder")
    m.add_argument("--out", required=True, help="the merged folder")
    m.add_argument("sources", nargs="+", help="shard folders")

    sub.add_parser("list", help="list presets and HDRIs")

    c = sub.add_parser("convert", help="convert a finished batch folder (coco, freihand, npz)")
    c.add_argument("--in", dest="in_dir", required=True, help="a finished batch folder")
    c.add_argument("--to", required=True, help="coco | freihand | npz")
    c.add_argument("--out", required=True, help="output folder (new or empty)")
    return p


def hand_parameters(flags, params):
    """{theta, beta, alpha, root_rotation}: each flag of ``flags`` (RenderFlags) when given,
    else the ``params`` file's (SampleParams) value, as float64 arrays (None: not given)."""
    out = {}
    for name in ("theta", "beta", "alpha", "root_rotation"):
        value = getattr(flags, name)
        value = getattr(params, name) if value is None else value
        out[name] = None if value is None else np.asarray(value, dtype=np.float64)
    return out


def pose_preset(f, model):
    """The (20, 3) pose_aa of ``--pose`` (None when not given); CliError for an unknown name."""
    if f.pose is None:
        return None
    presets_ = getattr(model, "pose_presets", None) or {}
    if f.pose not in presets_:
        raise CliError(f"--pose: unknown pose preset {f.pose!r}; this model has "
                       f"{sorted(presets_) or 'none'}")
    return np.asarray(presets_[f.pose], dtype=np.float64)


def convert_command(a):
    """``convert``: a finished batch folder -> another dataset layout (no Blender needed)."""
    out = convert(a.in_dir, a.to, a.out)
    print(f"{PROG}: wrote {a.to} to {out}", flush=True)
    return 0


def verify_command(a):
    """``verify --out DIR``: print the folder's report; exit 0 when OK, 1 with problems."""
    from ..distributed import verify as dverify

    try:
        rep = dverify.verify(a.out)
    except ValueError as exc:  # MixedJobsError included: not one job's folder
        raise CliError(f"verify --out {a.out}: {exc}") from None
    print(rep.summary(), flush=True)
    return 0 if rep.ok else 1


def merge_command(a):
    """``merge --out DIR SRC...``: combine shard folders of one job."""
    from ..distributed import verify as dverify

    try:
        dverify.merge(a.out, a.sources, log=lambda m: print(f"{PROG}: {m}", flush=True))
    except ValueError as exc:
        raise CliError(str(exc)) from None
    return 0
