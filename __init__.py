"""NIMBLE Hand: a Blender extension for the NIMBLE parametric hand (bones, muscles, skin).

The numerical model lives in ``nimble_addon`` (numpy only, no bpy). The Blender side is split
into bpy-side builders (``rig``, ``rendering``), thin operators (``operators``) and the UI
(``panels``). Nothing here imports bpy at module level, so the package imports in plain Python.
"""


_cli_handle = None


def register():
    global _cli_handle
    import bpy

    from . import operators, panels

    from .rendering import repair

    panels.register()
    operators.register()
    repair.register()  # the hands of a file opened while the extension was off
    # ``blender -b -c nimble_render ...`` (the same arguments as rendering/run_cli.py).
    if _cli_handle is None and hasattr(bpy.utils, "register_cli_command"):
        _cli_handle = bpy.utils.register_cli_command("nimble_render", cli_main)


def unregister():
    global _cli_handle
    import bpy

    from . import operators, panels

    from .rendering import repair

    if _cli_handle is not None:
        bpy.utils.unregister_cli_command(_cli_handle)
        _cli_handle = None
    repair.unregister()
    operators.unregister()
    panels.unregister()


def cli_main(argv):
    """The headless entry point (``blender -c nimble_render ...``); returns an exit code."""
    from .rendering.cli import cli_main as _cli_main

    return _cli_main(list(argv))
