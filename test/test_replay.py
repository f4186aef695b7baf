"""replay: the committed example recording into Rerun; bad files give a one-line error."""
import os
import subprocess
import sys

import pytest

from ros_helpers import REPO, ros_env

EXAMPLE = os.path.join(REPO, "bags", "example", "lqr_n3_3s.mcap")


def run_replay(*args):
    return subprocess.run([sys.executable, "-m", "snake_glider_sim.ros2_run", "run",
                           "snake_glider_sim", "replay", *args], capture_output=True, text=True,
                          env=ros_env(0), timeout=300, cwd=REPO)


def entities(rrd):
    import rerun.chunk as rc

    rows = {}
    for chunk in rc.RrdReader(rrd).store().stream():
        rows[str(chunk.entity_path)] = rows.get(str(chunk.entity_path), 0) + chunk.num_rows
    return rows


def test_example_recording_replays(tmp_path):
    out = tmp_path / "example.rrd"
    r = run_replay(EXAMPLE, "--output", str(out))
    assert r.returncode == 0, r.stderr
    n = int(r.stdout.split("replay: ")[1].split()[0])
    assert n >= 301  # 3 s at 100 Hz
    rows = entities(str(out))
    assert rows["/world/chain"] == n and rows["/plots/angles/roll"] == n
    assert rows["/plots/joints/joint_2/angle"] == n


@pytest.mark.parametrize("kind", ["missing", "empty", "not_mcap", "truncated"])
def test_bad_files_give_clear_errors(tmp_path, kind):
    path = tmp_path / "bad.mcap"
    if kind == "empty":
        path.write_bytes(b"")
    elif kind == "not_mcap":
        path.write_text("hello, this is not a recording\n")
    elif kind == "truncated":
        data = open(EXAMPLE, "rb").read()
        path.write_bytes(data[: len(data) // 2])
    r = run_replay(str(path), "--output", str(tmp_path / "out.rrd"))
    assert "Traceback" not in r.stderr, r.stderr
    if kind == "truncated":
        # Partial replay with a warning: the chunks before the cut are readable.
        assert r.returncode == 0, r.stderr
        assert "warning" in r.stderr and "damaged" in r.stderr
    else:
        assert r.returncode == 2
        expected = {"missing": "no such file", "empty": "file is empty",
                    "not_mcap": "not an MCAP file"}[kind]
        assert expected in r.stderr


def test_file_without_chain_states(tmp_path):
    from mcap.writer import Writer

    path = tmp_path / "other.mcap"
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start(profile="ros2")
        sid = w.register_schema("foo/msg/Bar", "ros2msg", b"int32 x\n")
        cid = w.register_channel("/bar", "cdr", sid)
        w.add_message(cid, 0, b"\x00\x01\x00\x00\x05\x00\x00\x00", 0)
        w.finish()
    r = run_replay(str(path))
    assert r.returncode == 2 and "no snake_glider_msgs/msg/ChainState" in r.stderr
