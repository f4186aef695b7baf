"""A recording (bag folder or .mcap) written as a Rerun .rrd file (``mcap_to_rrd``): all or
nothing, through a writer of ours that survives a full disk (``OutputError``, nothing left
behind)."""
from __future__ import annotations

import os

from .bag import ReplayError, quote, read_states
from .rerun_log import heading_statuses, log_states, robot_descriptions


def _read_states(path, topic=None):
    """(states, warning or None) of a bag folder or .mcap; see bag.read_states."""
    states, _, warnings = read_states(path, topic)
    return states, ("; ".join(warnings) or None)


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

    from snake_glider_sim.ros.bag import open_states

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
