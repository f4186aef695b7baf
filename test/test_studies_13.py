"""The issue-13 studies on their quick presets: yaw-rate (mean yaw drift of torque
undulation) and heading (steering laws); data files, properties of the results, resume,
one-line errors."""
import numpy as np
import pytest

from snake_glider_sim.analysis.cli import main
from snake_glider_sim.analysis.steering import (BASIN_COLUMNS, HEADING_COLUMNS, MIRROR_COLUMNS,
                                                PHASE_COLUMNS, YAW_COLUMNS, run_metrics)
from snake_glider_sim.analysis.tables import read_rows

from test_analysis import png_ok, run


@pytest.fixture(scope="module")
def yaw_dir(tmp_path_factory):
    return run("yaw-rate", tmp_path_factory.mktemp("yaw"))


@pytest.fixture(scope="module")
def heading_dir(tmp_path_factory):
    return run("heading", tmp_path_factory.mktemp("heading"))


def test_yaw_rate_quick(yaw_dir):
    rows = read_rows(yaw_dir / "yaw_rate.csv")
    assert tuple(rows) == YAW_COLUMNS
    assert rows["n"].size == 2 * 2 * 2 * 2          # n x sign of h x amplitude x frequency
    assert not rows["diverged"].any()
    for n in (3, 4):
        plus = rows["yaw_rate_deg_s"][(rows["n"] == n) & (rows["h_sign"] == 1)]
        minus = rows["yaw_rate_deg_s"][(rows["n"] == n) & (rows["h_sign"] == -1)]
        # The sign of h does not set the direction of the drift.
        assert np.all(np.sign(plus) == np.sign(minus))
        assert np.max(np.abs(plus - minus)) < 1.0
    r3 = rows["yaw_rate_deg_s"][rows["n"] == 3]
    r4 = rows["yaw_rate_deg_s"][rows["n"] == 4]
    assert np.all(r3 > 0.5)                          # n = 3 drifts left everywhere here
    assert r4.max() > 15.0 and r4.min() < -2.0       # n = 4 both ways, fast to the left
    # Larger amplitude drifts faster (n = 3, 1.4 Hz).
    sel = (rows["n"] == 3) & (rows["h_sign"] == 1) & (rows["frequency_hz"] == 1.4)
    a, r = rows["amplitude"][sel], rows["yaw_rate_deg_s"][sel]
    assert r[np.argmax(a)] > r[np.argmin(a)]
    ph = read_rows(yaw_dir / "yaw_rate_phase.csv")
    assert tuple(ph) == PHASE_COLUMNS and set(ph["phase_deg"]) == {0.0, 180.0}
    for n, a_, f in {(n, a_, f) for n, a_, f in zip(ph["n"], ph["amplitude"],
                                                    ph["frequency_hz"])}:
        m = (ph["n"] == n) & (ph["amplitude"] == a_) & (ph["frequency_hz"] == f)
        assert np.ptp(ph["yaw_rate_deg_s"][m]) < 1.0   # the phase of the sine: same drift
    mi = read_rows(yaw_dir / "yaw_rate_mirror.csv")
    assert tuple(mi) == MIRROR_COLUMNS
    assert np.allclose(mi["mirror_exact_yaw_rate_deg_s"], -mi["yaw_rate_deg_s"], atol=0.05)
    text = (yaw_dir / "yaw_rate_summary.txt").read_text()
    assert "sign rule (measured)" in text and "flips the sign of the mean rate in 0 cells" in text
    png_ok(yaw_dir / "yaw_rate.png")


def test_yaw_rate_resumes(yaw_dir, capsys):
    before = (yaw_dir / "yaw_rate.csv").read_bytes()
    run("yaw-rate", yaw_dir)
    out = capsys.readouterr().out
    assert "0 of 10 chunks computed" in out
    assert (yaw_dir / "yaw_rate.csv").read_bytes() == before


def test_heading_quick(heading_dir):
    rows = read_rows(heading_dir / "heading.csv")
    assert tuple(rows) == HEADING_COLUMNS
    assert list(rows["law"]) == ["undulation", "yaw_feedback"]
    assert np.all(rows["goal_deg"] == 90.0) and not rows["diverged"].any()
    t5 = dict(zip(rows["law"], rows["time_to_5deg_s"]))
    # Both laws turn 90 deg within 15 s; the yaw term is the faster.
    assert 0 < t5["yaw_feedback"] < t5["undulation"] < 15.0
    assert np.all(np.abs(rows["final_error_deg"]) < 5.0)
    assert np.all(rows["altitude_lost_m_per_deg"] > 0)
    b = read_rows(heading_dir / "heading_basin.csv")
    assert tuple(b) == BASIN_COLUMNS and b["n"].size == 3 * 9
    lqr = b["law"] == "lqr"
    assert not b["diverged"][lqr].any()             # LQR alone recovers on this coarse grid
    # Starting at the fixed point, both laws stay upright and reach the goal.
    origin = (b["phi_i_deg"] == 0) & (b["psi_i_deg"] == 0) & ~lqr
    assert np.all(b["within_5deg_end"][origin] == 1)
    text = (heading_dir / "heading_summary.txt").read_text()
    assert "upright" in text and "LQR alone (holding)" in text
    s = read_rows(heading_dir / "heading_series.csv")
    assert s["t_s"].max() == pytest.approx(15.0)
    png_ok(heading_dir / "heading.png")


def test_run_metrics_of_a_synthetic_turn():
    t = np.round(np.arange(0, 2001) * 0.01, 10)
    # 10 deg/s up to 100 deg at t = 10 s, then back to 95 deg: 5 deg of overshoot.
    turned = np.where(t <= 10.0, 10.0 * t, 95.0 + 5.0 * np.exp(-(t - 10.0)))
    z = 100.0 - 2.0 * t                                # the straight glide's 2 m/s sink
    series = np.column_stack([t, turned, z, np.zeros_like(t), np.zeros_like(t),
                              (t < 9).astype(float), np.zeros_like(t)])
    m = dict(zip(HEADING_COLUMNS[3:], run_metrics(series, 95.0, 2.0)))
    assert m["overshoot_deg"] == pytest.approx(5.0, abs=1e-9)
    assert m["time_to_5deg_s"] == pytest.approx(10.01)    # 100 deg at t = 10 is outside
    assert m["first_within_5deg_s"] == pytest.approx(9.01)
    assert m["altitude_lost_m_per_deg"] == pytest.approx(2.0 * 10.01 / 95.0)
    assert m["excess_altitude_lost_m_per_deg"] == pytest.approx(0.0, abs=1e-9)
    assert m["turning_share"] == pytest.approx(900 / 2001)
    # 180 deg reached the other way round counts as reached.
    series[:, 1] = -turned * 180.0 / 95.0
    m = dict(zip(HEADING_COLUMNS[3:], run_metrics(series, 180.0, 2.0)))
    assert np.isfinite(m["time_to_5deg_s"]) and abs(m["final_error_deg"]) < 1e-3
    # Outside the band at the end: no time, no altitude figure.
    series[:, 1] = turned * 0.5
    m = dict(zip(HEADING_COLUMNS[3:], run_metrics(series, 95.0, 2.0)))
    assert np.isnan(m["time_to_5deg_s"]) and np.isnan(m["altitude_lost_m_per_deg"])


@pytest.mark.parametrize("argv, message", [
    (["yaw-rate", "--quick", "--amplitudes", "0", "1", "0.5"], "amplitudes > 0"),
    (["yaw-rate", "--quick", "--fit-from", "20"], "--fit-from must be in"),
    (["heading", "--quick", "--goals-deg", "0"], "goal changes must be non-zero"),
    (["heading", "--quick", "--basin-t-final", "-1"], "--basin-t-final must be in (0, 100000] s"),
    (["heading", "--quick", "--n", "2"], "need n >= 3"),
])
def test_bad_options_one_line_error(tmp_path, capsys, argv, message):
    assert main(argv + ["--output", str(tmp_path), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
