"""Box meshes (Wavefront OBJ) with texture coordinates in metres.

PyBullet's built-in box maps its texture unevenly over the faces, so textured parts are
OBJ boxes whose UVs are `extent / period`: a texture tile covers `period` metres on every
face and repeats (both renderers wrap UVs), so texture scale is the same on every face and
every object, whatever its size.
"""
from __future__ import annotations

import numpy as np

# (normal axis, sign): each face spans the two other axes.
_FACES = [(0, 1), (0, -1), (1, 1), (1, -1), (2, 1), (2, -1)]


def box_obj(size: tuple[float, float, float], period: float, centre=(0.0, 0.0, 0.0)) -> str:
    """OBJ text of an axis-aligned box `size` (m) centred at `centre`, UVs in tiles of `period` m."""
    half = np.asarray(size, float) / 2
    c = np.asarray(centre, float)
    v_lines, vt_lines, vn_lines, f_lines = [], [], [], []
    for face, (axis, sign) in enumerate(_FACES):
        u_ax, v_ax = [a for a in range(3) if a != axis]
        corners = []
        for du, dv in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
            p = np.zeros(3)
            p[axis] = sign * half[axis]
            p[u_ax] = du * half[u_ax] * sign  # keep counter-clockwise winding seen from outside
            p[v_ax] = dv * half[v_ax]
            corners.append(p + c)
            vt_lines.append(f"vt {(p[u_ax] + half[u_ax]) / period:.6f} {(p[v_ax] + half[v_ax]) / period:.6f}")
        if axis == 1:  # the (z, x) order of the other two axes flips handedness for the y faces
            corners = corners[::-1]
            vt_lines[-4:] = vt_lines[-4:][::-1]
        for p in corners:
            v_lines.append(f"v {p[0]:.6f} {p[1]:.6f} {p[2]:.6f}")
        n = np.zeros(3)
        n[axis] = sign
        vn_lines.append(f"vn {n[0]:.0f} {n[1]:.0f} {n[2]:.0f}")
        b = face * 4
        for tri in ((0, 1, 2), (0, 2, 3)):
            f_lines.append("f " + " ".join(f"{b + i + 1}/{b + i + 1}/{face + 1}" for i in tri))
    return "\n".join(v_lines + vt_lines + vn_lines + f_lines) + "\n"
