"""The chain as a robot of ROS's conventions: frame names, the URDF, the joints' transforms.

Pure Python (no ROS import): the simulator node publishes what this module computes on
``/tf``, ``/tf_static`` and ``robot_description``; the replay draws the URDF in Rerun; the tests
compose the frames back into the state's link points.

The frame tree (REP 103: metres, radians, right-handed, Z up; REP 105: ``base_link`` is the
body):

* ``world``: the inertial frame of :mod:`.chain` (X-Y-Z, Z up). Fixed; shared by robots.
* ``base_link``: the body frame of :mod:`.chain`, fixed to link 1 with its origin at the
  head: x along link 1 towards the head, z dorsal (the chain plane's normal), y = z x x.
  ``world -> base_link`` is the state's head position and orientation (dynamic, ``/tf``).
* ``link_1`` .. ``link_n``: link k's frame has its origin at the joint at the link's head end
  and its x axis along the link towards the head (span direction e_k of
  :meth:`~.chain.ChainModel.shape_geometry`), z dorsal: the link occupies
  ``-L <= x <= 0``. ``base_link -> link_1`` is the identity (fixed joint ``base_joint``,
  ``/tf_static``).
* revolute joint ``joint_k`` (k = 1 .. n-1): parent ``link_k``, child ``link_{k+1}``, at
  ``(-L, 0, 0)`` in link k's frame, about z, angle ``q_k = theta_{k+1} - theta_k`` (the
  joint angle of :mod:`.chain`; positive turns link k+1 towards link k's +y).

A robot in a namespace prefixes its frames (``r1/base_link``; ``world`` stays shared), as
robot_state_publisher's ``frame_prefix`` does; joint names are not prefixed.
"""
from __future__ import annotations

from xml.sax.saxutils import quoteattr

import numpy as np

WORLD_FRAME = "world"
BASE_FRAME = "base_link"
BASE_JOINT = "base_joint"


def link_names(n_links):
    """``("link_1", ..., "link_n")``."""
    return tuple(f"link_{k}" for k in range(1, int(n_links) + 1))


def frame_prefix_for_namespace(namespace):
    """The frame prefix of a node's namespace: ``"/"`` -> ``""``, ``"/r1/a"`` -> ``"r1/a/"``."""
    ns = str(namespace).strip("/")
    return f"{ns}/" if ns else ""


def joint_quaternions(q):
    """Rotations of the revolute joints about z by ``q`` (rad, shape (n-1,)), as (x, y, z, w)
    quaternions, shape (n-1, 4)."""
    q = np.asarray(q, dtype=float)
    out = np.zeros(q.shape + (4,))
    out[..., 2] = np.sin(0.5 * q)
    out[..., 3] = np.cos(0.5 * q)
    return out


def joint_translation(model):
    """Origin of every joint in its parent link's frame, m: ``(-L, 0, 0)``."""
    return np.array([-model.link_length, 0.0, 0.0])


def urdf(model, frame_prefix="", name="snake_glider"):
    """The URDF of ``model`` (a :class:`~.chain.ChainModel`): links with the model's mass and
    inertia (a uniform box ``length x chord x depth`` about its centre, principal axes along
    the link frame), joints of type ``continuous`` (revolute about z without limits: the
    model has none), a ``base_link`` fixed to link 1. Frames as in the module
    docstring, prefixed with ``frame_prefix``."""
    p = model.params
    L, m = float(model.link_length), float(model.link_mass)
    ixx, iyy, izz = (float(v) for v in model.link_inertia)
    box = f"{L!r} {p.chord!r} {p.depth!r}"
    origin = f'<origin xyz="{-0.5 * L!r} 0 0" rpy="0 0 0"/>'
    out = ['<?xml version="1.0"?>', f"<robot name={quoteattr(name)}>",
           '  <material name="head"><color rgba="0.85 0.35 0.1 1"/></material>',
           '  <material name="body"><color rgba="0.2 0.55 0.3 1"/></material>',
           f"  <link name={quoteattr(frame_prefix + BASE_FRAME)}/>"]
    for k, link in enumerate(link_names(model.n), start=1):
        colour = "head" if k == 1 else "body"
        out += [f"  <link name={quoteattr(frame_prefix + link)}>",
                "    <inertial>", f"      {origin}", f'      <mass value="{m!r}"/>',
                f'      <inertia ixx="{ixx!r}" ixy="0" ixz="0" iyy="{iyy!r}" iyz="0" '
                f'izz="{izz!r}"/>', "    </inertial>",
                "    <visual>", f"      {origin}",
                f'      <geometry><box size="{box}"/></geometry>',
                f'      <material name="{colour}"/>',
                "    </visual>",
                "    <collision>", f"      {origin}",
                f'      <geometry><box size="{box}"/></geometry>', "    </collision>",
                "  </link>"]
    out += [f"  <joint name={quoteattr(BASE_JOINT)} type=\"fixed\">",
            f"    <parent link={quoteattr(frame_prefix + BASE_FRAME)}/>",
            f"    <child link={quoteattr(frame_prefix + 'link_1')}/>",
            '    <origin xyz="0 0 0" rpy="0 0 0"/>', "  </joint>"]
    for k, joint in enumerate(model.joint_names, start=1):
        out += [f"  <joint name={quoteattr(joint)} type=\"continuous\">",
                f"    <parent link={quoteattr(frame_prefix + f'link_{k}')}/>",
                f"    <child link={quoteattr(frame_prefix + f'link_{k + 1}')}/>",
                f'    <origin xyz="{-L!r} 0 0" rpy="0 0 0"/>', '    <axis xyz="0 0 1"/>',
                "  </joint>"]
    out.append("</robot>")
    return "\n".join(out) + "\n"
