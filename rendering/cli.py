"""The headless command line: ``cli_main(argv) -> exit code``, one parser for three forms

    blender -b -c nimble_render <subcommand> ...                 (register_cli_command)
    blender -b -P <extension>/rendering/run_cli.py -- <subcommand> ...
    python <extension>/rendering/run_cli.py <subcommand> ...     (the bpy module)

Subcommands: ``render`` (one image), ``batch`` (a job file), ``verify`` and ``merge``
(finished batch folders, docs/CLUSTER.md), ``list`` (presets, HDRIs), ``convert`` (a finished
batch folder to COCO, FreiHAND or npz).
Exit codes: 0 done; 1 a render failed; 2 invalid arguments, job, paths or model (then
nothing is written). See docs/RENDERING.md.
"""

import sys
import traceback

from ..nimble_addon import ModelNotFoundError
from ..nimble_addon import dataset as ds
from ..nimble_addon import hdri
from ..nimble_addon.convert import ConvertError
from ..nimble_addon.dataset.command_line import (
    PROG,
    CliError,
    ParserExit,
    build_parser,
    convert_command,
    merge_command,
    verify_command,
)
from . import presets as rpresets


def _scene_command(name):
    """The subcommand ``name`` ("render" or "batch") of ``render_commands``."""
    # deferred: render_commands imports bpy; verify, merge, list and convert run without it
    from . import render_commands

    return {"render": render_commands.cmd_render, "batch": render_commands.cmd_batch}[name]


def cmd_list(a):
    print("presets:")
    for n in rpresets.preset_names():
        print(f"  {n}: {rpresets.load_preset(n).get('description', '')}")
    print("hdris:")
    cat = hdri.hdri_catalogue()
    for n in hdri.hdri_names():
        print(f"  {n}: {cat[n].get('description', '')}")
    return 0


def cli_main(argv=None):
    """Parse ``argv`` (a list of strings, without the program name) and run; returns the exit
    code. Never raises for bad input: it prints the problem to stderr and returns 2."""
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        a = build_parser().parse_args(argv)
        run = {"verify": verify_command, "merge": merge_command, "list": cmd_list,
               "convert": convert_command}.get(a.command) or _scene_command(a.command)
        return run(a)
    except ParserExit as e:
        return e.status
    except (CliError, ds.JobError, ModelNotFoundError, ConvertError) as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr, flush=True)
        return 2
    except Exception:  # noqa: BLE001 - a failure while rendering: report, exit code 1
        traceback.print_exc()
        print(f"{PROG}: failed (see the traceback above)", file=sys.stderr, flush=True)
        return 1
