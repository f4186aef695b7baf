"""What the viewers draw of the chain, as plain NumPy geometry from a ChainState message.

No ROS and no Rerun here: ``replay`` / ``rerun_view`` (Rerun) and ``markers``
(visualization_msgs) turn these arrays into their own primitives, and the tests check them
against an independent computation.

Geometry (docs/model.md, "Frames and signs"): ``link_points`` are the n + 1 joint positions, head
first, inertial frame (Z up), m. All links lie in the chain plane, whose normal is the body
z axis (dorsal side), the third column of the rotation of ``orientation`` (link-1 frame,
inertial from body). Link k (0-based) runs from ``points[k]`` (head end) to ``points[k + 1]``;
its airfoil chord lies in the chain plane, across the link: ``chord_axis = unit(z x d)`` with
``d`` the link direction towards the head (for link 1 this is the body y axis). Each link is
drawn as a flat box of the real chord (``Parameters.chord``, 22 mm) and depth (10 mm): its
dorsal face (+z) and its ventral face (-z) get different colours.
"""
from __future__ import annotations

import numpy as np

#: The body's cross-section, m (snake_glider_sim.model.parameters.Parameters: 22 mm, 10 mm).
CHORD_M = 0.022
DEPTH_M = 0.010
#: Force arrows: metres of arrow per newton (a link of the 3-chain carries ~0.13 N).
FORCE_SCALE_M_PER_N = 1.0
#: Head marker radius, m.
HEAD_RADIUS_M = 0.018

#: Colours (RGB 0..255): the dorsal face is the snake's dark orange, the ventral face cream.
DORSAL_RGB = (214, 96, 18)
VENTRAL_RGB = (240, 222, 170)
SIDE_RGB = (120, 55, 15)
HEAD_RGB = (200, 20, 40)
FORCE_RGB = (40, 120, 230)
SPINE_RGB = (70, 35, 10)
TRAIL_RGB = (150, 150, 160)
GROUND_RGB = (110, 140, 90)
WIND_RGB = (190, 40, 190)
GOAL_RGB = (40, 170, 60)


def _vec(v):
    return np.array([v.x, v.y, v.z], dtype=float)


def wind_vector(msg):
    """(3,) wind velocity of a ChainState (inertial, m/s), or None for a recording made
    before the field existed or with a non-finite value."""
    w = getattr(msg, "wind_velocity", None)
    if w is None:
        return None
    v = _vec(w)
    return v if np.all(np.isfinite(v)) else None


def chain_points(msg):
    """(n + 1, 3) joint positions of a ChainState, head first, m."""
    return np.array([[p.x, p.y, p.z] for p in msg.link_points], dtype=float)


def quaternion_matrix(x, y, z, w):
    """Rotation matrix of a quaternion (normalised here; inertial from body)."""
    q = np.array([w, x, y, z], dtype=float)
    norm = np.linalg.norm(q)
    if not np.isfinite(norm) or norm < 1e-12:
        raise ValueError("orientation quaternion has zero or non-finite length")
    w, x, y, z = q / norm
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def dorsal_normal(msg):
    """Unit normal of the chain plane on the dorsal side (body z, inertial frame)."""
    q = msg.orientation
    return quaternion_matrix(q.x, q.y, q.z, q.w)[:, 2]


def link_centres(points):
    """(n, 3) link mid-points."""
    points = np.asarray(points, dtype=float)
    return 0.5 * (points[:-1] + points[1:])


def centre_of_mass(points):
    """The chain's centre of mass: the links are uniform and of equal mass, so the mean of
    their mid-points."""
    return link_centres(points).mean(axis=0)


def link_frames(points, normal):
    """Per link (n, 3, 3) rotation whose columns are: along the link towards the head, the
    chord axis (in the chain plane), the dorsal normal; and (n,) link lengths."""
    points = np.asarray(points, dtype=float)
    normal = np.asarray(normal, dtype=float)
    d = points[:-1] - points[1:]
    # (np.linalg.norm's own arithmetic, without its call overhead: the same bits)
    length = np.sqrt(np.add.reduce(d * d, axis=1))
    x = d / np.where(length > 0, length, 1.0)[:, None]
    y = _cross(np.broadcast_to(normal, x.shape), x)
    y /= np.maximum(np.sqrt(np.add.reduce(y * y, axis=1)), 1e-12)[:, None]
    z = _cross(x, y)  # = normal when x lies in the plane (it does, up to round-off)
    return np.stack([x, y, z], axis=2), length


def _cross(a, b):
    """Row-wise cross product of two (k, 3) arrays (np.cross's general path costs ~20 us
    per call; the markers node draws 30 arrays per sim second)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


def strip_corners(points, normal, chord_m=CHORD_M, offset_m=0.0, frames=None):
    """(n, 4, 3) corners of each link's airfoil strip: head end +chord/2, head end -chord/2,
    tail end -chord/2, tail end +chord/2 (along the chord axis), shifted ``offset_m`` along
    the dorsal normal (e.g. +depth/2 for the dorsal face). ``frames``: link_frames' if the
    caller has them."""
    points = np.asarray(points, dtype=float)
    if frames is None:
        frames, _ = link_frames(points, normal)
    half = 0.5 * chord_m * frames[:, :, 1]
    shift = offset_m * np.asarray(normal, dtype=float)
    head, tail = points[:-1] + shift, points[1:] + shift
    return np.stack([head + half, head - half, tail - half, tail + half], axis=1)


def link_mesh(points, normal, chord_m=CHORD_M, depth_m=DEPTH_M):
    """Each link as a closed box of the chord and depth: (vertices (24 n, 3), normals
    (24 n, 3), triangles (12 n, 3) int, face kind per vertex (24 n,) of 'dorsal', 'ventral',
    'side'). Faces have their own vertices so that each is coloured and lit flat."""
    normal = np.asarray(normal, dtype=float)
    top = strip_corners(points, normal, chord_m, +0.5 * depth_m)
    bot = strip_corners(points, normal, chord_m, -0.5 * depth_m)
    frames, _ = link_frames(points, normal)
    verts, norms, tris, kinds = [], [], [], []
    for k in range(top.shape[0]):
        t, b = top[k], bot[k]
        x, y, z = frames[k, :, 0], frames[k, :, 1], frames[k, :, 2]
        faces = (  # (4 corners counter-clockwise seen from outside, outward normal, kind)
            ((t[0], t[1], t[2], t[3]), z, "dorsal"),
            ((b[0], b[3], b[2], b[1]), -z, "ventral"),
            ((t[0], t[3], b[3], b[0]), y, "side"),
            ((t[1], b[1], b[2], t[2]), -y, "side"),
            ((t[0], b[0], b[1], t[1]), x, "side"),
            ((t[3], t[2], b[2], b[3]), -x, "side"),
        )
        for quad, n_out, kind in faces:
            base = len(verts)
            verts.extend(quad)
            norms.extend([n_out] * 4)
            kinds.extend([kind] * 4)
            tris.append((base, base + 1, base + 2))
            tris.append((base, base + 2, base + 3))
    return (np.array(verts), np.array(norms), np.array(tris, dtype=np.uint32),
            np.array(kinds))


def face_colors(kinds):
    """(m, 3) uint8 colours for the face kinds of ``link_mesh``."""
    table = {"dorsal": DORSAL_RGB, "ventral": VENTRAL_RGB, "side": SIDE_RGB}
    return np.array([table[k] for k in kinds], dtype=np.uint8)


def force_arrows(points, forces, scale_m_per_n=FORCE_SCALE_M_PER_N):
    """(origins (n, 3), vectors (n, 3)): the aerodynamic force of each link at its centre,
    ``scale_m_per_n`` metres per newton."""
    f = np.asarray(forces, dtype=float).reshape(-1, 3)
    return link_centres(points), scale_m_per_n * f


def state_geometry(msg, chord_m=CHORD_M, depth_m=DEPTH_M):
    """Everything drawn of one ChainState, in the inertial frame: a dict of ``points``,
    ``normal``, ``com``, ``head``, ``frames``, ``lengths``, ``centres``, ``forces``,
    ``com_velocity`` (:func:`geometry` of the message's arrays)."""
    q = msg.orientation
    return geometry(chain_points(msg), (q.x, q.y, q.z, q.w),
                    np.array([_vec(f) for f in msg.aero_force], dtype=float),
                    _vec(msg.com_velocity))


def geometry(points, orientation, forces, com_velocity):
    """:func:`state_geometry` of a state's numbers: ``points`` (n + 1, 3) joint positions,
    m; ``orientation`` the link-1 quaternion (x, y, z, w); ``forces`` the aerodynamic force
    per link (n * 3 numbers or none), N; ``com_velocity`` (3,), m/s."""
    points = np.asarray(points, dtype=float)
    x, y, z, w = orientation
    normal = quaternion_matrix(x, y, z, w)[:, 2]
    frames, lengths = link_frames(points, normal)
    return {
        "points": points, "normal": normal, "com": centre_of_mass(points),
        "head": points[0], "frames": frames, "lengths": lengths,
        "centres": link_centres(points),
        "forces": np.asarray(forces, dtype=float).reshape(-1, 3),
        "com_velocity": np.asarray(com_velocity, dtype=float),
    }


#: Most lines of the ground grid along each axis: a trajectory wider than this many metres
#: gets a coarser grid (2, 5, 10, 20, ... m), so that the drawing stays small however far the
#: chain went.
MAX_GRID_LINES = 200


def grid_spacing(lo_xy, hi_xy, spacing_m=1.0, max_lines=MAX_GRID_LINES):
    """The grid spacing for lo_xy..hi_xy: ``spacing_m``, or the smallest 1-2-5 x 10^k
    multiple of it with at most ``max_lines`` lines along each axis."""
    span = float(np.max(np.asarray(hi_xy, dtype=float) - np.asarray(lo_xy, dtype=float)))
    if not np.isfinite(span):
        raise ValueError("the ground extent is not finite")
    step = spacing_m
    while span / step + 3 > max_lines:
        for f in (2.0, 2.5, 2.0):  # 1 -> 2 -> 5 -> 10
            step *= f
            if span / step + 3 <= max_lines:
                break
    return step


def ground_grid(lo_xy, hi_xy, z_m, spacing_m=1.0, max_lines=MAX_GRID_LINES):
    """Line segments (k, 2, 3) of a square grid covering lo_xy..hi_xy (widened to whole
    spacings plus one) at height ``z_m``: the ground plane under a trajectory. The spacing is
    ``spacing_m`` or coarser (``grid_spacing``): at most ``max_lines`` lines per axis."""
    spacing_m = grid_spacing(lo_xy, hi_xy, spacing_m, max_lines)
    lo = np.floor(np.asarray(lo_xy, dtype=float) / spacing_m) * spacing_m - spacing_m
    hi = np.ceil(np.asarray(hi_xy, dtype=float) / spacing_m) * spacing_m + spacing_m
    xs = np.arange(lo[0], hi[0] + 0.5 * spacing_m, spacing_m)[:max_lines]
    ys = np.arange(lo[1], hi[1] + 0.5 * spacing_m, spacing_m)[:max_lines]
    segs = [((x, lo[1], z_m), (x, hi[1], z_m)) for x in xs]
    segs += [((lo[0], y, z_m), (hi[0], y, z_m)) for y in ys]
    return np.array(segs, dtype=float)


def ground_level(min_z_m, step_m=1.0, clearance_m=0.5):
    """Height of the drawn ground: ``clearance_m`` under the lowest point, down to a whole
    ``step_m`` (so that it moves in steps while a glide descends)."""
    return float(np.floor((min_z_m - clearance_m) / step_m) * step_m)
