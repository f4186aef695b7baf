"""The Rerun layout of a snake_glider recording: entity paths, drawing scales, the views and
the blueprint (the follow view, the robot model's view, the world view, the plots), the
static data of a recording. Used by replay, the sim's live logging and rerun_view."""
from __future__ import annotations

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
