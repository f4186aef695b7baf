"""The analysis tool's studies on their quick presets: real properties of the results, the
data files, resume, determinism (across worker counts and on a Dask LocalCluster), errors."""
import os

import numpy as np
import pytest

from snake_glider_sim.analysis.cli import main
from snake_glider_sim.analysis.studies import (PASSIVE_COLUMNS, SWEEP_COLUMNS,
                                               min_passive_frequency,
                                               min_stabilising_amplitude)
from snake_glider_sim.analysis.tables import read_rows


def run(study, out, *extra):
    assert main([study, "--quick", "--output", str(out), "--no-progress", *extra]) == 0
    return out


def png_ok(path):
    import matplotlib.image as mpimg

    img = mpimg.imread(path)
    assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 200
    assert img[..., :3].std() > 0.05  # not a blank canvas


@pytest.fixture(scope="module")
def basin_dir(tmp_path_factory):
    return run("basin", tmp_path_factory.mktemp("basin"))


def test_basin_quick(basin_dir):
    rows = read_rows(basin_dir / "basin.csv")
    assert tuple(rows) == SWEEP_COLUMNS
    assert rows["n"].size == 2 * 4 * 4 * 3     # n x phi_i x psi_i x amplitude
    assert set(np.unique(rows["diverged"])) <= {0.0, 1.0}
    div = rows["diverged"] == 1
    assert np.all(np.isfinite(rows["divergence_time_s"][div]))
    assert np.all(rows["divergence_time_s"][div] <= 15.0)
    assert np.all(np.isnan(rows["divergence_time_s"][~div]))
    # A diverged run reached 80 deg; a stable one never did.
    peak = np.maximum(rows["peak_phi_deg"], rows["peak_psi_deg"])
    assert np.all(peak[div] >= 80.0 - 1e-6) and np.all(peak[~div] < 80.0)
    grid, amps = np.array([0.0, 30.0, 60.0, 90.0]), np.array([0.0, 0.5, 1.0])
    for n in (3, 4):
        sel = {k: v[rows["n"] == n] for k, v in rows.items()}
        amin = min_stabilising_amplitude(sel, grid, grid, amps)
        assert amin[0, 0] == 0.0                     # the fixed point itself: LQR alone holds
        assert np.isnan(amin[-1, -1])                # 90/90 deg: nothing recovers
        # Stabilisable fraction with amplitudes up to a_k grows with a_k, LQR-alone first.
        frac = [np.mean(amin <= a) for a in amps]
        assert all(b >= a for a, b in zip(frac, frac[1:]))
    assert "LQR alone stabilises" in (basin_dir / "basin_summary.txt").read_text()
    png_ok(basin_dir / "basin.png")


def test_basin_resumes_and_is_deterministic(basin_dir, tmp_path, capsys):
    before = (basin_dir / "basin.csv").read_bytes()
    run("basin", basin_dir)
    assert "0 of 4 chunks computed" in capsys.readouterr().out   # all resumed
    assert (basin_dir / "basin.csv").read_bytes() == before
    # One process, on all cores, from scratch: the same file.
    other = run("basin", tmp_path / "one", "--workers", "1", "--chunk-size", "7")
    assert (other / "basin.csv").read_bytes() == before


def test_basin_on_a_dask_local_cluster(basin_dir, tmp_path):
    from distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster:
        out = run("basin", tmp_path / "dask", "--scheduler", cluster.scheduler_address)
    assert (out / "basin.csv").read_bytes() == (basin_dir / "basin.csv").read_bytes()


def test_frequency_quick(tmp_path):
    out = run("frequency", tmp_path)
    rows = read_rows(out / "frequency.csv")
    freqs = np.unique(rows["frequency_hz"])
    assert list(freqs) == [1.2, 1.8]
    for n in (3, 4):
        m = rows["n"] == n
        # Amplitude 0 is LQR alone: its outcome cannot depend on the undulation frequency.
        a0 = [rows["diverged"][m & (rows["amplitude"] == 0) & (rows["frequency_hz"] == f)]
              for f in freqs]
        assert np.array_equal(a0[0], a0[1])
    text = (out / "frequency_summary.txt").read_text()
    pcts = [float(tok.split()[0].rstrip(",;")) for line in text.splitlines()
            if "stabilisable % of the grid" in line for tok in line.split("Hz ")[1:]]
    assert len(pcts) == 4 and all(0.0 <= p <= 100.0 for p in pcts)
    png_ok(out / "frequency.png")
    png_ok(out / "frequency_curves.png")


def test_amplitude_quick(tmp_path):
    out = run("amplitude", tmp_path)
    rows = read_rows(out / "amplitude.csv")
    assert rows["n"].size == 2 * 2 * 3 * 3
    # Farther from the fixed point is harder: phi_i = 70 is stable no more often than 30.
    for n in (3, 4):
        m = rows["n"] == n
        s30 = np.mean(rows["diverged"][m & (rows["phi_i_deg"] == 30)] == 0)
        s70 = np.mean(rows["diverged"][m & (rows["phi_i_deg"] == 70)] == 0)
        assert s70 <= s30
    png_ok(out / "amplitude.png")


def test_fixed_point_and_response_quick(tmp_path):
    out = run("fixed-point", tmp_path)
    fp = read_rows(out / "fixed_point.csv")
    assert np.allclose(fp["angle_of_attack_deg"], 27.4, atol=0.01)
    for col in ("v_y_m_s", "v_z_m_s"):   # the same for n = 3 and n = 4 (paper, section 3)
        assert np.ptp(fp[col]) < 1e-6
    assert np.all(fp["open_loop_max_real_1_s"] > 0) and np.all(fp["closed_loop_max_real_1_s"] < 0)
    png_ok(out / "fixed_point.png")
    out = run("response", tmp_path)
    r = read_rows(out / "response.csv")
    for n in (3, 4):
        lqr = (r["n"] == n) & (r["controller"] == "lqr")
        t = r["t_s"][lqr]
        assert t[-1] == pytest.approx(5.0)
        # Converging: the last second is much quieter than the first (phi from 30 deg).
        assert np.abs(r["phi_deg"][lqr][t > 4.0]).max() < 0.5 * 30.0
    png_ok(out / "response.png")


def test_passive_quick(tmp_path):
    out = run("passive", tmp_path)
    rows = read_rows(out / "passive.csv")
    assert tuple(rows) == PASSIVE_COLUMNS and rows["n"].size == 4
    ex = read_rows(out / "passive_example.csv")
    assert ex["t_s"][0] == 0.0 and np.all(np.isfinite(ex["roll_deg"]))
    png_ok(out / "passive.png")


def test_min_passive_frequency_is_the_border_of_the_bulk():
    f = np.array([0.0, 0.5, 1.0, 1.5, 2.0])
    div = {3: [1, 1, 1, 1, 1], 6: [0, 1, 1, 0, 0], 12: [1, 0, 0, 0, 0]}
    rows = np.array([[n, fi, d, np.nan, 0, 0, 0] for n, ds in div.items()
                     for fi, d in zip(f, ds)])
    assert np.isnan(min_passive_frequency(rows, 3, f))
    assert min_passive_frequency(rows, 6, f) == 1.5     # the island at 0 Hz does not count
    assert min_passive_frequency(rows, 12, f) == 0.5


@pytest.mark.parametrize("argv, message", [
    (["basin", "--quick", "--chunk-size", "0"], "--chunk-size must be >= 1"),
    (["basin", "--quick", "--n", "2"], "need n >= 3"),
    (["basin", "--quick", "--phi-deg", "90", "0", "5"], "need step > 0 and stop >= start"),
    (["frequency", "--quick", "--max-effort", "0"], "--max-effort must be a positive torque"),
])
def test_bad_options_one_line_error(tmp_path, capsys, argv, message):
    assert main(argv + ["--output", str(tmp_path), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
