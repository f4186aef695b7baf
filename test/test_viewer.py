"""Seeing the glider: the drawn geometry (viz), the markers node (visualization_msgs, recorded
by the glide) and the live Rerun view (rerun_view), over real processes.

The geometry is checked against an independent computation: the chord axis of link j from
the message's own shape angle theta_j and its orientation quaternion (scipy's Rotation), not
from the link points that viz uses.
"""
import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from ros_helpers import REPO, Monitor, new_domain, published_count, ros_env, start, stamp, stop

EXAMPLE = os.path.join(REPO, "bags", "example", "lqr_n3_3s")
# visualization_msgs/Marker type constants (Marker.msg)
ARROW, CUBE, SPHERE, LINE_STRIP, TRIANGLE_LIST = 0, 1, 2, 4, 11


def expected_geometry(msg):
    """Independent: per link (head end, tail end, unit chord axis) and the dorsal normal, from
    head_position, orientation, shape_angle and the link length (total length / n)."""
    from scipy.spatial.transform import Rotation

    from snake_glider_sim.model.parameters import Parameters

    q = msg.orientation
    R = Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix()
    n = msg.n_links
    length = Parameters().total_length / n
    thetas = [0.0] + list(msg.shape_angle)
    head = np.array([msg.head_position.x, msg.head_position.y, msg.head_position.z])
    links = []
    for th in thetas:
        along = R @ [math.cos(th), math.sin(th), 0.0]   # towards the head
        chord = R @ [-math.sin(th), math.cos(th), 0.0]  # body z x along
        tail = head - length * along
        links.append((head, tail, chord))
        head = tail
    return links, R[:, 2]


def test_drawn_geometry_matches_an_independent_computation():
    from snake_glider_sim.model.parameters import Parameters
    from snake_glider_sim.ros import viz
    from snake_glider_sim.ros.bag import read_states

    p = Parameters()
    assert (viz.CHORD_M, viz.DEPTH_M) == (p.chord, p.depth)  # the real cross-section
    states, _, _ = read_states(EXAMPLE)
    for msg in states[::40]:
        links, normal = expected_geometry(msg)
        pts = viz.chain_points(msg)
        for k, (h, t, _) in enumerate(links):  # the message's points agree with its angles
            assert np.allclose(pts[k], h, atol=1e-9) and np.allclose(pts[k + 1], t, atol=1e-9)
        assert np.allclose(viz.dorsal_normal(msg), normal, atol=1e-12)
        half = p.chord / 2
        corners = viz.strip_corners(pts, viz.dorsal_normal(msg), p.chord, p.depth / 2)
        for k, (h, t, c) in enumerate(links):
            up = normal * p.depth / 2
            want = [h + half * c + up, h - half * c + up, t - half * c + up, t + half * c + up]
            assert np.allclose(corners[k], want, atol=1e-9), k
        verts, normals, tris, kinds = viz.link_mesh(pts, viz.dorsal_normal(msg))
        assert verts.shape == (24 * msg.n_links, 3) and tris.shape == (12 * msg.n_links, 3)
        dorsal = verts[kinds == "dorsal"].reshape(msg.n_links, 4, 3)
        ventral = verts[kinds == "ventral"].reshape(msg.n_links, 4, 3)
        for k, (h, t, c) in enumerate(links):
            # the dorsal face is the +z one, the ventral the -z one: depth apart along z
            assert np.allclose(dorsal[k].mean(0), (h + t) / 2 + normal * p.depth / 2)
            assert np.allclose(ventral[k].mean(0), (h + t) / 2 - normal * p.depth / 2)
            assert np.allclose(np.linalg.norm(dorsal[k][0] - dorsal[k][1]), p.chord)
        assert np.allclose(normals[kinds == "dorsal"], normal)
        com = np.mean([(h + t) / 2 for h, t, _ in links], axis=0)
        assert np.allclose(viz.centre_of_mass(pts), com)
        origins, vectors = viz.force_arrows(pts, [[f.x, f.y, f.z] for f in msg.aero_force])
        assert np.allclose(vectors[1], viz.FORCE_SCALE_M_PER_N * np.array(
            [msg.aero_force[1].x, msg.aero_force[1].y, msg.aero_force[1].z]))
        assert np.allclose(origins[1], (links[1][0] + links[1][1]) / 2)


def test_rotation_quaternion_round_trip():
    """The viewer's reading of a message's quaternion and the model's quaternion of a
    rotation matrix (the one statement the markers use too) are inverse of each other."""
    from scipy.spatial.transform import Rotation

    from snake_glider_sim.model.frames import quaternion_from_matrix
    from snake_glider_sim.ros import viz

    for q in Rotation.random(50, random_state=1).as_quat():
        m = viz.quaternion_matrix(*q)
        assert np.allclose(m, Rotation.from_quat(q).as_matrix())
        back = quaternion_from_matrix(m)
        assert np.allclose(Rotation.from_quat(back).as_matrix(), m, atol=1e-12)


def _decode(bag, topics):
    from mcap_ros2.reader import read_ros2_messages

    from ros_helpers import bag_mcap

    out = {t: [] for t in topics}
    for m in read_ros2_messages(bag_mcap(bag), topics=topics):
        out[m.channel.topic].append(m.ros_msg)
    return out


def test_glide_records_markers_that_match_the_chain(tmp_path):
    from snake_glider_sim.model.parameters import Parameters

    bag = tmp_path / "bag"
    domain = new_domain()
    r = subprocess.run([sys.executable, "-m", "snake_glider_sim.ros2_run", "run",
                        "snake_glider_sim", "glide", "--duration", "1.5", "--output", str(bag),
                        "--no-rrd", "--domain-id", str(domain)], capture_output=True,
                       text=True, env=ros_env(domain), cwd=REPO, timeout=180)
    assert r.returncode == 0, (r.stdout, r.stderr)
    msgs = _decode(bag, ["/state", "/markers"])
    states = {(s.header.stamp.sec, s.header.stamp.nanosec): s for s in msgs["/state"]}
    arrays = msgs["/markers"]
    # 30 Hz of sim time over 1.5 s: t = 0 and one per 1/30 s interval (46 in all)
    assert 0.8 * 46 <= len(arrays) <= 46, len(arrays)
    times = [stamp(a.markers[0]) for a in arrays]
    assert all(b - a > 1 / 30 - 0.011 for a, b in zip(times, times[1:])), times
    p = Parameters()
    for a in arrays[::5]:
        key = (a.markers[0].header.stamp.sec, a.markers[0].header.stamp.nanosec)
        assert key in states  # each array carries the stamp of a recorded state
        s = states[key]
        links, normal = expected_geometry(s)
        by = {(m.ns, m.id): m for m in a.markers}
        assert all(m.header.frame_id == "world" and
                   (m.header.stamp.sec, m.header.stamp.nanosec) == key for m in a.markers)
        for k, (h, t, c) in enumerate(links):
            cube = by[("links", k)]
            assert cube.type == CUBE
            pos = cube.pose.position
            assert np.allclose([pos.x, pos.y, pos.z], (h + t) / 2, atol=1e-9)
            assert np.allclose([cube.scale.x, cube.scale.y, cube.scale.z],
                               [p.total_length / s.n_links, p.chord, p.depth], atol=1e-9)
            from scipy.spatial.transform import Rotation

            o = cube.pose.orientation
            R = Rotation.from_quat([o.x, o.y, o.z, o.w]).as_matrix()
            along = (h - t) / np.linalg.norm(h - t)
            assert np.allclose(R[:, 0], along, atol=1e-9)   # box length along the link
            assert np.allclose(R[:, 1], c, atol=1e-9)       # its width along the chord
            assert np.allclose(R[:, 2], normal, atol=1e-9)  # its depth along dorsal z
            arrow = by[("aero_force", k)]
            assert arrow.type == ARROW
            f = s.aero_force[k]
            start_, end = ([q.x, q.y, q.z] for q in arrow.points)
            assert np.allclose(np.subtract(end, start_), [f.x, f.y, f.z], atol=1e-9)
        dorsal = by[("dorsal", 0)]
        assert dorsal.type == TRIANGLE_LIST and len(dorsal.points) == 6 * s.n_links
        pts = np.array([[q.x, q.y, q.z] for q in dorsal.points]).reshape(s.n_links, 6, 3)
        for k, (h, t, c) in enumerate(links):
            up = normal * (p.depth / 2 + 0.0005)
            assert np.allclose(pts[k][0], h + p.chord / 2 * c + up, atol=1e-9)
            assert np.allclose(pts[k][2], t - p.chord / 2 * c + up, atol=1e-9)
        assert by[("head", 0)].type == SPHERE and by[("spine", 0)].type == LINE_STRIP
        head = by[("head", 0)].pose.position
        assert np.allclose([head.x, head.y, head.z], links[0][0], atol=1e-9)
        spine = [[q.x, q.y, q.z] for q in by[("spine", 0)].points]
        assert np.allclose(spine, [h for h, _, _ in links] + [links[-1][1]], atol=1e-9)
    trail = {(m.ns, m.id): m for m in arrays[-1].markers}[("trail", 0)]
    assert len(trail.points) == len(arrays)  # the head at every displayed state so far

    # Foxglove's own parsers (@foxglove/rosmsg, rosmsg2-serialization) read the markers.
    import json
    import shutil

    from ros_helpers import bag_mcap

    foxglove = os.path.join(REPO, "test", "foxglove")
    if shutil.which("node") is None or not os.path.isdir(os.path.join(foxglove, "node_modules")):
        pytest.fail("node and test/foxglove/node_modules are needed (make setup installs them)")
    r = subprocess.run(["node", os.path.join(foxglove, "decode.mjs"), bag_mcap(bag)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    out = json.loads(r.stdout)
    assert out["errors"] == [] and out["counts"]["/markers"] == len(arrays)
    first = out["sample"]["/markers"]["markers"]
    assert first[0]["ns"] == "links" and first[0]["header"]["frame_id"] == "world"
    assert first[0]["scale"]["y"] == pytest.approx(p.chord)


def _rrd_rows(path):
    """{entity: [(sim_time s, record batch row dict)]} of an .rrd (time-indexed rows)."""
    import rerun.chunk as rc

    rows = {}
    for chunk in rc.RrdReader(str(path)).store().stream():
        batch = chunk.to_record_batch()
        if "sim_time" not in batch.schema.names:
            continue
        import pyarrow as pa

        cols = {name: batch.column(name).to_pylist() for name in batch.schema.names
                if name not in ("sim_time", "log_time")}
        sim_ns = batch.column("sim_time").cast(pa.int64()).to_pylist()
        for i in range(batch.num_rows):
            t = sim_ns[i] * 1e-9
            rows.setdefault(str(chunk.entity_path), []).append(
                (t, {k: v[i] for k, v in cols.items()}))
    for v in rows.values():
        v.sort(key=lambda r: r[0])
    return rows


def _column(row, suffix):
    return next(v for k, v in row.items() if k.endswith(suffix))


def _cpu_ticks(pid):
    with open(f"/proc/{pid}/stat") as fh:
        fields = fh.read().rsplit(")", 1)[1].split()
    return int(fields[11]) + int(fields[12])  # utime + stime


def _until_idle(proc, quiet_s=0.5, timeout=30):
    """Until ``proc`` has used (almost) no CPU for ``quiet_s``: it has taken what was queued
    for it (on a loaded machine that can take a while); at most ``timeout`` s."""
    deadline = time.monotonic() + timeout
    last = _cpu_ticks(proc.pid)
    while time.monotonic() < deadline and proc.poll() is None:
        time.sleep(quiet_s)
        now = _cpu_ticks(proc.pid)
        if now - last <= 1:
            return
        last = now


def test_rerun_view_logs_live_and_starts_a_new_recording_on_reset(tmp_path):
    domain = new_domain()
    live = tmp_path / "live.rrd"
    env = ros_env(domain)
    log = open(tmp_path / "view.log", "w")
    view = subprocess.Popen([sys.executable, "-m", "snake_glider_sim.ros2_run", "run",
                             "snake_glider_sim", "rerun_view", "--save", str(live)],
                            stdout=log, stderr=subprocess.STDOUT, env=env, cwd=REPO)
    # The markers node and the recorder on the same runs: the markers start over too.
    markers = start("snake_glider_sim", "markers", {}, domain, tmp_path / "markers.log")
    bag = tmp_path / "bag"
    record = start("snake_glider_sim", "record", {"output": str(bag), "topics": "[markers]"},
                   domain, tmp_path / "record.log")
    sims = []
    mon = Monitor(domain)
    try:
        # Two simulator runs: n = 3 to 1 s, then (restarted: time back to 0) n = 4 to 0.5 s.
        for n, end in ((3, 1.0), (4, 0.5)):
            sim = start("snake_glider_sim", "sim", {
                "n_links": n, "real_time_factor": 0.0, "wait_for_command": "false",
                "min_subscribers": 3, "end_time_s": end}, domain,
                tmp_path / f"sim{n}.log")
            sims.append(sim)
            assert mon.spin_until(lambda s: s.n_links == n and stamp(s) >= end - 1e-9, 60), \
                open(tmp_path / f"sim{n}.log").read()[-2000:]
            time.sleep(0.5)
            assert stop(sim) == 0
        # (the view logs the states it has taken before it is stopped: on a loaded machine
        # it may still be working through the last run's)
        _until_idle(view)
    finally:
        mon.close()
        for sim in sims:
            stop(sim)
        code = stop(view)
        log.close()
        assert stop(markers) == 0 and stop(record) == 0
    arrays = _decode(bag, ["/markers"])["/markers"]
    links = [sum(m.ns == "links" for m in a.markers) for a in arrays]
    restart = links.index(4)
    assert set(links[:restart]) == {3} and set(links[restart:]) == {4}, links
    assert arrays[restart].markers[0].action == 3  # DELETEALL first, then the new chain
    assert not any(m.action == 3 for a in arrays[:restart] + arrays[restart + 1:]
                   for m in a.markers)
    assert stamp(arrays[restart].markers[0]) < 0.05
    trail = [m for m in arrays[restart].markers if m.ns == "trail"]
    assert trail == []  # the trail starts over (one point: no strip yet)
    text = open(tmp_path / "view.log").read()
    assert code == 0, text
    assert "logged" in text and "in 2 recording(s)" in text, text
    for n, path, sim_log in ((3, live, "sim3.log"), (4, tmp_path / "live_2.rrd", "sim4.log")):
        rows = _rrd_rows(path)
        chain = rows["/world/chain"]
        published = published_count(tmp_path / sim_log)
        assert 0.9 * published <= len(chain) <= published, (n, len(chain), published)
        times = [t for t, _ in chain]
        assert times[0] < 0.05 and times == sorted(times)  # its own recording from t = 0
        for (t, row), (t2, frame) in zip(chain[::10], rows["/world/glider"][::10]):
            assert t == t2
            pts = np.array(_column(row, "strips")[0])
            assert pts.shape == (n + 1, 3)  # only this run's chain
            com = (0.5 * (pts[:-1] + pts[1:])).mean(0)
            assert np.allclose(_column(frame, "translation")[0], com, atol=1e-5)
        body = rows["/world/glider/body"]
        assert len(body) == len(chain)
        assert len(_column(body[-1][1], "vertex_positions")) == 24 * n
        assert len(rows["/world/glider/aero_force"]) == len(chain)
        assert len(rows[f"/plots/angle_of_attack/link_{n}"]) == len(chain)


def _one_line_error(cmd, env, expect):
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=REPO, timeout=60)
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and expect in lines[0] and "Traceback" not in r.stderr, r.stderr


@pytest.mark.parametrize("args, expect", [
    (["--save", "out.txt"], "ending in .rrd"),
    (["--save", "/nonexistent/dir/out.rrd"], "no directory"),
    (["--connect", "http://127.0.0.1:9876"], "rerun+http://"),
    ([], "no display"),
    (["--serve", "--grpc-port", "0"], "a port is 1..65535"),
    (["--bogus"], "unrecognized arguments"),
])
def test_rerun_view_bad_arguments_give_one_line(args, expect):
    env = {k: v for k, v in ros_env(new_domain()).items()
           if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    _one_line_error([sys.executable, "-m", "snake_glider_sim.ros2_run", "run",
                     "snake_glider_sim", "rerun_view", *args], env, expect)


@pytest.mark.parametrize("param, expect", [
    ("rate_hz:=0.0", "rate_hz"), ("trail_length:=-1", "trail_length"),
    ("forces:=3", "forces must be true or false"),
])
def test_markers_bad_parameters_give_one_line(param, expect):
    _one_line_error([sys.executable, "-m", "snake_glider_sim.ros2_run", "run",
                     "snake_glider_sim", "markers", "--ros-args", "-p", param],
                    ros_env(new_domain()), expect)


def test_rerun_view_serve_binds_loopback_and_leaves_nothing(tmp_path):
    """--serve: the web viewer and its gRPC port on 127.0.0.1 only; SIGINT stops the rerun
    binary it started and frees both ports."""
    import socket

    socks = [socket.socket() for _ in range(2)]
    for s in socks:
        s.bind(("127.0.0.1", 0))
    grpc, web = (s.getsockname()[1] for s in socks)
    for s in socks:
        s.close()

    def listening():
        out = subprocess.run(["ss", "-ltnH"], capture_output=True, text=True).stdout
        return sorted(line.split()[3] for line in out.splitlines()
                      if int(line.split()[3].rsplit(":", 1)[1]) in (grpc, web))

    domain = new_domain()
    log = open(tmp_path / "view.log", "w")
    view = subprocess.Popen([sys.executable, "-m", "snake_glider_sim.ros2_run", "run",
                             "snake_glider_sim", "rerun_view", "--serve", "--grpc-port",
                             str(grpc), "--web-port", str(web)], stdout=log,
                            stderr=subprocess.STDOUT, env=ros_env(domain), cwd=REPO)
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and view.poll() is None and not (
                len(listening()) == 2 and "logging /state to web viewer on http://127.0.0.1"
                in open(tmp_path / "view.log").read()):
            time.sleep(0.2)
        assert listening() == sorted([f"127.0.0.1:{grpc}", f"127.0.0.1:{web}"]), \
            open(tmp_path / "view.log").read()
    finally:
        code = stop(view, signal.SIGINT)
        log.close()
    assert code == 0, open(tmp_path / "view.log").read()
    assert listening() == []
