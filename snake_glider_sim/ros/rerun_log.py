"""Rerun logging of chain states (the library replay, the sim's live logging and rerun_view
share): one state's entities (log_state), a whole recording (log_states), the heading
controller's status, the robot model from robot_description (RobotModel).
Entities and layout: :mod:`.rerun_layout`."""
from __future__ import annotations

import math
import os

import numpy as np

from .bag import ReplayError, quote
from .rerun_layout import (FOLLOW_FRAME, GOAL_ARROW_M, HEADING_STATUS, HEADING_STATUS_TOPIC,
                           MAX_DESCRIPTION_BYTES, ROBOT_DESCRIPTION_TOPIC, ROBOT_ENTITY,
                           TRAIL_POINTS, VELOCITY_SCALE_S, WIND_SCALE_S, WORLD_ENTITY,
                           WORLD_WIND_SCALE_S, blueprint, send_blueprint)

class Unwrap:
    """Angles (deg) made continuous from one call to the next (no 360 deg jumps in a plot)."""

    def __init__(self, start=None):
        self.last = self.first = start

    def __call__(self, deg):
        if self.last is not None:
            deg = self.last + (deg - self.last + 180.0) % 360.0 - 180.0
        if self.first is None:
            self.first = deg
        self.last = deg
        return deg


class Trail(list):
    """The head trail of a live log (a list of head positions) that also draws the ground
    under everything seen so far: ``log_state`` re-logs it when its level (whole metres
    under the lowest point) or its extent (5 m steps) changes."""

    def __init__(self, fixed_level_m=None):
        super().__init__()
        self.min_z = self.lo = self.hi = None
        self.logged = None  # (level, lo, hi) of the ground last logged
        #: A ground logged once for the whole recording (a replay): never re-logged here.
        self.fixed_level_m = fixed_level_m
        #: The heading plotted, continuous over the recording (deg).
        self.heading = Unwrap()

    @property
    def level_m(self):
        """Height of the ground drawn, or None before any."""
        if self.fixed_level_m is not None:
            return self.fixed_level_m
        return self.logged[0] if self.logged else None

    def ground(self, pts):
        """The ground (level, lo_xy, hi_xy) under everything seen, ``pts`` included."""
        from . import viz

        z, lo, hi = float(pts[:, 2].min()), pts[:, :2].min(0), pts[:, :2].max(0)
        if self.min_z is not None:
            z, lo, hi = min(z, self.min_z), np.minimum(lo, self.lo), np.maximum(hi, self.hi)
        self.min_z, self.lo, self.hi = z, lo, hi
        return (viz.ground_level(z), tuple(np.floor(lo / 5.0) * 5.0),
                tuple(np.ceil(hi / 5.0) * 5.0))


def log_ground(rec, lo_xy, hi_xy, level_m, static=False):
    """The ground plane under the trajectory: a 1 m grid at ``level_m``."""
    import rerun as rr

    from . import viz

    segs = viz.ground_grid(lo_xy, hi_xy, level_m)
    rec.log("world/ground", rr.LineStrips3D(segs, radii=0.01, colors=viz.GROUND_RGB),
            static=static)


def log_state(rec, msg, trail, forces=True):
    """Log one ChainState at its sim time; ``trail`` is a list of past head positions (a
    ``Trail`` also draws the ground so far; a replay draws it once, see ``log_states``).

    Entities: ``world/chain`` (the joints as a line strip, inertial), ``world/joints``,
    ``world/head_trail``, with a Trail ``world/position`` and ``world/height`` (the centre
    of mass and its drop line to the ground); the follow frame ``world/glider`` (a
    Transform3D to the centre of mass) with, relative to it, ``body`` (one box per link: real
    chord and depth, dorsal face orange, ventral face cream), ``head`` (red sphere),
    ``spine``, ``aero_force`` (per link at its centre, viz.FORCE_SCALE_M_PER_N) and
    ``velocity`` (of the centre of mass);
    the plots under ``plots/``."""
    import rerun as rr

    from . import viz

    rec.set_time("sim_time", duration=msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)
    g = viz.state_geometry(msg)
    pts, com = g["points"], g["com"]
    rec.log("world/chain", rr.LineStrips3D([pts], radii=0.006, colors=viz.SPINE_RGB))
    rec.log("world/joints", rr.Points3D(pts, radii=0.008, colors=viz.SPINE_RGB))
    trail.append(pts[0].tolist())
    del trail[:-TRAIL_POINTS]
    rec.log("world/head_trail", rr.LineStrips3D([trail], radii=0.03, colors=viz.TRAIL_RGB))
    if isinstance(trail, Trail):
        if trail.fixed_level_m is None:
            ground = trail.ground(pts)
            if ground != trail.logged:
                trail.logged = ground
                log_ground(rec, ground[1], ground[2], ground[0])
        # where the glider is in the world view: a marker at its centre of mass (the chain
        # itself is a few pixels there) and a drop line to the ground
        rec.log("world/position", rr.Points3D([com], radii=0.12, colors=viz.HEAD_RGB))
        rec.log("world/height", rr.LineStrips3D(
            [[com, [com[0], com[1], trail.level_m]]], radii=0.02, colors=viz.HEAD_RGB))
    rec.log(FOLLOW_FRAME, rr.Transform3D(translation=com))
    verts, normals, tris, kinds = viz.link_mesh(pts, g["normal"])
    rec.log(f"{FOLLOW_FRAME}/body", rr.Mesh3D(
        vertex_positions=verts - com, vertex_normals=normals, triangle_indices=tris,
        vertex_colors=viz.face_colors(kinds)))
    rec.log(f"{FOLLOW_FRAME}/head", rr.Points3D([pts[0] - com], radii=viz.HEAD_RADIUS_M,
                                                colors=viz.HEAD_RGB))
    rec.log(f"{FOLLOW_FRAME}/spine", rr.LineStrips3D([pts - com], radii=0.002,
                                                     colors=viz.SPINE_RGB))
    if forces:
        origins, vectors = viz.force_arrows(pts, g["forces"])
        rec.log(f"{FOLLOW_FRAME}/aero_force", rr.Arrows3D(
            origins=origins - com, vectors=vectors, radii=0.003, colors=viz.FORCE_RGB))
    rec.log(f"{FOLLOW_FRAME}/velocity", rr.Arrows3D(
        origins=[[0.0, 0.0, 0.0]], vectors=[VELOCITY_SCALE_S * g["com_velocity"]],
        radii=0.002, colors=viz.TRAIL_RGB))
    wind = viz.wind_vector(msg)
    if wind is not None:
        # the air's velocity (the field is uniform) drawn at the head (the goal arrow starts
        # at the centre of mass), even when zero: a gust's start and end show as the arrow
        # growing and vanishing
        rec.log(f"{FOLLOW_FRAME}/wind", rr.Arrows3D(
            origins=[pts[0] - com], vectors=[WIND_SCALE_S * wind], radii=0.005,
            colors=viz.WIND_RGB))
        if isinstance(trail, Trail):
            rec.log("world/wind", rr.Arrows3D(origins=[com], vectors=[WORLD_WIND_SCALE_S * wind],
                                              radii=0.05, colors=viz.WIND_RGB))
        for name, value in zip(("x", "y", "z"), wind):
            rec.log(f"plots/wind/{name}", rr.Scalars(float(value)))
    vel = g["com_velocity"]
    h = math.degrees(math.atan2(vel[1], vel[0]))
    rec.log("plots/heading/heading", rr.Scalars(
        trail.heading(h) if isinstance(trail, Trail) else h))
    for name, value in zip(("roll", "pitch", "yaw"), msg.roll_pitch_yaw):
        rec.log(f"plots/angles/{name}", rr.Scalars(math.degrees(value)))
    v = msg.com_velocity
    for name, value in zip(("x", "y", "z"), (v.x, v.y, v.z)):
        rec.log(f"plots/com_velocity/{name}", rr.Scalars(value))
    for j, name in enumerate(msg.joint_names):
        rec.log(f"plots/joints/{name}/angle", rr.Scalars(math.degrees(msg.joint_position[j])))
        rec.log(f"plots/joints/{name}/torque", rr.Scalars(msg.joint_effort[j] * 1e3))
    for k, aoa in enumerate(msg.angle_of_attack):
        rec.log(f"plots/angle_of_attack/link_{k + 1}", rr.Scalars(math.degrees(aoa)))


def log_heading_status(rec, msg, unwrap=None):
    """One snake_glider_msgs/HeadingStatus at its time: the goal as a horizontal arrow from
    the centre of mass (``world/glider/heading_goal``, in the follow frame) and the goal and
    the error on ``plots/heading`` (deg). The goal is plotted as heading + error with the
    heading made continuous by ``unwrap`` (an Unwrap kept over the recording), so that it
    lies next to the plotted heading instead of 360 deg away."""
    import rerun as rr

    from . import viz

    rec.set_time("sim_time", duration=msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)
    goal = float(msg.goal_heading)
    rec.log(f"{FOLLOW_FRAME}/heading_goal", rr.Arrows3D(
        origins=[[0.0, 0.0, 0.0]], vectors=[[GOAL_ARROW_M * math.cos(goal),
                                             GOAL_ARROW_M * math.sin(goal), 0.0]],
        radii=0.005, colors=viz.GOAL_RGB))
    h = math.degrees(float(msg.heading))
    h = unwrap(h) if unwrap is not None else h
    err = math.degrees(float(msg.heading_error))
    rec.log("plots/heading/goal", rr.Scalars(h + err))
    rec.log("plots/heading/error", rr.Scalars(err))


def _extra_messages(path, topic, type_name, accept, warnings, what):
    """The messages of type ``type_name`` (CDR) on ``topic`` in any namespace of a recording,
    in file order, for which ``accept(msg)`` is true; [] when it has none. Damage is a
    warning (``what`` not read: ...), never an error: the states are the recording, the
    rest extras."""
    from mcap.records import Channel, Message, Schema
    from mcap_ros2.decoder import DecoderFactory

    from . import bag

    out, factory = [], DecoderFactory()
    try:
        for file in bag.bag_files(path, []):
            schemas, channels, decoders = {}, {}, {}
            for record in bag._records(file, warnings, lambda: len(out) or 1):
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    schema = schemas.get(record.schema_id)
                    if (record.topic == topic or record.topic.endswith("/" + topic)) and \
                            schema is not None and schema.name == type_name and \
                            record.message_encoding == "cdr":
                        channels[record.id] = schema
                elif isinstance(record, Message) and record.channel_id in channels:
                    schema = channels[record.channel_id]
                    try:
                        dec = decoders.get(schema.id)
                        if dec is None:
                            dec = decoders[schema.id] = factory.decoder_for("cdr", schema)
                        msg = dec(record.data)
                        ok = accept(msg)
                    except Exception:  # noqa: BLE001  (the file's fault)
                        ok = False
                    if ok:
                        out.append(msg)
    except ReplayError as exc:
        warnings.append(f"{what} not read: {exc}")
    return out


def heading_statuses(path, warnings=None):
    """The finite HeadingStatus messages of a recording (topic ``heading_status`` in any
    namespace), in file order; [] when it has none. Damage is a warning, never an error."""
    return _extra_messages(
        path, HEADING_STATUS_TOPIC, HEADING_STATUS,
        lambda msg: all(math.isfinite(v) for v in (msg.goal_heading, msg.heading_error))
        and msg.header.stamp.sec >= 0, [] if warnings is None else warnings, "heading status")


def robot_descriptions(path, warnings=None):
    """The URDF texts of a recording (std_msgs/String on ``robot_description`` in any
    namespace, what the simulator publishes; see ``robot_model``), in file order; texts over
    MAX_DESCRIPTION_BYTES are left out. Damage is a warning, never an error."""
    msgs = _extra_messages(
        path, ROBOT_DESCRIPTION_TOPIC, "std_msgs/msg/String",
        lambda msg: isinstance(msg.data, str) and len(msg.data) <= MAX_DESCRIPTION_BYTES,
        [] if warnings is None else warnings, "robot description")
    return [m.data for m in msgs]


class RobotModel:
    """A URDF drawn in Rerun and driven by ChainStates, the way a ROS tool draws the robot
    from ``robot_description`` and ``/tf``.

    The URDF is parsed by Rerun's own loader (``rerun.urdf.UrdfTree``); its visuals are
    logged under ``ROBOT_ENTITY`` (static), and each state moves it: the root link (the
    URDF's ``base_link``) placed at the head with the body's orientation, relative to the
    entity frame of ``world`` (``tf#/world``), and every joint of the state turned to its
    angle by the URDF joint's own transform (``UrdfJoint.compute_transform``), one entity per
    frame under ``ROBOT_ENTITY/tf``. Raises ValueError (one line) when the text is not a
    URDF or lacks a joint of ``joint_names``."""

    def __init__(self, urdf_text, joint_names):
        import tempfile

        from rerun.urdf import UrdfTree

        fd, path = tempfile.mkstemp(suffix=".urdf", prefix="snake_glider_")
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as fh:
                fh.write(urdf_text)
            try:
                self.tree = UrdfTree.from_file_path(
                    path, entity_path_prefix=ROBOT_ENTITY,
                    static_transform_entity_path=f"{ROBOT_ENTITY}/tf_static")
            except Exception as exc:  # noqa: BLE001  (the parser's own error, any kind)
                raise ValueError(f"not a URDF: {quote(exc)}") from None
        finally:
            os.unlink(path)
        from .bag import MAX_LINKS

        count = len(self.tree.joints())
        if count > MAX_LINKS:  # a small file can name very many links: not a chain's
            raise ValueError(f"the URDF has {count} joints, more than {MAX_LINKS}")
        self.joint_names = tuple(joint_names)
        self.joints = []
        for name in self.joint_names:
            joint = self.tree.get_joint_by_name(name)
            if joint is None or joint.joint_type not in ("revolute", "continuous"):
                raise ValueError(f"the URDF has no revolute joint {quote(name)}")
            self.joints.append(joint)
        self.root = self.tree.root_link().name

    def log_static(self, rec):
        """The model's geometry and fixed joints."""
        self.tree.log_urdf_to_recording(rec)

    def drives(self, msg):
        """Whether ``msg`` (a ChainState) has this model's joints."""
        return tuple(msg.joint_names) == self.joint_names

    def log_state(self, rec, msg):
        """Place and shape the model as ``msg`` says (at the time set for it)."""
        import rerun as rr

        p, o = msg.head_position, msg.orientation
        rec.log(f"{ROBOT_ENTITY}/tf/{self.root}", rr.Transform3D(
            translation=[p.x, p.y, p.z], quaternion=rr.Quaternion(xyzw=[o.x, o.y, o.z, o.w]),
            parent_frame=f"tf#/{WORLD_ENTITY}", child_frame=self.root))
        for joint, q in zip(self.joints, msg.joint_position):
            rec.log(f"{ROBOT_ENTITY}/tf/{joint.child_link}",
                    joint.compute_transform(float(q), clamp=False))


def robot_model(descriptions, state, warnings=None):
    """The RobotModel for ``state`` (a ChainState): the first of ``descriptions`` (URDF
    texts of the recording) that parses and has the state's joints, or else the URDF of the
    model library for the state's n_links (a recording without ``robot_description``; with
    a warning when it had one that is not usable); None (with a warning) when neither can be
    had."""
    from snake_glider_sim.model import robot_description as rd
    from snake_glider_sim.model.chain import ChainModel

    warnings = [] if warnings is None else warnings
    names = list(state.joint_names)
    problems = []
    for text in descriptions:
        try:
            return RobotModel(text, names)
        except ValueError as exc:
            problems.append(str(exc))
    try:
        model = RobotModel(rd.urdf(ChainModel(int(state.n_links), backend="reference")),
                           names)
    except Exception as exc:  # noqa: BLE001  (a state the library has no model for)
        warnings.append(f"robot model not drawn: {quote(exc)}")
        return None
    if problems:  # (none at all: a recording of the states only, nothing to say)
        warnings.append(f"robot model: the recording's robot_description is not usable "
                        f"({quote(problems[0])}); drawing the model's URDF for n = "
                        f"{state.n_links}")
    return model


def log_states(rec, states, bp=None, statuses=(), descriptions=None, warnings=None):
    """Blueprint, the ground under the whole recording (static), then every state (and
    every heading status of ``statuses``).

    ``states`` is a list, or a callable returning a fresh iterator over them (so that a long
    recording is streamed twice, for the ground's extent and for the states, rather than
    held in memory). With ``descriptions`` (the recording's URDF texts, a list, maybe
    empty) the robot model of the first state is drawn too (``robot_model``), driven by the
    states with its joints; ``warnings`` (a list) gets what ``robot_model`` says."""
    from . import viz

    again = states if callable(states) else (lambda: iter(states))
    lo = hi = z_min = None
    robot = None
    for msg in again():
        p = viz.chain_points(msg)
        if lo is None and descriptions is not None:
            robot = robot_model(descriptions, msg, warnings)
        lo = p[:, :2].min(0) if lo is None else np.minimum(lo, p[:, :2].min(0))
        hi = p[:, :2].max(0) if hi is None else np.maximum(hi, p[:, :2].max(0))
        z_min = float(p[:, 2].min()) if z_min is None else min(z_min, float(p[:, 2].min()))
    send_blueprint(rec, bp if bp is not None else blueprint(robot=robot is not None))
    trail = []
    if lo is not None:
        level = viz.ground_level(z_min)
        log_ground(rec, lo, hi, level, static=True)
        trail = Trail(fixed_level_m=level)
    if robot is not None:
        robot.log_static(rec)
    # The statuses interleaved with the states in time order (a viewer streaming the file
    # shows both as they come), the goal plotted on the heading's turn (one Unwrap for both).
    statuses = sorted(statuses, key=_stamp_s)
    unwrap = trail.heading if isinstance(trail, Trail) else Unwrap()
    k = 0
    for msg in again():
        t = _stamp_s(msg)
        while k < len(statuses) and _stamp_s(statuses[k]) < t - 1e-9:
            log_heading_status(rec, statuses[k], unwrap)
            k += 1
        log_state(rec, msg, trail)
        if robot is not None and robot.drives(msg):
            robot.log_state(rec, msg)
        while k < len(statuses) and _stamp_s(statuses[k]) <= t + 1e-9:
            log_heading_status(rec, statuses[k], unwrap)
            k += 1
    for msg in statuses[k:]:
        log_heading_status(rec, msg, unwrap)


def _stamp_s(msg):
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
