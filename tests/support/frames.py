"""Hand-written rotations and homogeneous transforms (URDF's roll-pitch-yaw), for
forward kinematics written independently of the parsers."""

from __future__ import annotations

import numpy as np


def rot_x(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def rot_y(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rot_z(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def hom(rot=None, xyz=(0, 0, 0)):
    out = np.eye(4)
    out[:3, :3] = np.eye(3) if rot is None else rot
    out[:3, 3] = xyz
    return out


def rpy(r, p, y):
    # URDF: fixed-axis roll about x, then pitch about y, then yaw about z.
    return rot_z(y) @ rot_y(p) @ rot_x(r)
