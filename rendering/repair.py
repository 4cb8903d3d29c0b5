"""Repair the hands of an open .blend when the extension is enabled after the file was opened
(or evaluated) without it.

Without the extension, ``Object.nimble`` is not registered: the β drivers (``nimble.beta[i]``)
fail, Blender marks them invalid and skips them from then on (the shape keys read 0), and the
skin's α delta images (generated, not saved) stay blank. ``repair_open_hands`` re-arms every
invalid driver of the hands' shape keys, tags the hands for evaluation and regenerates the
α maps. ``register`` runs it when the extension is enabled (deferred: ``bpy.data`` is off
limits while an add-on registers) and after each file load.
"""

import bpy

from ..rig.forearm import forearm_of
from ..rig.util import hand_meshes, is_hand, tag_hand
from . import material


def _shape_key_drivers(arm):
    for obj in [*hand_meshes(arm).values(), *([forearm_of(arm)] if forearm_of(arm) else [])]:
        key = getattr(obj.data, "shape_keys", None)
        ad = key.animation_data if key is not None else None
        if ad is not None:
            yield from ad.drivers


def repair_open_hands(skins=True):
    """Re-arm the invalid shape-key drivers of every hand in ``bpy.data`` and (``skins``)
    regenerate the α maps. Returns {"hands": n, "drivers": re-armed, "skins": refreshed}."""
    hands = [o for o in bpy.data.objects if is_hand(o)]
    rearmed = 0
    for arm in hands:
        for fc in _shape_key_drivers(arm):
            drv = fc.driver
            if not drv.is_valid:
                drv.is_valid = True
                drv.expression = drv.expression  # re-tags the driver for evaluation
                rearmed += 1
        tag_hand(arm, meshes=True)
    refreshed = material.refresh_all_skins() if hands and skins else 0
    return {"hands": len(hands), "drivers": rearmed, "skins": refreshed}


def _repair_reporting(skins=True):
    try:
        result = repair_open_hands(skins=skins)
    except Exception as exc:  # noqa: BLE001 - never break enabling or loading a file
        print(f"NIMBLE: could not repair the open hands: {exc}")
        return None
    if result["drivers"]:
        print(f"NIMBLE: re-armed {result['drivers']} driver(s) of {result['hands']} hand(s)")
    return result


def _deferred_once(*_args):
    """Runs once, on whichever comes first: a timer tick (interactive sessions) or the next
    depsgraph update (background scripts have no timer loop)."""
    _cancel_deferred()
    _repair_reporting()
    return None  # a timer returning None is not called again


def _cancel_deferred():
    if bpy.app.timers.is_registered(_deferred_once):
        bpy.app.timers.unregister(_deferred_once)
    pre = bpy.app.handlers.depsgraph_update_pre
    for h in list(pre):
        if getattr(h, "__name__", "") == _deferred_once.__name__ \
                and getattr(h, "__module__", "") == __name__:
            pre.remove(h)


@bpy.app.handlers.persistent
def _load_post(*_args):
    _repair_reporting(skins=False)  # the skin maps have their own load handler


def register():
    """Repair the open file now when ``bpy.data`` is reachable, else as soon as it is; and
    after every file load."""
    if _load_post not in bpy.app.handlers.load_post:
        bpy.app.handlers.load_post.append(_load_post)
    try:
        bpy.data.objects  # raises while an add-on is being enabled
    except AttributeError:
        bpy.app.timers.register(_deferred_once, first_interval=0.0)
        bpy.app.handlers.depsgraph_update_pre.append(_deferred_once)
        return
    _repair_reporting()


def unregister():
    _cancel_deferred()
    for h in list(bpy.app.handlers.load_post):
        if getattr(h, "__name__", "") == _load_post.__name__ \
                and getattr(h, "__module__", "") == __name__:
            bpy.app.handlers.load_post.remove(h)
