"""The gust rejection study (issue 13, item 4) on its quick preset: data files, the limit
search, independent re-simulation at the reported limit and just above it, resume, errors."""
import math

import numpy as np
import pytest

from snake_glider_sim.analysis.cli import main
from snake_glider_sim.analysis.gust import (GUST_DEFAULTS, GUST_QUICK, LIMIT_COLUMNS,
                                            RUN_COLUMNS, _Case)
from snake_glider_sim.analysis.gust_cases import (CONTROL_DT_S, DIRECTIONS, HEADING_LAWS, N_SUB,
                                                  gust_wind, setup)
from snake_glider_sim.analysis.tables import read_rows
from snake_glider_sim.model import ChainModel, simulate
from snake_glider_sim.model.heading import com_velocity
from snake_glider_sim.model.limits import DIVERGENCE_ANGLE_DEG
from snake_glider_sim.model.simulate import rk4_step

from test_analysis import png_ok, run

QUICK = {**GUST_DEFAULTS, **GUST_QUICK}


@pytest.fixture(scope="module")
def gust_dir(tmp_path_factory):
    return run("gust", tmp_path_factory.mktemp("gust"))


def _task():
    """The task fields of the quick preset (as run_gust builds them)."""
    return {"gust_start_s": QUICK["gust_start_s"],
            "encounter_speed_m_s": QUICK["encounter_speed_m_s"]}


def test_gust_quick_limits(gust_dir):
    rows = read_rows(gust_dir / "gust.csv")
    assert tuple(rows) == LIMIT_COLUMNS
    cases = {(c, d, L) for c, d, L in zip(rows["controller"], rows["direction"],
                                          rows["length_m"])}
    assert cases == {(c, d, float(L)) for c in QUICK["controllers"]
                     for d in QUICK["directions"] for L in QUICK["lengths_m"]}
    lo, hi = rows["survivable_peak_m_s"], rows["first_failure_peak_m_s"]
    assert np.all(np.isfinite(lo)) and np.all(lo > 0)        # every controller rides out some
    assert np.all(rows["baseline_peak_angle_deg"] < DIVERGENCE_ANGLE_DEG)
    cens = rows["censored"] == 1
    assert np.all(lo[cens] == QUICK["peaks_m_s"][-1]) and np.all(np.isnan(hi[cens]))
    assert np.all(hi[~cens] > lo[~cens])
    assert np.all(hi[~cens] - lo[~cens] <= QUICK["tolerance_m_s"] + 1e-9)
    assert np.all(rows["failure_time_s"][~cens] > QUICK["gust_start_s"])  # not before the gust
    assert np.allclose(rows["duration_s"], rows["length_m"] / QUICK["encounter_speed_m_s"])
    # The n = 3 controllers hold a few m/s at most (the gust is a large share of the ~9 m/s
    # airspeed); the search found a real failure for them.
    three = rows["n"] == 3
    assert not cens[three].any() and np.all(lo[three] < QUICK["peaks_m_s"][-1])

    runs = read_rows(gust_dir / "gust_runs.csv")
    assert tuple(runs) == RUN_COLUMNS
    for k in range(lo.size):
        m = (runs["controller"] == rows["controller"][k]) & \
            (runs["direction"] == rows["direction"][k]) & (runs["length_m"] == rows["length_m"][k])
        assert m.sum() == rows["trajectories"][k]
        p, div = runs["peak_m_s"][m], runs["diverged"][m]
        assert np.all(div[p <= lo[k]] == 0)                   # all flown up to the limit survived
        if not cens[k]:
            assert div[np.isclose(p, hi[k])].all()
        above = np.any((p > hi[k]) & (div == 0)) if not cens[k] else False
        assert rows["non_monotone"][k] == int(above)
        dv = runs["diverged"][m] == 1
        assert np.all(np.maximum(runs["peak_phi_deg"][m], runs["peak_psi_deg"][m])[dv]
                      >= DIVERGENCE_ANGLE_DEG - 1e-6)

    text = (gust_dir / "gust_summary.txt").read_text()
    for c in QUICK["controllers"]:
        assert c in text
    assert "largest 1-cosine gust peak" in text and "wall time" in text
    png_ok(gust_dir / "gust.png")


def _rk4_zoh(plant, ctrl, x0, t_final):
    """The heading controller at the control rate, integrated by plain rk4_step (Python, one
    step at a time; independent of the compiled rk4_period the study uses); diverged?"""
    ctrl.reset()
    x = np.array(x0, dtype=float)
    dt = CONTROL_DT_S / N_SUB
    limit = math.radians(DIVERGENCE_ANGLE_DEG)
    for k in range(int(round(t_final / CONTROL_DT_S))):
        t = k * CONTROL_DT_S
        tau = ctrl(t, plant.air_relative_state(t, x))
        for j in range(N_SUB):
            x = rk4_step(plant, x, dt, tau=tau, t0=t + j * dt)
        if max(abs(x[3]), abs(x[4])) >= limit:
            return True
    return False


def _diverges(controller, direction, length, peak):
    model, law, x0, dirs = setup(controller, QUICK["amplitude"], QUICK["frequency_hz"],
                                 QUICK["gait_frequency_hz"])
    wind = gust_wind(_task(), dirs[direction], length, peak)
    plant = ChainModel(model.n, wind=wind)
    if controller in HEADING_LAWS:
        return _rk4_zoh(plant, law, x0, QUICK["t_final"])
    kw = {"gait": law} if controller == "kinematic" else {"controller": law}
    tr = simulate(plant, x0, QUICK["t_final"], integrator="scipy", output_dt=0.05, **kw)
    return tr.diverged


def test_gust_limits_resimulated(gust_dir):
    """Re-simulated with scipy's solve_ivp (or plain RK4 steps for the heading controller):
    the reported limit survives and the first failure above it diverges."""
    rows = read_rows(gust_dir / "gust.csv")
    checked = set()
    for k in range(rows["n"].size):
        c = str(rows["controller"][k])
        if rows["censored"][k] or c in checked:
            continue
        checked.add(c)
        d, L = str(rows["direction"][k]), float(rows["length_m"][k])
        assert not _diverges(c, d, L, float(rows["survivable_peak_m_s"][k])), (c, d, L)
        assert _diverges(c, d, L, float(rows["first_failure_peak_m_s"][k])), (c, d, L)
    assert {"lqr", "heading_hold"} <= checked


def test_gust_directions():
    """Lateral gusts are horizontal and perpendicular to the initial horizontal CoM
    velocity, left = counter-clockwise of it seen from above."""
    for c in ("lqr", "kinematic"):
        model, _, x0, dirs = setup(c)
        v = com_velocity(model, x0)
        left = dirs["lateral_left"]
        assert abs(np.linalg.norm(left) - 1) < 1e-12 and left[2] == 0
        assert abs(left @ v) < 1e-9
        assert np.cross(v, left)[2] > 0
        assert np.allclose(dirs["lateral_right"], -left)
        assert set(dirs) == set(DIRECTIONS)


def test_limit_search_on_a_known_threshold():
    """The bracket search against synthetic outcomes: it brackets a threshold to the
    tolerance, and flags a survival above the first failure."""
    def fly(case, round_, thr, island=None):
        ps = case.next_peaks(round_, 3, 0.1)
        out = [(float(p > thr and not (island and island[0] <= p <= island[1])), 0, 0, 0)
               for p in ps]
        case.take(round_, ps, out, 0.1)
        return ps

    for thr, island in ((3.3, None), (0.7, (15.0, 20.0))):
        case = _Case("lqr", "up", 10.0, [0.5, 1, 2, 4, 8, 16, 32], 9.0)
        r = 0
        while fly(case, r, thr, island):
            r += 1
        assert case.lo <= thr < case.hi and case.hi - case.lo <= 0.1
        assert case.row()[8] == int(island is not None)
    # Everything survives: censored at the top of the grid.
    case = _Case("lqr", "up", 10.0, [1, 2], 9.0)
    fly(case, 0, 1e9)
    assert case.done and case.lo == 2 and case.row()[7] == 1


def test_gust_resumes(gust_dir, capsys):
    before = (gust_dir / "gust.csv").read_bytes()
    run("gust", gust_dir)
    out = capsys.readouterr().out
    assert " 0 of " in out and "chunks computed" in out
    assert (gust_dir / "gust.csv").read_bytes() == before


@pytest.mark.parametrize("extra, message", [
    (["--lengths-m", "-5"], "--lengths-m"),
    (["--peaks-m-s", "4", "2"], "strictly increasing"),
    (["--peaks-m-s", "200"], "--peaks-m-s"),
    (["--gust-start-s", "50"], "--gust-start-s"),
    (["--tolerance-m-s", "0"], "--tolerance-m-s"),
    (["--refine-points", "0"], "--refine-points"),
])
def test_gust_bad_options(tmp_path, capsys, extra, message):
    assert main(["gust", "--quick", "--output", str(tmp_path), "--no-progress", *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and message in err and "\n" not in err


def test_gust_bad_choice(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["gust", "--quick", "--output", str(tmp_path), "--controllers", "pid"])
    assert exc.value.code == 2
