"""Run the NIMBLE render command line from a script (the ``-P`` and plain-Python forms):

    blender -b -P <extension>/rendering/run_cli.py -- batch --job job.toml --out out/
    python <extension>/rendering/run_cli.py batch --job job.toml --out out/   # bpy module

It loads the extension this file belongs to (as package ``nimble_hand`` unless Blender has it
enabled already) and exits with ``cli_main``'s code.
"""

import importlib.util
import sys
from pathlib import Path
import os

ROOT = Path(__file__).resolve().parents[1]


def load_extension(name="nimble_hand"):
    """The extension package rooted at ROOT (reusing an already-imported one)."""
    for mod in list(sys.modules.values()):
        f = getattr(mod, "__file__", None)
        if f and Path(f).resolve() == ROOT / "__init__.py":
            return mod
    spec = importlib.util.spec_from_file_location(name, ROOT / "__init__.py",
                                                  submodule_search_locations=[str(ROOT)])
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def main(argv):
    if "--" in argv:
        argv = argv[argv.index("--") + 1:]
    elif argv and Path(argv[0]).resolve() == Path(__file__).resolve():
        argv = argv[1:]
    ext = load_extension()
    # Workers print into their parent's stdout: each line in one write.
    importlib.import_module(f"{ext.__name__}.nimble_addon.distributed.workers") \
        .whole_line_output()
    return ext.cli_main(argv)


def exit_process(code=0):
    """End the process with ``code``. The Blender 4.x ``bpy`` module can crash in its own
    clean-up at interpreter exit once add-on classes are registered ("Not freed memory
    blocks", then SIGSEGV), which would replace the exit code; there the process ends at once
    after flushing the output."""
    bpy = sys.modules.get("bpy")
    version = getattr(getattr(bpy, "app", None), "version", (5, 0, 0))
    if tuple(version) < (5, 0, 0) and not getattr(bpy.app, "binary_path", ""):
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(int(code or 0))
    sys.exit(code)


if __name__ == "__main__":
    exit_process(main(list(sys.argv)))
