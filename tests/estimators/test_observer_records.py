"""The observer on imported records: a simulated genset saved as records (known truth), and, when
the genset recordings are there, one real record observed with a law from two others."""

from pathlib import Path

import numpy as np
import pytest
from simulated_records import SPEC, as_record, simulated_runs

import estimators
import jaxengine as je
from estimators.cycle_scores import score_cycles
from estimators.observer.records import observe_records, record_intake_pressure, record_teeth
from fit.wiebe.record_map import record_wiebe_map


@pytest.fixture(scope="module")
def runs():
    res = simulated_runs(n_runs=2, n_cycles=6)
    return res, [as_record(res, i) for i in range(2)]


def test_record_teeth_put_cycle_k_at_720k(runs):
    """Each cycle's start (its time from the simulator) sits at 720 k - 360 deg (within
    0.05 deg: edges interpolated 6 deg apart)."""
    _, (_, rec) = runs
    tt = record_teeth(rec)
    start = np.asarray(rec.cycle_start_s)
    at = np.interp(start, tt.tooth_time, tt.tooth_angle_deg)
    np.testing.assert_allclose(at, 720.0 * np.arange(start.size) - 360.0, atol=0.05)


def test_intake_pressure_and_law_of_a_design_record(runs):
    """The design record's IVC pressure gives the simulated intake pressure back, and the map
    identified on it the simulator's released energy (labels of the simulator)."""
    res, (design, _) = runs
    pin = record_intake_pressure([design], SPEC)
    assert abs(pin - 0.8) < 0.08, pin
    law = record_wiebe_map(SPEC, [[design]], [3000.0], [pin], iterations=4)
    w = law.at(3000.0, pin)
    truth = estimators.calibration_wiebe(res)
    e_true = float(np.asarray(truth.energy_j)[0, 0])
    assert abs(float(w.energy_j[0]) / e_true - 1.0) < 0.2, (w.energy_j, e_true)
    with pytest.raises(ValueError, match="increasing"):
        record_wiebe_map(SPEC, [[design], [design]], [3000.0], [0.9, 0.8])


def test_observed_record_follows_the_simulated_pressure(runs):
    """The second run observed from its wheel edges alone, with the first run's law: the trace
    within R^2 0.9 of the simulated one, closer than the first run's mean cycle in peak
    pressure."""
    res, (design, test) = runs
    truth = estimators.calibration_wiebe(res)
    first = lambda k: np.asarray(getattr(truth, k))[:1]  # the design run's law
    law = je.Wiebe(**{k: first(k) for k in ("start_deg", "duration_deg", "m", "energy_j")})
    pin = record_intake_pressure([design], SPEC)
    (p,) = observe_records(SPEC, [test], wiebe=law, intake_pressure_bar=[pin], offline=False)
    t = np.asarray(test.pressure)[:, 0]
    ok = np.all(np.isfinite(p), axis=1)
    assert ok.sum() >= 4, ok
    th, vol = np.asarray(test.crank_angle_deg), np.asarray(test.volume)[0]
    s = score_cycles(t[ok], p[ok], th, vol)
    b1 = score_cycles(
        t[ok], np.broadcast_to(np.asarray(design.pressure)[:, 0].mean(0), t[ok].shape), th, vol
    )
    assert s.r2 > 0.9, s
    assert s.pmax_error < b1.pmax_error, (s, b1)


REAL = Path(__file__).resolve().parents[3] / "shared" / "real-data" / "tue-4gb10" / "E5"


@pytest.mark.slow
def test_real_genset_record():
    """E5 full load: the law from repeats 1 and 2, repeat 3 observed offline from its wheel
    edges with the preset's crank: the trace within R^2 0.9, the per-cycle peak pressure
    followed (skill > 0.5)."""
    if not REAL.is_dir():
        pytest.skip(f"the genset recordings are not at {REAL}")
    from jaxengine.recording import engine_for_recording, import_recordings

    geom = engine_for_recording(
        cylinders=1, bore_mm=67, stroke_mm=55, conrod_mm=84, compression_ratio=8.5
    )
    files = [REAL / f"E5_Full_load_{i}.txt.gz" for i in (1, 2, 3)]
    done, errors = import_recordings(files, geom)
    assert len(done) == 3, errors
    design, test = [r.result for r in done[:2]], done[2].result
    pin = record_intake_pressure(design, SPEC)
    speed = float(np.nanmean(np.asarray(test.mean_speed_rpm)))
    law = record_wiebe_map(SPEC, [design], [speed], [pin]).at(speed, pin)
    (p,) = observe_records(SPEC, [test], wiebe=law, intake_pressure_bar=[pin])
    t = np.asarray(test.pressure)[:, 0]
    ok = np.asarray(test.cycle_valid) & np.all(np.isfinite(p), axis=1)
    s = score_cycles(t[ok], p[ok], np.asarray(test.crank_angle_deg), np.asarray(test.volume)[0])
    assert ok.sum() >= 8 and s.r2 > 0.9 and s.skill_pmax > 0.5, s
