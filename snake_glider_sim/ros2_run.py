"""A minimal ``ros2`` command: only ``ros2 run PKG EXE [args...]``, as ros2cli does it.

If a real ros2cli is installed (another ``ros2`` on PATH), every call is handed to it.
Otherwise the package prefix is looked up in the ament index (AMENT_PREFIX_PATH, default:
this interpreter's prefix) and ``<prefix>/lib/<PKG>/<EXE>`` is executed with the remaining
arguments (``--ros-args ...`` passes through untouched).
"""
import os
import shutil
import sys

USAGE = "usage: ros2 run <package> <executable> [args ...]  (only 'run' is provided here)"


def _real_ros2():
    me = os.path.realpath(sys.argv[0])
    path = os.environ.get("PATH", "").split(os.pathsep)
    for d in path:
        cand = shutil.which("ros2", path=d)
        if cand and os.path.realpath(cand) != me:
            with open(cand, "rb") as fh:
                head = fh.read(4096)
            if b"snake_glider_sim.ros2_run" not in head:
                return cand
    return None


def find_executable(package, executable):
    prefixes = os.environ.get("AMENT_PREFIX_PATH", sys.prefix).split(os.pathsep)
    for prefix in prefixes:
        marker = os.path.join(prefix, "share", "ament_index", "resource_index", "packages",
                              package)
        if os.path.isfile(marker):
            exe = os.path.join(prefix, "lib", package, executable)
            if os.path.isfile(exe) and os.access(exe, os.X_OK):
                return exe
            lib = os.path.join(prefix, "lib", package)
            found = sorted(os.listdir(lib)) if os.path.isdir(lib) else []
            raise SystemExit(f"No executable found: '{executable}' in package '{package}' "
                             f"(available: {', '.join(found) or 'none'})")
    raise SystemExit(f"Package '{package}' not found")


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    real = _real_ros2()
    if real:
        os.execv(real, [real] + argv)
    if len(argv) < 3 or argv[0] != "run":
        print(USAGE, file=sys.stderr)
        return 2
    exe = find_executable(argv[1], argv[2])
    os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    os.execv(exe, [exe] + argv[3:])


if __name__ == "__main__":
    sys.exit(main())
