"""The simulator node's pause, resume and step services (nodes/sim.py binds them to the node:
``node`` is the SimNode)."""
from __future__ import annotations

import time

from snake_glider_sim.model import stepper

#: Most publish periods one call of the step service may advance (each takes up to ~20 ms of
#: wall time at MAX_LINKS; all other callbacks wait meanwhile). Call again for more.
MAX_STEP_PERIODS = 1000
#: Least wall time between two states of one step-service call, s (the whole call blocks the
#: node anyway; ~1 ms is what a step cost before the compiled period and byte messages).
STEP_SPACING_S = 1e-3


def pause(node, request, response):
    """The pause service of the simulator node ``node``."""
    node.sim.paused = True
    response.success, response.message = True, f"paused at t = {node.sim.t:.3f} s"
    return response


def resume(node, request, response):
    """The resume service."""
    node.sim.paused = False
    response.success, response.message = True, f"resumed at t = {node.sim.t:.3f} s"
    return response


def step(node, request, response):
    """The step service: ``request.steps`` periods of a paused simulator, spaced by
    STEP_SPACING_S of wall time."""
    n = request.steps
    response.success = False
    if not node.sim.paused:
        response.message = "step needs a paused simulator"
    elif n > MAX_STEP_PERIODS:
        # One call blocks every other callback: bounded, call again for more.
        response.message = (f"step: steps must be at most {MAX_STEP_PERIODS} per call, "
                            f"got {n}; call again for more")
    elif node.sim.status != stepper.RUNNING:
        response.message = "the chain has diverged (or failed): reset first"
    else:
        done = 0
        next_at = time.perf_counter()
        while done < n:
            # Spaced by STEP_SPACING_S of wall time: a burst of up to MAX_STEP_PERIODS
            # states would otherwise outrun a subscriber that takes each in Python.
            pause = next_at - time.perf_counter()
            if pause > 0:
                time.sleep(pause)
            next_at = time.perf_counter() + STEP_SPACING_S
            stopped = node.advance(1)
            done += 1
            node.publish()
            if stopped or node.sim.status != stepper.RUNNING:
                break
        if done < n or node.sim.status != stepper.RUNNING:
            what = {stepper.FAILED: "failed"}.get(node.sim.status, "diverged")
            response.message = (f"stopped: the chain {what} after {done} of {n} steps, "
                                f"t = {node.sim.t:.3f} s; reset first")
        else:
            response.success, response.message = True, f"t = {node.sim.t:.3f} s"
    response.step = node.sim.steps
    return response
