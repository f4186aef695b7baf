"""What the simulator node reports: its ``/diagnostics`` status (diagnostic_msgs, once a wall
second, as diagnostic_updater does) and its console line (every console_period_s)."""
from __future__ import annotations

from snake_glider_sim.model import stepper

from . import cdr

#: ChainState.status values by name (diagnostics and logs).
STATUS_NAMES = {0: "running", 1: "diverged", 2: "paused", 3: "failed"}


def status_word(status):
    """What a chain that does not fly is doing, for the console."""
    if status == stepper.DIVERGED:
        return "toppled (frozen until a reset)"
    if status == stepper.FAILED:
        return "failed (frozen until a reset)"
    return "paused"


def console_report(node, last):
    """(line or None, new ``last``): the simulator ``node``'s console line since ``last``
    (wall time, sim time, states published at the previous line; None at the first): what
    it is doing -- waiting, flying or stopped -- and how fast (a by-hand run shows it)."""
    import time

    now, sim = time.monotonic(), node.sim
    new = (now, sim.t, node.published)
    if last is None or node.published == 0:
        return None, new
    # (a reset in between: the sim time since it)
    wall, t, published = now - last[0], sim.t - (last[1] if sim.t >= last[1] else 0.0), \
        node.published - last[2]
    commands = node.commands
    if not sim.flying():
        doing = status_word(sim.status)
    elif sim.waiting(commands.last_command_wall is not None):
        doing = (f"waiting for a controller: no command yet on {commands.topics()} "
                 f"({node.cfg['command_mode']} mode)"
                 if commands.last_command_wall is None else "waiting for the command "
                 "of this state (lockstep)")
    else:
        doing = "flying"
    return console_line(sim.t, published / wall, t / wall, doing), new


def console_line(t_s, states_per_s, real_time_factor, doing):
    """The console's status line: sim time, states per wall second, real-time factor."""
    return (f"t = {t_s:.2f} s, {states_per_s:.0f} states/s, {real_time_factor:.2f}x real time, "
            f"{doing}")


def diagnostic_array(name, t_s, status, paused, watchdog_tripped, refused, divergence_deg,
                     values):
    """The DiagnosticArray of the simulator ``name`` (its fully qualified name: two robots'
    statuses stay apart on the shared /diagnostics) at sim time ``t_s``: the worst first (a
    toppled or failed chain is an error whatever the commands did), then the watchdog, then
    refused commands (``refused``: kind -> count). ``values``: key -> value pairs shown."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    st = DiagnosticStatus()
    st.name = f"{name}: commands"
    st.hardware_id = "snake_glider_sim"
    bad = sum(refused.values())
    if status == stepper.DIVERGED:
        st.level = DiagnosticStatus.ERROR
        st.message = (f"diverged: |phi| or |psi| reached {divergence_deg:g} deg;"
                      " state frozen until a reset")
    elif status == stepper.FAILED:
        st.level = DiagnosticStatus.ERROR
        st.message = "failed: non-finite state; last finite state frozen until a reset"
    elif watchdog_tripped:
        st.level = DiagnosticStatus.WARN
        st.message = "watchdog: no commands, joints in the safe state"
    elif bad:
        st.level = DiagnosticStatus.WARN
        st.message = f"{bad} commands refused or clamped"
    else:
        st.level = DiagnosticStatus.OK
        st.message = "paused" if paused else "ok"
    st.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
    arr = DiagnosticArray()
    arr.header.stamp = cdr.time_to_msg(t_s)
    arr.status = [st]
    return arr
