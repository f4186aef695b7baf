"""Replay a recording into Rerun: ``ros2 run snake_glider_sim replay BAG``.

BAG is a rosbag2 bag folder (what ``record`` writes) or a single .mcap file.

    replay BAG --output out.rrd            # write a Rerun recording (default: BAG.rrd)
    replay FILE.mcap --serve               # serve on 127.0.0.1 (web viewer 9090, gRPC 9876)

Logs, on a sim-time duration timeline ``sim_time``: the chain in 3D (``world/chain`` line
strip of the joints, ``world/head_trail``, the ground ``world/ground``; the links as boxes of
the real chord, the head and the lift/drag arrows in the frame ``world/glider`` that follows
the centre of mass), roll/pitch/yaw (``plots/angles/*``), centre-of-mass
velocity (``plots/com_velocity/*``), joint angles and torques (``plots/joints/*``), angle
of attack per link (``plots/angle_of_attack/*``), the wind (``world/glider/wind``, an arrow at
the centre of mass, and ``plots/wind/*``), the heading (``plots/heading/heading``) and, when the
recording has the heading controller's ``heading_status``, its goal (``world/glider/
heading_goal``, a horizontal arrow from the centre of mass, and ``plots/heading/goal``) and
error (``plots/heading/error``), with a blueprint that lays out the views (``blueprint()``: a
3D view following the chain, a world view, the plots).
With the recording's ``robot_description`` (or, for a recording without one, the model's URDF
for its n), the robot model is drawn as ROS tools draw it: Rerun's URDF loader
logs it under ``robot/``, each state moves its frames (``robot/tf/*``: ``base_link`` in
``world``, every joint at its angle), and a tab beside the follow view shows it.
Bad files (missing, empty, truncated, not MCAP, no snake_glider state) give a one-line error;
chunks whose CRC does not match (or that do not decompress) are skipped and counted in a
warning; states that are not consistent, finite, within bag.MAX_POSITION_M or with plain joint
names are skipped and counted. The output is never the input, never an existing file without
``--overwrite``, never a symbolic link; it appears only once complete (a disk that fills
up: one line, exit 1, nothing left behind).
"""
from __future__ import annotations

import argparse
import math
import os
import sys

import numpy as np



from .bag import ReplayError, quote, read_states  # noqa: E402  (ReplayError: part of this API)


def _read_states(path, topic=None):
    """(states, warning or None) of a bag folder or .mcap; see bag.read_states."""
    states, _, warnings = read_states(path, topic)
    return states, ("; ".join(warnings) or None)


#: Entity of the frame that follows the chain: translated to its centre of mass at every
#: state, so that a view with this origin keeps the chain in the middle of the picture.
FOLLOW_FRAME = "world/glider"
#: Eye of the follow view, in the follow frame (m): 0.75 m from the centre of mass, from
#: above (Z up), which shows the dorsal side of a level chain.
FOLLOW_EYE_M = (-0.42, -0.48, 0.38)
#: Head positions kept in the trail.
TRAIL_POINTS = 2000
#: Metres of velocity arrow per m/s in the follow view.
VELOCITY_SCALE_S = 0.02
#: Metres of wind arrow per m/s in the follow view (a 3 m/s gust: 0.3 m, about the
#: length of the 3-chain), and in the world view.
WIND_SCALE_S = 0.1
WORLD_WIND_SCALE_S = 1.0
#: Length of the heading goal arrow in the follow view, m.
GOAL_ARROW_M = 0.3
#: Topic of the heading controller's status (any namespace) and its type.
HEADING_STATUS_TOPIC = "heading_status"
HEADING_STATUS = "snake_glider_msgs/msg/HeadingStatus"
#: Entity of the inertial frame (Z up); its Rerun frame ``tf#/world`` is the parent of the
#: robot model's root link.
WORLD_ENTITY = "world"
#: Entity under which the robot model (the recording's URDF) is logged: its visuals under
#: ``robot/<robot name>/visual_geometries``, its frames' transforms under ``robot/tf``.
ROBOT_ENTITY = "robot"
#: Topic of the URDF (any namespace), and the longest text used (the simulator's, n = 1000:
#: about 1 MB).
ROBOT_DESCRIPTION_TOPIC = "robot_description"
MAX_DESCRIPTION_BYTES = 8 << 20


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


def follow_view(name="chain (follows the centre of mass)"):
    """The 3D view that follows the chain: its origin is FOLLOW_FRAME."""
    import rerun.blueprint as rrb

    return rrb.Spatial3DView(
        origin=FOLLOW_FRAME, name=name,
        eye_controls=rrb.EyeControls3D(position=FOLLOW_EYE_M, look_target=(0.0, 0.0, 0.0),
                                       eye_up=(0.0, 0.0, 1.0)),
        line_grid=rrb.LineGrid3D(visible=True, spacing=0.1))


def robot_view(name="robot model (URDF of robot_description)"):
    """A 3D view of the robot model (``RobotModel``) that follows the centre of mass as the
    follow view does, with the same eye: its origin is FOLLOW_FRAME and so is its target
    frame (``tf#/world/glider``; the model's frames hang from ``tf#/world``, and without an
    explicit target Rerun 0.41 draws nothing of them). The URDF's visual geometries only
    (its collision boxes are the same), drawn solid."""
    import rerun as rr
    import rerun.blueprint as rrb

    return rrb.Spatial3DView(
        origin=FOLLOW_FRAME, name=name,
        contents=[f"+ /{ROBOT_ENTITY}/**", f"- /{ROBOT_ENTITY}/**/collision_geometries/**"],
        spatial_information=rrb.archetypes.SpatialInformation(target_frame=f"tf#/{FOLLOW_FRAME}"),
        defaults=[rr.Boxes3D.from_fields(fill_mode="solid")],
        eye_controls=rrb.EyeControls3D(position=FOLLOW_EYE_M, look_target=(0.0, 0.0, 0.0),
                                       eye_up=(0.0, 0.0, 1.0)),
        line_grid=rrb.LineGrid3D(visible=True, spacing=0.1))


def world_view(name="world: trajectory and ground"):
    import rerun.blueprint as rrb

    return rrb.Spatial3DView(origin="world", name=name, line_grid=rrb.LineGrid3D(visible=False))


def plot_views():
    import rerun.blueprint as rrb

    return [
        rrb.TimeSeriesView(origin="plots/angles", name="roll / pitch / yaw (deg)"),
        rrb.TimeSeriesView(origin="plots/com_velocity", name="CoM velocity (m/s)"),
        rrb.TimeSeriesView(origin="plots/joints", name="joints (deg, mN m)"),
        rrb.TimeSeriesView(origin="plots/angle_of_attack", name="angle of attack (deg)"),
        rrb.TimeSeriesView(origin="plots/heading", name="heading, goal, error (deg)"),
        rrb.TimeSeriesView(origin="plots/wind", name="wind (m/s, inertial)"),
    ]


def blueprint(*parts, collapse_panels=False, robot=False):
    """The default layout: the follow view and the world view on the left, the plots on
    the right; with ``robot``, the robot view is a tab beside the follow view; ``parts``
    (panel settings, e.g. rrb.TimePanel(...)) are added."""
    import rerun.blueprint as rrb

    top = rrb.Tabs(follow_view(), robot_view(), active_tab=0) if robot else follow_view()
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(top, world_view(), row_shares=[3, 2]),
            rrb.Vertical(*plot_views()),
            column_shares=[3, 2]),
        *parts, collapse_panels=collapse_panels)


def send_blueprint(rec, bp=None):
    """Send the layout (default: ``blueprint()``) and the static data of a recording (Z up)."""
    import rerun as rr

    rec.log(WORLD_ENTITY, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    from . import viz

    for path, rgb in (("plots/heading/heading", viz.TRAIL_RGB), ("plots/heading/goal",
                                                                  viz.GOAL_RGB),
                      ("plots/heading/error", viz.HEAD_RGB)):
        rec.log(path, rr.SeriesLines(colors=[rgb], names=[path.rsplit("/", 1)[1]]),
                static=True)
    rec.send_blueprint(bp if bp is not None else blueprint())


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
    Transform3D to the centre of mass) with, relative to it, ``body`` (one box per link: real chord and depth, dorsal
    face orange, ventral face cream), ``head`` (red sphere), ``spine``, ``aero_force`` (per
    link at its centre, viz.FORCE_SCALE_M_PER_N) and ``velocity`` (of the centre of mass);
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


class OutputError(ReplayError):
    """The .rrd could not be written (disk full, I/O error); nothing was left behind."""


class _RrdWriter:
    """Where the rerun SDK's file sink writes: a FIFO (in a private temporary folder) that a
    thread drains into ``<dir>/.<name>.*.partial`` next to the output, renamed onto the output
    once complete.

    The rerun file sink does not survive a failed write (ENOSPC, EIO): its writer thread
    dies, a flush then waits forever and so does the SDK's shutdown at exit. Here every write
    to the disk is ours: on an error the partial file is removed at once and the FIFO drained
    to nowhere, so the SDK never sees a failure and the error is one line. A file that existed
    at the output (``--overwrite``, or glide's .rrd) is replaced only by a complete one."""

    def __init__(self, rrd_path):
        import tempfile
        import threading

        self.path = rrd_path
        parent = os.path.dirname(os.path.abspath(rrd_path)) or "."
        self.error, self.discard, self._renamed = None, False, False
        self._fd = self._out = self.partial = self._thread = None
        try:
            self._fifo_dir = tempfile.mkdtemp(prefix="snake_glider_rrd_")
        except OSError as exc:
            raise OutputError(f"no temporary folder for the .rrd FIFO ({exc.strerror})") \
                from None
        self.fifo = os.path.join(self._fifo_dir, "rrd")
        try:
            os.mkfifo(self.fifo, 0o600)
            # (the read end first, non-blocking: the SDK's open of the write end then returns)
            self._fd = os.open(self.fifo, os.O_RDONLY | os.O_NONBLOCK)
            fd, self.partial = tempfile.mkstemp(
                dir=parent, prefix=f".{os.path.basename(rrd_path)}.", suffix=".partial")
        except OSError as exc:
            self.close()
            raise OutputError(f"{quote(rrd_path, 200)}: cannot write ({exc.strerror})") \
                from None
        umask = os.umask(0)
        os.umask(umask)
        os.fchmod(fd, 0o666 & ~umask)  # (mkstemp's 0600: the mode a plain open gives)
        self._out = os.fdopen(fd, "wb")
        self._thread = threading.Thread(target=self._drain, name="rrd-writer", daemon=True)

    def start(self):
        """After the SDK opened the FIFO (RecordingStream.save): drain it."""
        import fcntl

        flags = fcntl.fcntl(self._fd, fcntl.F_GETFL)
        fcntl.fcntl(self._fd, fcntl.F_SETFL, flags & ~os.O_NONBLOCK)
        self._thread.start()

    def _drain(self):
        # (while it runs, only this thread touches the partial file)
        while True:
            try:
                data = os.read(self._fd, 1 << 20)
            except OSError as exc:
                self._fail(exc)
                return
            if not data:  # the SDK closed its end: the recording is complete
                return
            if not self.discard:
                try:
                    self._out.write(data)
                except OSError as exc:  # ENOSPC, EIO, EFBIG, ...: drain on, to nowhere
                    self._fail(exc)

    def _fail(self, exc):
        if self.error is None:
            self.error = exc.strerror or type(exc).__name__
        self.abort()

    def abort(self):
        """From now on nothing is written; the partial file is gone at once."""
        self.discard = True
        try:
            os.remove(self.partial)
        except OSError:
            pass

    def finish(self, timeout_s=60.0):
        """After the SDK's disconnect: the complete file renamed onto the output; raises
        OutputError (the partial file removed) when anything failed."""
        self._thread.join(timeout_s)
        if self._thread.is_alive():
            self.error = self.error or "the rerun SDK did not finish writing"
        if self.error is None:
            try:
                self._out.flush()
                os.fsync(self._out.fileno())  # (a full disk may say so only here)
                self._out.close()
                os.replace(self.partial, self.path)
                self._renamed = True
            except OSError as exc:
                self.error = exc.strerror or type(exc).__name__
        self.close()
        if self.error is not None:
            raise OutputError(f"{quote(self.path, 200)}: cannot write ({self.error}); the "
                              f"partial .rrd was removed")

    def close(self):
        """Remove everything of this writer but a finished output (also when interrupted)."""
        import shutil

        if not self._renamed and self.partial is not None:
            self.abort()
        if self._thread is None or not self._thread.is_alive():
            for close in ((self._out.close if self._out is not None else None),
                          (lambda: os.close(self._fd)) if self._fd is not None else None):
                try:
                    if close is not None:
                        close()
                except OSError:
                    pass
            self._out = self._fd = None
        shutil.rmtree(self._fifo_dir, ignore_errors=True)


def mcap_to_rrd(mcap_path, rrd_path, topic=None):
    """Write a Rerun recording of a bag folder or MCAP; returns (number of states, warning
    or None). The recording is streamed (bag.open_states), never held whole in memory. The
    output appears only when complete (an existing file is replaced then); a failed write
    (disk full, I/O error) raises OutputError with nothing left behind."""
    import rerun as rr

    from .bag import open_states

    streams = [open_states(mcap_path, topic)]  # opened first: a bad file fails before writing

    def states():
        stream = streams.pop() if streams else open_states(mcap_path, topic)
        last[0] = stream
        return iter(stream)
    last = [None]
    status_warnings = []
    statuses = heading_statuses(mcap_path, status_warnings)
    descriptions = robot_descriptions(mcap_path, status_warnings)
    writer = _RrdWriter(rrd_path)
    rec = None
    try:
        rec = rr.RecordingStream("snake_glider_replay")
        rec.save(writer.fifo)
        writer.start()
        log_states(rec, states, statuses=statuses, descriptions=descriptions,
                   warnings=status_warnings)
        rec.flush()
        rec.disconnect()
        rec = None
        writer.finish()
    finally:
        if rec is not None:  # interrupted or failed: nothing is kept; the SDK lets go
            writer.abort()
            try:
                rec.disconnect()
            except Exception:  # noqa: BLE001  (already failing: the first error counts)
                pass
            if writer._thread.is_alive():
                writer._thread.join(10.0)
        writer.close()
    stream = last[0]
    return stream.count, ("; ".join(dict.fromkeys(stream.warnings + status_warnings)) or None)


#: Where ``--serve`` listens: loopback only; the ports are the defaults of --grpc-port and
#: --web-port.
SERVE_BIND, SERVE_GRPC_PORT, SERVE_WEB_PORT = "127.0.0.1", 9876, 9090  # = rerun_env.BIND
#: Seconds the rerun server gets to exit after SIGINT, then after SIGTERM, before SIGKILL.
SERVE_STOP_TIMEOUTS = (5.0, 3.0)
#: Signals that stop ``replay`` (and the server it started).
SERVE_STOP_SIGNALS = ("SIGINT", "SIGTERM", "SIGHUP")


def serve(mcap_path, rrd_path=None, grpc_port=SERVE_GRPC_PORT, web_port=SERVE_WEB_PORT,
          topic=None):
    """Convert, then serve the recording with the rerun viewer binary bound to 127.0.0.1 (the
    Python SDK's server has no bind option), in its own process group. Blocks until SIGINT,
    SIGTERM or SIGHUP, then stops the server and everything in its group and returns 0.
    Raises ReplayError when a port is taken or the server fails."""
    import shutil
    import signal
    import subprocess
    import tempfile
    import time

    from .processes import die_with_parent, stop_group

    from .rerun_env import analytics_off_env, check_free, check_ports, rerun_binary

    ports = {"--grpc-port": grpc_port, "--web-port": web_port}
    check_ports(ports, ReplayError)
    for opt, port in ports.items():  # before the (slow) conversion: say so at once
        check_free(opt, port, ReplayError)
    tmpdir = None
    if rrd_path is None:
        tmpdir = tempfile.mkdtemp(prefix="snake_glider_serve_")
        rrd_path = os.path.join(tmpdir, "replay.rrd")
    stop, proc = [], None
    previous = {}
    try:
        count, warning = mcap_to_rrd(mcap_path, rrd_path, topic)
        if warning:
            print(f"replay: warning: {one_line(warning)}", file=sys.stderr)
        cmd = [rerun_binary(), "--serve-web", "--bind", SERVE_BIND, "--port", str(grpc_port),
               "--web-viewer-port", str(web_port), rrd_path]
        # From here a stop signal is only noted: the loop below stops the server.
        for name in SERVE_STOP_SIGNALS:
            sig = getattr(signal, name)
            previous[sig] = signal.signal(sig, lambda signum, frame: stop.append(signum))
        # (its own group; killed by the kernel if replay itself is SIGKILLed)
        proc = subprocess.Popen(cmd, env=analytics_off_env(), stdin=subprocess.DEVNULL,
                                process_group=0, preexec_fn=die_with_parent())
        print(f"replay: {count} states; web viewer on http://{SERVE_BIND}:{web_port} "
              f"(gRPC {SERVE_BIND}:{grpc_port}); Ctrl-C to stop", flush=True)
        while not stop and proc.poll() is None:
            time.sleep(0.1)
        if not stop:
            raise ReplayError(f"the rerun server exited with code {proc.returncode}")
        return 0
    finally:
        if proc is not None:
            stop_group(proc, SERVE_STOP_TIMEOUTS, lambda: len(stop))
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if tmpdir is not None:
            shutil.rmtree(tmpdir, ignore_errors=True)


#: Longest error or warning line replay prints, characters (names in it are quoted shorter,
#: bag.quote; this bounds what a recording full of damage can add up to).
MAX_MESSAGE_CHARS = 2000


def one_line(text, limit=MAX_MESSAGE_CHARS):
    """``text`` on one line, at most ``limit`` characters (the rest counted)."""
    text = " ".join(str(text).split())
    return text if len(text) <= limit else \
        f"{text[:limit]}... ({len(text) - limit} more characters)"


def main(argv=None):
    import signal

    caught = []

    def interrupt(signum, frame):
        caught.append(signum)
        raise KeyboardInterrupt

    for name in SERVE_STOP_SIGNALS:  # SIGTERM and SIGHUP too end in one line, not a trace
        signal.signal(getattr(signal, name), interrupt)

    ap = argparse.ArgumentParser(description="Replay a snake_glider recording into Rerun")
    ap.add_argument("mcap", metavar="BAG", help="a bag folder (what record writes) or a .mcap")
    ap.add_argument("--output", help="the .rrd to write (default: BAG.rrd, next to the bag); "
                                     "never the input, never inside the input bag folder, "
                                     "never through a symbolic link")
    ap.add_argument("--overwrite", action="store_true",
                    help="replace an existing --output .rrd (it is replaced only once the new "
                         "one is complete)")
    ap.add_argument("--topic", default=None,
                    help="the state topic (default: the one named 'state', any namespace)")
    ap.add_argument("--serve", action="store_true",
                    help="serve the recording to a viewer on 127.0.0.1 instead of writing it")
    ap.add_argument("--grpc-port", type=int, default=SERVE_GRPC_PORT,
                    help=f"--serve: gRPC port (default {SERVE_GRPC_PORT})")
    ap.add_argument("--web-port", type=int, default=SERVE_WEB_PORT,
                    help=f"--serve: web viewer port (default {SERVE_WEB_PORT})")
    args = ap.parse_args(argv)

    def check_output(src, out, overwrite):
        """Refuse (ReplayError) an output that is the input, lies in the input bag folder, is
        an MCAP recording, a directory, a symbolic link, exists (without ``overwrite``), is
        not a regular file, or cannot be written."""
        shown = quote(out, 200)
        if os.path.isdir(out) and not os.path.islink(out):
            raise ReplayError(f"--output {shown} is a directory; give a .rrd file name")
        real_out, real_src = os.path.realpath(out), os.path.realpath(src)
        if os.path.isdir(src):
            if real_out == real_src or real_out.startswith(real_src.rstrip(os.sep) + os.sep):
                raise ReplayError(f"--output {shown} is inside the input bag folder "
                                  f"{quote(src, 200)}; write the .rrd elsewhere")
        elif real_out == real_src or (os.path.exists(src) and os.path.exists(out)
                                      and os.path.samefile(src, out)):
            raise ReplayError(f"--output {shown} is the input; replay never writes over its "
                              f"input")
        if os.path.isfile(out):
            try:
                with open(out, "rb") as fh:
                    magic = fh.read(8)
            except OSError:
                magic = b""
            if magic == b"\x89MCAP0\r\n":
                raise ReplayError(f"--output {shown} is an MCAP recording; replay does not "
                                  f"write over recordings")
        # As glide and record: nothing is written over without --overwrite, and never
        # through a symbolic link (that could land anywhere), --overwrite or not.
        if os.path.islink(out):
            raise ReplayError(f"--output {shown} is a symbolic link; replay does not write "
                              f"through one (give the file itself or another name)")
        if os.path.lexists(out):
            if not overwrite:
                raise ReplayError(f"--output {shown} exists; choose another name or pass "
                                  f"--overwrite")
            if not os.path.isfile(out):
                raise ReplayError(f"--output {shown} is not a regular file; replay writes "
                                  f"only .rrd files")
        parent = os.path.dirname(os.path.abspath(out))
        if not os.path.isdir(parent):
            raise ReplayError(f"--output {shown}: no directory {quote(parent, 200)}")
        existed = os.path.lexists(out)
        try:  # (as root, os.access says yes to nearly everything: try it)
            with open(out, "ab"):
                pass
        except OSError as exc:
            raise ReplayError(f"--output {shown}: cannot write ({exc.strerror})") from None
        if not existed:
            os.remove(out)

    out, converting = None, False
    try:
        if args.output is not None:
            out = args.output
        elif not args.serve:
            out = (args.mcap.rstrip(os.sep) if os.path.isdir(args.mcap)
                   else os.path.splitext(args.mcap)[0]) + ".rrd"
        if out is not None:
            check_output(args.mcap, out, args.overwrite)
        converting = out is not None
        if args.serve:
            return serve(args.mcap, out, args.grpc_port, args.web_port, args.topic)
        count, warning = mcap_to_rrd(args.mcap, out, args.topic)
    except ReplayError as exc:
        print(f"replay: error: {one_line(exc)}", file=sys.stderr)
        return 1 if isinstance(exc, OutputError) else 2
    except KeyboardInterrupt:
        signum = caught[-1] if caught else signal.SIGINT
        # (mcap_to_rrd removed its partial file; an existing output is left as it was)
        print(f"replay: interrupted by {signal.Signals(signum).name}"
              + (f"; {quote(out, 200)} not written" if converting else ""), file=sys.stderr)
        return 128 + signum
    if warning:
        print(f"replay: warning: {one_line(warning)}", file=sys.stderr)
    print(f"replay: {count} states -> {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
