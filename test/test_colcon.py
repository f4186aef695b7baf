"""A colcon workspace (issues #9 item 3, #19 item 2): the README's colcon steps, run as
written (the block between its ``colcon-steps`` markers; the clone replaced by a copy of
this working tree) in a fresh workspace from a login shell's environment: ``make setup``
creates the underlay, colcon builds the three packages (snake_glider_msgs, snake_glider_sim,
snake_glider_control) and writes nothing into the source tree, and after
``source install/setup.bash`` the simulator and the LQR controller run from the install
space with ``ros2 run``. The first start from the install compiles the kernels and says so;
a SIGTERM then stops it at once with one line; the next start glides."""
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from ros_helpers import REPO, Monitor, new_domain, ros_env, stamp, stop

pytestmark = pytest.mark.ros

#: colcon's crawl stops at the first package.xml (the root: snake_glider_sim), so the two
#: packages inside it are named as base paths of their own (as the README's steps do).
COLCON_PATHS = ["--base-paths", "src", "src/snake_glider/msg_defs",
                "src/snake_glider/snake_glider_control"]


def readme_colcon_steps():
    """The shell lines of the README's colcon steps (between its markers), comments cut."""
    with open(os.path.join(REPO, "README.md")) as fh:
        text = fh.read()
    block = text.split("<!-- colcon-steps: begin -->")[1].split("<!-- colcon-steps: end -->")[0]
    body = block.split("```bash\n")[1].split("```")[0]
    return [line.split("  #")[0].strip() for line in body.splitlines() if line.strip()]
PACKAGES = {"snake_glider_msgs": ("src/snake_glider/msg_defs", "ros.ament_cmake"),
            "snake_glider_sim": ("src/snake_glider", "ros.ament_python"),
            "snake_glider_control": ("src/snake_glider/snake_glider_control", "ros.ament_python")}
PYVER = "python%d.%d" % sys.version_info[:2]


def _tree(root, skip=()):
    """path -> (size, mtime_ns) of every file and folder under root, but those under the
    folders ``skip`` (relative to root)."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(root):
        if os.path.relpath(dirpath, root) in skip:
            dirnames[:] = filenames[:] = []
        for name in dirnames + filenames:
            p = os.path.join(dirpath, name)
            if os.path.relpath(p, root) in skip:
                continue
            st = os.lstat(p)
            out[os.path.relpath(p, root)] = (st.st_size if name in filenames else 0,
                                             st.st_mtime_ns)
    return out


def _copy_repo(dest):
    """The repository as a clone would have it: tracked and not-ignored files (no .venv,
    build/, *.egg-info, __pycache__)."""
    files = subprocess.run(["git", "ls-files", "-z", "--cached", "--others",
                            "--exclude-standard"], cwd=REPO, check=True,
                           capture_output=True).stdout.decode().split("\0")
    for rel in filter(None, files):
        src = os.path.join(REPO, rel)
        if os.path.isfile(src):  # (a file deleted in the work tree is still "cached")
            os.makedirs(os.path.dirname(os.path.join(dest, rel)), exist_ok=True)
            shutil.copy2(src, os.path.join(dest, rel))


def _user_env(tmp_path, domain):
    """A login shell's environment: no venv, no ROS variables but the test's own."""
    env = {"PATH": "/usr/local/bin:/usr/bin:/bin", "HOME": str(tmp_path / "home"),
           "LANG": "C.UTF-8", "COLCON_HOME": str(tmp_path / "colcon_home"),
           "PIP_DISABLE_PIP_VERSION_CHECK": "1"}
    # (the machine's package index settings and proxies, as the user's shell has them)
    env.update({k: v for k, v in os.environ.items()
                if k.startswith("PIP_") or k.lower() in ("http_proxy", "https_proxy",
                                                         "no_proxy")})
    # private domain, localhost only, logs in the project, no analytics. Not
    # FASTDDS_DEFAULT_PROFILES_FILE: the nodes must find the installed copy of the profile.
    env.update({k: ros_env(domain)[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE",
                                                "ROS_LOG_DIR", "SNAKE_GLIDER_RERUN_HOME")})
    return env


def _bash(script, cwd, env, timeout, log):
    with open(log, "w") as fh:
        r = subprocess.run(["bash", "-c", script], cwd=cwd, env=env, stdout=fh,
                           stderr=subprocess.STDOUT, timeout=timeout)
    with open(log) as fh:
        text = fh.read()
    assert r.returncode == 0, f"{script!r} failed ({r.returncode}):\n{text[-4000:]}"
    return text


def _processes_under(path):
    """pids of processes whose command line mentions path (ours: the tmp workspace)."""
    found = []
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            with open(f"/proc/{pid}/cmdline", "rb") as fh:
                if str(path).encode() in fh.read():
                    found.append(int(pid))
        except OSError:
            pass
    return found


def test_colcon_workspace_builds_all_packages_and_glides(tmp_path):
    from snake_glider_sim import ament_layout

    t_start = time.monotonic()
    steps = readme_colcon_steps()
    assert steps[0] == "mkdir -p ws/src && cd ws && git clone <this repository> src/snake_glider"
    assert steps[-1].startswith("ros2 run snake_glider_sim sim &")
    setup_line, underlay_line, build_line, install_line = steps[1:-1]
    assert build_line == "colcon build " + " ".join(COLCON_PATHS)

    ws = tmp_path / "ws"
    src = ws / "src" / "snake_glider"
    _copy_repo(src)  # (the clone of steps[0])
    domain = new_domain()
    env = _user_env(tmp_path, domain)
    # -- the underlay: make setup (the venv, its wheels, the interfaces, local_setup.bash)
    _bash(setup_line, ws, env, 1200, tmp_path / "setup.log")
    t_setup = time.monotonic()
    underlay = src / ".venv"
    # (the underlay is a venv in the source tree: colcon's Python writes its own bytecode
    # there, as it would in /opt/ros; the rest of the tree must stay as it is)
    venv = os.path.join("snake_glider", ".venv")
    before = _tree(ws / "src", skip=(venv,))
    # -- build: one command (colcon and ros2 come from the sourced underlay)
    _bash(f"{underlay_line} && {build_line}", ws, env, 300, tmp_path / "build.log")
    paths = " ".join(COLCON_PATHS)
    listed = _bash(f"{underlay_line} && colcon list {paths}", ws, env, 60,
                   tmp_path / "list.log")
    print(f"colcon list:\n{listed}", end="")
    rows = {tuple(line.split("\t")) for line in listed.splitlines() if line.strip()}
    assert rows == {(name, path, f"({kind})") for name, (path, kind) in PACKAGES.items()}
    t_built = time.monotonic()

    # colcon wrote only build/ install/ log/ of the workspace: the source tree is unchanged
    # (no *.egg-info, __pycache__, build folder in it)
    after = _tree(ws / "src", skip=(venv,))
    assert after == before, sorted(set(after.items()) ^ set(before.items()))[:10]
    assert sorted(os.listdir(ws)) == ["build", "install", "log", "src"]

    # each package complete in its own prefix; snake_glider_control installed once
    inst = ws / "install"
    site = f"lib/{PYVER}/site-packages"
    for name in PACKAGES:
        assert (inst / name / "share/ament_index/resource_index/packages" / name).is_file()
        assert (inst / name / "share" / name / "package.xml").is_file()
    for exe in ament_layout.EXECUTABLES["snake_glider_sim"]:
        assert os.access(inst / "snake_glider_sim/lib/snake_glider_sim" / exe, os.X_OK), exe
    for exe in ament_layout.EXECUTABLES["snake_glider_control"]:
        assert os.access(inst / "snake_glider_control/lib/snake_glider_control" / exe,
                         os.X_OK), exe
    assert (inst / "snake_glider_control" / site / "snake_glider_control/controllers.py").is_file()
    assert not (inst / "snake_glider_sim" / site / "snake_glider_control").exists()
    assert not (inst / "snake_glider_sim/lib/snake_glider_sim/ros2").exists()
    assert (inst / "snake_glider_sim" / site / "snake_glider_sim/data/fastdds_localhost.xml").is_file()
    assert (inst / "snake_glider_msgs" / site / "snake_glider_msgs/msg/_chain_state.py").is_file()

    # -- a shell that sourced install/setup.bash (which chains the venv underlay)
    assert install_line == "source install/setup.bash"
    setup = f"cd {ws} && {install_line}"
    where = _bash(
        f"{setup} && python -c 'import snake_glider_msgs.msg as m, snake_glider_sim as s, "
        f"snake_glider_control as c; print(m.__file__); print(s.__file__); print(c.__file__)' "
        f"&& command -v ros2 && printenv AMENT_PREFIX_PATH",
        ws, env, 60, tmp_path / "where.log").split()
    assert where[0].startswith(f"{inst}/snake_glider_msgs/{site}/"), where
    assert where[1].startswith(f"{inst}/snake_glider_sim/{site}/"), where
    assert where[2].startswith(f"{inst}/snake_glider_control/{site}/"), where
    assert where[3] == str(underlay / "bin" / "ros2")  # (make setup writes it, any pip)
    assert not (underlay / "lib" / "snake_glider_sim" / "ros2").exists()
    assert where[4].split(":") == [str(inst / "snake_glider_control"),
                                   str(inst / "snake_glider_sim"),
                                   str(inst / "snake_glider_msgs"), str(underlay)]

    def ros2_run(package, exe, params, log):
        args = " ".join(f"-p {k}:={v}" for k, v in params.items())
        # exec: the shell becomes ros2, which execs the node: the pid is the node's
        return subprocess.Popen(
            ["bash", "-c", f"{setup} && exec ros2 run {package} {exe} --ros-args {args}"],
            cwd=ws, env=env, stdout=open(log, "w"), stderr=subprocess.STDOUT)

    # -- the first start from the install compiles the kernels, and says so; SIGTERM stops it
    first = ros2_run("snake_glider_sim", "sim", {}, tmp_path / "first.log")
    t0 = time.monotonic()
    while "compiling the model's kernels" not in (tmp_path / "first.log").read_text() and \
            first.poll() is None and time.monotonic() - t0 < 120:
        time.sleep(0.1)
    assert "compiling the model's kernels" in (tmp_path / "first.log").read_text(), \
        (tmp_path / "first.log").read_text()[-2000:]
    time.sleep(2.0)  # (well inside the compilation)
    first.send_signal(signal.SIGTERM)
    t_signal = time.monotonic()
    assert first.wait(timeout=60) == 128 + signal.SIGTERM, (tmp_path / "first.log").read_text()
    stopped_in = time.monotonic() - t_signal
    text = (tmp_path / "first.log").read_text()
    assert text.strip().splitlines()[-1] == "interrupted by SIGTERM during start-up", text
    # (a signal is handled between two bytecodes: LLVM may be inside one long call)
    assert "Traceback" not in text and stopped_in < 30, (stopped_in, text)

    sim = ros2_run("snake_glider_sim", "sim", {"real_time_factor": 0.0, "lockstep": "true",
                                               "min_subscribers": 1}, tmp_path / "sim.log")
    lqr = ros2_run("snake_glider_control", "lqr", {}, tmp_path / "lqr.log")
    mon = Monitor(domain)
    try:
        reached = mon.spin_until(lambda m: stamp(m) >= 8.0, 600)
        logs = "".join(open(tmp_path / f).read()[-1500:] for f in ("sim.log", "lqr.log"))
        assert reached, f"no glide to 8 s from the install space:\n{logs}"
        compiled = re.search(r"kernels ready in ([0-9.]+) s", open(tmp_path / "sim.log").read())
        assert compiled, logs  # (compiled now: the SIGTERM's start was cut short)
        print(f"kernels compiled in the install space in {compiled.group(1)} s; SIGTERM "
              f"during compilation stopped the first start in {stopped_in:.1f} s")
        # the processes run the install space's files, the message libraries included
        for proc, exe in ((sim, "snake_glider_sim/lib/snake_glider_sim/sim"),
                          (lqr, "snake_glider_control/lib/snake_glider_control/lqr")):
            with open(f"/proc/{proc.pid}/cmdline", "rb") as fh:
                assert str(inst / exe).encode() in fh.read()
            with open(f"/proc/{proc.pid}/maps") as fh:
                libs = {line.split()[-1] for line in fh if "snake_glider_msgs" in line}
            assert libs and all(p.startswith(f"{inst}/snake_glider_msgs/") for p in libs), libs
        first, last = mon.states[0], mon.states[-1]
        print(f"glide: {len(mon.states)} states seen, t {stamp(first):.2f} -> {stamp(last):.2f} s,"
              f" (phi, psi) {np.degrees(first.euler[:2]).round(2)} -> "
              f"{np.degrees(last.euler[:2]).round(3)} deg")
        assert last.status == 0
        # commands are applied (the joint torques are the controller's, not zero) ...
        assert any(np.abs(m.joint_effort).max() > 1e-6 for m in mon.states)
        # ... and the chain converges to the fixed point from the 30/40 deg perturbation
        assert max(abs(math.degrees(first.euler[0])), abs(math.degrees(first.euler[1]))) > 10
        assert max(abs(math.degrees(last.euler[0])), abs(math.degrees(last.euler[1]))) < 1.0
    finally:
        mon.close()
        rc_lqr, rc_sim = stop(lqr), stop(sim)
    assert (rc_lqr, rc_sim) == (0, 0), (rc_lqr, rc_sim)
    deadline = time.monotonic() + 5
    while _processes_under(ws) and time.monotonic() < deadline:
        time.sleep(0.1)
    left = _processes_under(ws)
    for pid in left:
        os.kill(pid, signal.SIGKILL)
    assert not left, f"left running: {left}"
    print(f"make setup {t_setup - t_start:.1f} s, colcon build {t_built - t_setup:.1f} s, "
          f"total {time.monotonic() - t_start:.1f} s")
