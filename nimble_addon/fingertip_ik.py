"""Fingertip IK helpers that need no Blender: the empties' names and the IK pole angle
(numpy only; ``rig/ik.py`` builds the constraints with them)."""

import numpy as np


def target_name(arm, digit):
    """Name of the target empty of ``digit`` on the hand ``arm`` (anything with a ``name``)."""
    return f"{arm.name} IK {digit}"


def pole_name(arm, digit):
    """Name of the pole empty of ``digit`` on the hand ``arm`` (anything with a ``name``)."""
    return f"{arm.name} IK {digit} pole"


def _signed_angle(u, v, normal):
    """Radians from u to v (3,), negative when u × v points against ``normal``."""
    cross = np.cross(u, v)
    a = np.arctan2(np.linalg.norm(cross), np.dot(u, v))
    return -a if np.dot(cross, normal) < 0 else a


def pole_angle(base_head, base_tail, base_x, tip, pole):
    """Blender's IK pole angle that keeps the chain's current roll: the angle about the base
    bone's axis from its x axis to the pole's direction projected on the chain's plane
    (all (3,) in armature space)."""
    base_head, base_tail, base_x, tip, pole = (np.asarray(x, dtype=np.float64)
                                               for x in (base_head, base_tail, base_x, tip, pole))
    axis = base_tail - base_head
    pole_normal = np.cross(tip - base_head, pole - base_head)
    projected = np.cross(pole_normal, axis)
    return float(_signed_angle(base_x, projected, axis))
