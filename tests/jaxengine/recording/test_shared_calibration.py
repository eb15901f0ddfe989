"""One TDC and one transducer gain pooled over the recordings of one mounting: on synthetic
repeats with a known shared gain, a file of another mounting left out, the pooling helpers on
their own, and the genset recordings' error lines unchanged by the pooling."""

import pathlib

import numpy as np
import pytest

import jaxengine as je
from jaxengine.recording import (
    ImportOptions,
    engine_for_recording,
    import_recordings,
    records_dataset,
    synthetic_recording,
)
from jaxengine.recording.shared_calibration import (
    check_scope,
    circular_median_deg,
    feasible_tdc,
    gain_members,
    pooled_gain,
    pooled_tdc,
)


SPEC = engine_for_recording(
    cylinders=1, bore_mm=67, stroke_mm=55, conrod_mm=84, compression_ratio=8.5
)
GAIN = 2.6e6  # Pa/V, the same transducer in every file of folder a


@pytest.fixture(scope="module")
def imported(tmp_path_factory):
    root = tmp_path_factory.mktemp("mounting")
    (root / "a").mkdir()
    (root / "b").mkdir()
    paths = []
    for k in range(5):  # repeats of one state: another seed, a slightly other speed and heat
        path = root / "a" / f"run{k}.txt"
        synthetic_recording(
            SPEC,
            path,
            duration_s=0.25,
            heat_j=200.0 + 20 * k,
            speed_rpm=2900.0 + 40 * k,
            seed=10 + k,
        )
        paths.append(path)
    # another mounting: its own folder, another transducer and wheel position
    other = root / "b" / "other.txt"
    synthetic_recording(
        SPEC, other, duration_s=0.25, gain_pa_per_v=3.5e6, tdc_wheel_deg=140.0, seed=9
    )
    paths.append(other)
    own, own_errors = import_recordings(paths, SPEC, ImportOptions(shared_calibration="none"))
    shared, errors = import_recordings(paths, SPEC)
    assert not own_errors and not errors, (own_errors, errors)
    return own, shared


def test_the_mounting_shares_one_gain_and_one_tdc(imported):
    _, shared = imported
    a, other = shared[:5], shared[5]
    gains = {float(r.calibration.pressure_gain_pa_per_v) for r in a}
    tdcs = {float(r.calibration.tdc_angle_deg) for r in a}
    assert len(gains) == 1 and len(tdcs) == 1
    assert all(r.info["gain_shared_by"] == 5 for r in a)
    assert all(r.info["tdc_from"] == "pooled over 5 records" for r in a)
    # the file of the other folder keeps its own calibration
    assert other.info["tdc_from"] == "this record" and "gain_own_pa_per_v" not in other.info


def test_the_own_estimates_are_saved_with_the_records(imported, tmp_path):
    _, shared = imported
    je.io.save(tmp_path / "rec.h5", records_dataset(shared, SPEC))
    records = je.io.load(tmp_path / "rec.h5").meta["records"]
    assert [r["gain_own_pa_per_v"] for r in records[:5]] == [
        r.info["gain_own_pa_per_v"] for r in shared[:5]
    ]
    assert records[0]["tdc_own_method"] == shared[0].info["tdc_own_method"]


def test_the_pooled_gain_is_closer_to_the_truth_than_the_files_own(imported):
    _, shared = imported
    a = shared[:5]
    own = np.array([r.info["gain_own_pa_per_v"] for r in a])
    pooled = float(a[0].calibration.pressure_gain_pa_per_v)
    rms_own = float(np.sqrt(np.mean((own / GAIN - 1) ** 2)))
    assert abs(pooled / GAIN - 1) < rms_own
    # and its stated uncertainty is smaller than a file's own
    own_std = np.array([r.info["gain_own_std_pa_per_v"] for r in a])
    assert float(a[0].calibration.pressure_gain_std_pa_per_v) < np.median(own_std)


def test_without_sharing_each_file_keeps_its_own(imported):
    own, _ = imported
    assert len({float(r.calibration.pressure_gain_pa_per_v) for r in own[:5]}) == 5
    assert all(r.info["tdc_from"] == "this record" for r in own)
    assert not any("gain_own_pa_per_v" in r.info for r in own)


def test_pooling_helpers():
    assert circular_median_deg([359.0, 1.0, 0.5]) == pytest.approx(0.5)
    tdc, std = pooled_tdc([10.0, 10.2, 9.8, 10.1], [0.05] * 4)
    assert tdc == pytest.approx(10.05) and 0.05 < std < 0.2
    # gains 1.0 and 1.5 (reference voltages 1 and 2/3): the mean voltage over all cycles
    g, s = pooled_gain([1.0, 1.5], [10, 30])
    assert g == pytest.approx(1.0 / (0.25 * 1.0 + 0.75 / 1.5))
    assert s > 0.05 * g / 1.05 * 0.99  # at least the reference level's own uncertainty
    assert gain_members([1.0, 1.1, 0.95, 2.0]).tolist() == [True, True, True, False]
    # peak-based estimates (peak - 15 deg): the median 78 would put the no-load peaks (72)
    # 6 deg before TDC, more than a fired peak can precede it: moved to 77, 5 deg (the margin)
    peaks = [95.0, 94.0, 93.0, 72.0, 72.5]
    assert feasible_tdc([p - 15.0 for p in peaks], peaks) == pytest.approx(77.0)
    # where the median fits every peak it stays
    assert feasible_tdc([78.0, 79.0, 80.0], [93.0, 94.0, 95.0]) == pytest.approx(79.0)
    # a peak 60 deg from the others: no one TDC fits them all
    assert feasible_tdc([78.0, 79.0, 139.0], [93.0, 94.0, 154.0]) is None
    with pytest.raises(ValueError, match="shared_calibration='per-file'"):
        check_scope("per-file")


GENSET = pathlib.Path(__file__).resolve().parents[4] / "shared" / "real-data" / "tue-4gb10"


@pytest.mark.slow
def test_genset_error_lines_do_not_depend_on_the_sharing():
    if not GENSET.is_dir():
        pytest.skip(f"the genset recordings are not at {GENSET}")
    # a folder with broken files among good ones, and motored and fired records
    files = sorted((GENSET / "E15").glob("*.gz"))
    done, errors = import_recordings(files, SPEC)
    own_done, own_errors = import_recordings(files, SPEC, ImportOptions(shared_calibration="none"))
    assert [e.message for e in errors] == [e.message for e in own_errors]
    assert len(errors) == 8 and len(done) == len(own_done) == len(files) - 8


def test_cli_refuses_an_unknown_sharing_in_one_line(tmp_path):
    from typer.testing import CliRunner

    from jaxengine.cli import app

    out = tmp_path / "rec.h5"
    run = CliRunner().invoke(
        app,
        ["import", str(tmp_path / "run.txt"), "--out", str(out), "--cylinders", "1"]
        + ["--shared-calibration", "per-file"],
    )
    assert run.exit_code != 0 and not out.exists()
    assert "--shared-calibration 'per-file': use one of per-folder, all, none" in run.output
