"""Attacks on replay (MCAP bag -> Rerun .rrd) and the live viewer rerun_view (issue #18):
damaged chunks, states that would make the drawing huge, hostile names and counts, outputs
that exist or are links, a full disk, a viewer that is not there or goes away.

Real processes and real files, read back with real readers (mcap, rerun's RrdReader).
"""
import os
import shutil
import signal
import socket
import struct
import subprocess
import sys
import time

import pytest

from ros_helpers import REPO, new_domain, ros_env, start, stop

EXAMPLE = os.path.join(REPO, "bags", "example", "lqr_n3_3s")
EXAMPLE_MCAP = os.path.join(EXAMPLE, "lqr_n3_3s_0.mcap")
CHAIN_STATE = "snake_glider_msgs/msg/ChainState"
#: An error or warning line: names in it are quoted to ~100 characters (bag.quote).
MAX_LINE = 1000


def run_replay(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "snake_glider_sim.ros2_run", "run",
                           "snake_glider_sim", "replay", *map(str, args)],
                          capture_output=True, text=True, env=ros_env(0), timeout=timeout,
                          cwd=REPO)


def lines(text):
    return [ln for ln in text.splitlines() if ln.strip()]


def one_error_line(r, code=2):
    assert r.returncode == code, (r.returncode, r.stdout[-2000:], r.stderr[-2000:])
    assert "Traceback" not in r.stderr, r.stderr[-3000:]
    err = lines(r.stderr)
    assert len(err) == 1 and err[0].startswith("replay: error:"), r.stderr[-3000:]
    assert len(err[0]) < MAX_LINE, len(err[0])
    return err[0]


def rrd_rows(rrd):
    """{entity path: [row, ...]} of an .rrd, read with rerun's own reader."""
    import rerun.chunk as rc

    rows = {}
    for chunk in rc.RrdReader(str(rrd)).store().stream():
        batch = chunk.to_record_batch()
        cols = {name: batch.column(name).to_pylist() for name in batch.schema.names
                if name not in ("sim_time", "log_time")}  # (times: not needed here)
        rows.setdefault(str(chunk.entity_path), []).extend(
            {k: v[i] for k, v in cols.items()} for i in range(batch.num_rows))
    return rows


def strip_points(rows, entity="/world/chain"):
    """Every point of the line strips logged on ``entity``."""
    out = []
    for row in rows.get(entity, []):
        for key, value in row.items():
            if key.endswith("strips") and value:
                for strip in value:
                    out.extend(strip)
    return out


def state_messages():
    """[(log_time, publish_time, data)] of the example's /state channel, and its schema."""
    from mcap.reader import make_reader

    with open(EXAMPLE_MCAP, "rb") as fh:
        reader = make_reader(fh)
        schema = next(s for s in reader.get_summary().schemas.values() if s.name == CHAIN_STATE)
        msgs = [(m.log_time, m.publish_time, m.data)
                for _, _, m in reader.iter_messages(topics=["/state"])]
    return msgs, schema


def write_mcap(path, topics, messages, schema_name=CHAIN_STATE, schema_data=None,
               chunk_size=1 << 20):
    """An MCAP (mcap's own writer, ros2 profile) with ``topics`` (each a ChainState channel
    unless ``schema_name`` says otherwise) and ``messages`` [(topic index, log, pub, data)]."""
    from mcap.writer import Writer

    _, schema = state_messages()
    with open(path, "wb") as fh:
        w = Writer(fh, chunk_size=chunk_size)
        w.start(profile="ros2")
        sid = w.register_schema(schema_name, "ros2msg", schema_data or schema.data)
        cids = [w.register_channel(t, "cdr", sid) for t in topics]
        for k, log, pub, data in messages:
            w.add_message(cids[k], log, data, pub)
        w.finish()


def mutated(data, change):
    """A ChainState message's bytes after ``change(msg)`` (rclpy's own (de)serialiser)."""
    from rclpy.serialization import deserialize_message, serialize_message
    from snake_glider_msgs.msg import ChainState

    msg = deserialize_message(data, ChainState)
    change(msg)
    return serialize_message(msg)


# --- 1. a chunk whose data changed with its CRC left stale ---------------------------------

def test_chunk_with_stale_crc_is_skipped_and_counted(tmp_path):
    """Bytes of one message inside a chunk of a real recorded bag changed (its head 1000 m
    off), the chunk's CRC left as it was: replay skips that chunk with a warning that counts
    it, and draws nothing of the changed value (mcap's own CRC check agrees: damaged)."""
    from mcap.records import Chunk, Message
    from mcap.stream_reader import StreamReader, breakup_chunk
    from mcap_ros2.decoder import DecoderFactory

    bag = tmp_path / "lqr_n3_3s"
    shutil.copytree(EXAMPLE, bag)
    mcap = bag / "lqr_n3_3s_0.mcap"
    raw = bytearray(mcap.read_bytes())
    msgs, schema = state_messages()
    # A message of the fifth chunk (of 11): its head x, as the file stores it.
    with open(EXAMPLE_MCAP, "rb") as fh:
        chunks = [r for r in StreamReader(fh, emit_chunks=True).records if isinstance(r, Chunk)]
    assert len(chunks) > 5 and chunks[4].compression == "" and chunks[4].uncompressed_crc
    from mcap.reader import make_reader

    with open(EXAMPLE_MCAP, "rb") as fh:
        state_id, = [c.id for c in make_reader(fh).get_summary().channels.values()
                     if c.topic == "/state"]
    in_chunk = [r for r in breakup_chunk(chunks[4])
                if isinstance(r, Message) and r.channel_id == state_id]
    target = in_chunk[len(in_chunk) // 2].data
    x = DecoderFactory().decoder_for("cdr", schema)(target).link_points[0].x
    at = raw.find(target)
    assert at > 0 and raw.find(target, at + 1) < 0
    inner = target.find(struct.pack("<d", x))
    assert inner > 0
    raw[at + inner:at + inner + 8] = struct.pack("<d", x + 1000.0)
    mcap.write_bytes(bytes(raw))
    # the damage is real: mcap's reader with CRC checks refuses the chunk
    with open(mcap, "rb") as fh, pytest.raises(Exception, match="crc"):
        list(make_reader(fh, validate_crcs=True).iter_messages())

    out = tmp_path / "out.rrd"
    r = run_replay(bag, "--output", out)
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    warn = lines(r.stderr)
    assert len(warn) == 1 and warn[0].startswith("replay: warning:"), r.stderr
    assert "1 damaged chunk" in warn[0] and "CRC" in warn[0], warn[0]
    n = int(r.stdout.split("replay: ")[1].split()[0])
    assert n == len(msgs) - len(in_chunk), (n, len(msgs), len(in_chunk))
    rows = rrd_rows(out)
    assert len(rows["/world/chain"]) == n
    far = [p for p in strip_points(rows) if abs(p[0] - x) > 500.0]
    assert far == [], far[:3]  # the changed value is not drawn


# --- 2. values that would make the drawing allocate without bound ---------------------------

def _example_with(tmp_path, change, which=(150,)):
    """A copy of the example's states with ``change`` applied to the messages ``which``."""
    msgs, _ = state_messages()
    path = tmp_path / "crafted.mcap"
    write_mcap(path, ["/state"], [(0, log, pub, mutated(d, change) if k in which else d)
                                  for k, (log, pub, d) in enumerate(msgs)])
    return path, len(msgs)


def _move(offset):
    def change(msg):
        for p in msg.link_points:
            p.x += offset
    return change


@pytest.mark.parametrize("offset", [1e7, 1e12])
def test_far_state_draws_a_bounded_ground(tmp_path, offset):
    """One state 1e7 m away (a long fall could get there: drawn, the ground grid coarser) or
    1e12 m away (no glide: not drawn, counted in the warning). Before: replay tried to
    allocate a ground grid of 1 m cells over the whole extent (7.28 TiB) and died."""
    from snake_glider_sim.ros import viz

    path, total = _example_with(tmp_path, _move(offset))
    out = tmp_path / "out.rrd"
    r = run_replay(path, "--output", out)
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr[-3000:]
    n = int(r.stdout.split("replay: ")[1].split()[0])
    if offset > 1e8:
        warn = lines(r.stderr)
        assert n == total - 1 and len(warn) == 1 and "1 messages" in warn[0], r.stderr
    else:
        assert n == total and r.stderr.strip() == "", r.stderr
    rows = rrd_rows(out)
    ground = rows["/world/ground"]
    assert len(ground) == 1
    strips = [s for key, v in ground[0].items() if key.endswith("strips") for s in v]
    assert 4 <= len(strips) <= 2 * viz.MAX_GRID_LINES, len(strips)
    xs = [p[0] for s in strips for p in s]
    if offset < 1e8:
        assert max(xs) >= offset  # the ground reaches under the far state


def test_huge_joint_name_is_not_an_entity_path(tmp_path):
    """A state whose joint name is 1 MB (each joint name becomes plots/joints/NAME/...): not
    drawn, counted; no entity path of the .rrd is longer than a plain name."""
    def change(msg):
        msg.joint_names = ["j" * 1_000_000] + list(msg.joint_names[1:])

    path, total = _example_with(tmp_path, change, which=(10, 20))
    out = tmp_path / "out.rrd"
    r = run_replay(path, "--output", out)
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr[-3000:]
    warn = lines(r.stderr)
    assert len(warn) == 1 and "2 messages" in warn[0] and len(warn[0]) < MAX_LINE, warn
    assert int(r.stdout.split("replay: ")[1].split()[0]) == total - 2
    import rerun.chunk as rc

    paths = {str(c.entity_path) for c in rc.RrdReader(str(out)).store().stream()}
    assert max(len(p) for p in paths) < 200, max(paths, key=len)[:200]


def test_many_state_topics_give_a_bounded_error(tmp_path):
    """65000 channels named <ns>/state: 'several state topics' names three and counts the
    rest (before: a 964 KB line)."""
    msgs, _ = state_messages()
    path = tmp_path / "many.mcap"
    topics = [f"/r{k}/state" for k in range(65000)]
    write_mcap(path, topics, [(0, msgs[0][0], msgs[0][1], msgs[0][2])])
    line = one_error_line(run_replay(path, "--output", tmp_path / "out.rrd"))
    assert "several state topics" in line and "and 64997 more" in line, line
    assert not (tmp_path / "out.rrd").exists()


@pytest.mark.parametrize("what", ["topic", "type"])
def test_huge_names_give_a_bounded_error(tmp_path, what):
    """A 5 MB topic name (ending in /state) or a 5 MB type name: the error quotes 100
    characters of it and says how long it is (before: a 5 MB line)."""
    msgs, _ = state_messages()
    path = tmp_path / "huge.mcap"
    huge = "/" + "x" * 5_000_000 + "/state"
    write_mcap(path, [huge if what == "topic" else "/state"],
               [(0, msgs[0][0], msgs[0][1], msgs[0][2])],
               schema_name="foo/msg/Bar" if what == "topic" else "x/msg/" + "Y" * 5_000_000,
               schema_data=b"int32 x\n")
    line = one_error_line(run_replay(path, "--output", tmp_path / "out.rrd"))
    assert "cannot be replayed" in line and "characters)" in line, line


# --- 3. the output: an existing file, a symbolic link, a full disk ---------------------------

@pytest.mark.parametrize("case", ["exists", "symlink", "symlink_overwrite", "dangling_symlink",
                                  "dev_full"])
def test_replay_refuses_existing_output_and_links(tmp_path, case):
    precious = tmp_path / "precious.rrd"
    precious.write_text("an older replay")
    out = {"exists": precious, "symlink": tmp_path / "link.rrd",
           "symlink_overwrite": tmp_path / "link.rrd", "dangling_symlink": tmp_path / "d.rrd",
           "dev_full": "/dev/full"}[case]
    (tmp_path / "link.rrd").symlink_to(precious)
    (tmp_path / "d.rrd").symlink_to(tmp_path / "nowhere.rrd")
    extra = ["--overwrite"] if case == "symlink_overwrite" else []
    line = one_error_line(run_replay(EXAMPLE, "--output", out, *extra))
    expect = {"exists": "exists; choose another name or pass --overwrite",
              "dev_full": "exists"}.get(case, "is a symbolic link")
    assert expect in line, line
    assert precious.read_text() == "an older replay"
    assert os.readlink(tmp_path / "link.rrd") == str(precious)
    assert not (tmp_path / "nowhere.rrd").exists()
    assert sorted(os.listdir(tmp_path)) == ["d.rrd", "link.rrd", "precious.rrd"]


def test_replay_overwrite_replaces_a_file(tmp_path):
    out = tmp_path / "old.rrd"
    out.write_text("an older replay")
    r = run_replay(EXAMPLE, "--output", out, "--overwrite")
    assert r.returncode == 0, r.stderr
    n = int(r.stdout.split("replay: ")[1].split()[0])
    assert len(rrd_rows(out)["/world/chain"]) == n
    assert os.listdir(tmp_path) == ["old.rrd"]  # no partial file left


@pytest.fixture
def small_tmpfs(tmp_path):
    """A 256 KiB tmpfs (the example's .rrd is ~1 MB), unmounted afterwards."""
    where = tmp_path / "small"
    where.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(where)],
                       capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs for the full-disk case: {r.stderr.strip()}")
    try:
        yield where
    finally:
        subprocess.run(["umount", str(where)], check=False)


@pytest.mark.parametrize("overwrite", [False, True], ids=["new", "overwrite"])
def test_full_disk_gives_one_line_and_leaves_nothing(small_tmpfs, overwrite):
    """ENOSPC while the .rrd is written: one line, exit 1, the partial file removed, an
    existing output (--overwrite) left as it was (before: a traceback, a partial .rrd)."""
    out = small_tmpfs / "out.rrd"
    if overwrite:
        out.write_text("an older replay")
    r = run_replay(EXAMPLE, "--output", out, *(["--overwrite"] if overwrite else []))
    line = one_error_line(r, code=1)
    assert "No space left on device" in line and "removed" in line, line
    assert os.listdir(small_tmpfs) == (["out.rrd"] if overwrite else [])
    if overwrite:
        assert out.read_text() == "an older replay"


# --- 4. rerun_view: a viewer that is not there, or goes away ----------------------------------

def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_for(cond, timeout, what, proc=None, log=None):
    deadline = time.monotonic() + timeout
    while not cond():
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"exited ({proc.returncode}) before {what}: "
                                 f"{open(log).read()[-3000:] if log else ''}")
        if time.monotonic() > deadline:
            raise AssertionError(f"no {what} within {timeout} s: "
                                 f"{open(log).read()[-3000:] if log else ''}")
        time.sleep(0.2)


def _group_alive(pgid):
    try:
        os.killpg(pgid, 0)
        return True
    except ProcessLookupError:
        return False


def _start_view(tmp_path, domain, url):
    log_path = tmp_path / "view.log"
    log = open(log_path, "w")
    view = subprocess.Popen([sys.executable, "-m", "snake_glider_sim.ros2_run", "run",
                             "snake_glider_sim", "rerun_view", "--connect", url],
                            stdout=log, stderr=subprocess.STDOUT, env=ros_env(domain),
                            cwd=REPO, start_new_session=True)
    log.close()
    return view, log_path


def _start_sim(tmp_path, domain):
    return start("snake_glider_sim", "sim", {
        "n_links": 3, "real_time_factor": 1.0, "wait_for_command": "false",
        "min_subscribers": 1, "end_time_s": 1e4}, domain, tmp_path / "sim.log")


def _stop_view(view, sig, log_path):
    """Send ``sig``; wait (generously) for the exit; the group is gone afterwards. Returns
    (exit code, what it printed after the signal)."""
    before = len(open(log_path).read())
    view.send_signal(sig)
    try:
        code = view.wait(timeout=60)
    except subprocess.TimeoutExpired:
        os.killpg(view.pid, signal.SIGKILL)
        view.wait()
        raise AssertionError(f"rerun_view ignored {sig.name} for 60 s: "
                             f"{open(log_path).read()[-3000:]}") from None
    finally:
        if _group_alive(view.pid):
            os.killpg(view.pid, signal.SIGKILL)
    _wait_for(lambda: not _group_alive(view.pid), 30, "end of the process group")
    return code, open(log_path).read()[before:]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_rerun_view_stops_while_connecting_to_a_dead_url(tmp_path, sig):
    """--connect to a port where nothing listens, states coming: it says it is connecting,
    and SIGINT / SIGTERM stop it (one line, no traceback, nothing left running). Before: it
    printed nothing and ignored both (needed SIGKILL)."""
    domain = new_domain()
    url = f"rerun+http://127.0.0.1:{free_port()}/proxy"
    view, log_path = _start_view(tmp_path, domain, url)
    sim = _start_sim(tmp_path, domain)
    try:
        # (states reach the view: it would now be connecting to the dead URL)
        _wait_for(lambda: "first state received" in open(log_path).read()
                  or "recording 1" in open(log_path).read(), 180, "first state", view,
                  log_path)
        text = open(log_path).read()
        assert f"connecting to {url}" in text and "nothing listens" in text, text
        code, after = _stop_view(view, sig, log_path)
    finally:
        stop(sim)
        if view.poll() is None:
            os.killpg(view.pid, signal.SIGKILL)
            view.wait()
    assert code in (0, 128 + sig), (code, after)
    assert "Traceback" not in open(log_path).read(), open(log_path).read()[-3000:]
    assert len(lines(after)) == 1 and after.startswith("rerun_view: logged 0 states"), after
    assert "not drawn (no viewer on" in after, after


def test_rerun_view_survives_its_viewer_closing(tmp_path):
    """The viewer (a rerun gRPC server of our own) goes away while states come: rerun_view
    says so, keeps running, and Ctrl-C then ends it in one line, exit 0 (before: a
    traceback, exit 1)."""
    from snake_glider_sim.ros.rerun_env import analytics_off_env, rerun_binary

    domain, port = new_domain(), free_port()
    server = subprocess.Popen([rerun_binary(), "--serve-grpc", "--bind", "127.0.0.1", "--port",
                               str(port)], env=analytics_off_env(ros_env(domain)),
                              stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL, process_group=0)
    view = sim = None
    try:
        def listens():
            with socket.socket() as s:
                return s.connect_ex(("127.0.0.1", port)) == 0
        _wait_for(listens, 60, "rerun server", server)
        view, log_path = _start_view(tmp_path, domain, f"rerun+http://127.0.0.1:{port}/proxy")
        sim = _start_sim(tmp_path, domain)
        _wait_for(lambda: "recording 1" in open(log_path).read(), 180, "recording 1", view,
                  log_path)
        os.killpg(server.pid, signal.SIGKILL)  # the viewer's window closed
        server.wait()
        _wait_for(lambda: "is gone" in open(log_path).read(), 60, "'viewer gone'", view,
                  log_path)
        assert view.poll() is None
        code, after = _stop_view(view, signal.SIGINT, log_path)
    finally:
        if sim is not None:
            stop(sim)
        if view is not None and view.poll() is None:
            os.killpg(view.pid, signal.SIGKILL)
            view.wait()
        if server.poll() is None:
            os.killpg(server.pid, signal.SIGKILL)
            server.wait()
    assert code == 0, (code, after)
    assert "Traceback" not in open(log_path).read(), open(log_path).read()[-3000:]
    assert len(lines(after)) == 1 and after.startswith("rerun_view: logged "), after
    assert "in 1 recording(s)" in after, after
