"""Run the NIMBLE render command line from a script (the ``-P`` and plain-Python forms):

    blender -b -P <extension>/rendering/run_cli.py -- batch --job job.toml --out out/
    python <extension>/rendering/run_cli.py batch --job job.toml --out out/   # bpy module

It loads the extension this file belongs to (as package ``nimble_hand`` unless Blender has it
enabled already) and exits with ``cli_main``'s code.
"""

import importlib.util
import sys
from pathlib import Path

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


def whole_line_output():
    """Make ``sys.stdout`` and ``sys.stderr`` write each line with one system call (line
    buffered). Worker processes (``batch --workers``/``--gpus``) share their parent's stdout;
    an unbuffered stream (``python -u``, ``PYTHONUNBUFFERED``) writes a printed line and its
    newline in two calls, and another worker's line landing between them ends up in the
    middle of this one. One call of at most PIPE_BUF bytes (4096 on Linux) is never split."""
    import io

    for name in ("stdout", "stderr"):
        stream = getattr(sys, name)
        if not isinstance(stream, io.TextIOWrapper):
            continue  # replaced by a host (a capture, Blender's console): left alone
        if isinstance(stream.buffer, io.BufferedWriter):
            stream.reconfigure(line_buffering=True, write_through=False)
        elif isinstance(stream.buffer, io.FileIO):  # unbuffered: give it a buffer
            stream.flush()
            setattr(sys, name, open(stream.fileno(), "w", buffering=1, closefd=False,
                                    encoding=stream.encoding, errors=stream.errors))


def main(argv):
    whole_line_output()
    if "--" in argv:
        argv = argv[argv.index("--") + 1:]
    elif argv and Path(argv[0]).resolve() == Path(__file__).resolve():
        argv = argv[1:]
    return load_extension().cli_main(argv)


def exit_process(code=0):
    """End the process with ``code``. The Blender 4.x ``bpy`` module can crash in its own
    clean-up at interpreter exit once add-on classes are registered ("Not freed memory
    blocks", then SIGSEGV), which would replace the exit code; there the process ends at once
    after flushing the output."""
    import os

    bpy = sys.modules.get("bpy")
    version = getattr(getattr(bpy, "app", None), "version", (5, 0, 0))
    if tuple(version) < (5, 0, 0) and not getattr(bpy.app, "binary_path", ""):
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(int(code or 0))
    sys.exit(code)


if __name__ == "__main__":
    exit_process(main(list(sys.argv)))
