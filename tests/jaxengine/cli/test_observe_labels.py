"""`jaxengine observe` writes the per-cycle labels every prediction file has, and says that
imported records are not for it."""

import numpy as np
from measured_records import save
from typer.testing import CliRunner

from jaxengine.analysis import synthetic_cycle
from jaxengine.cli import app
from jaxengine.cli.observe import _labels


def test_labels_per_operating_point_cycle_and_cylinder():
    th = np.arange(-360.0, 360.0, 1.0)
    cycles = [synthetic_cycle(th, heat_j=h, start_deg=s) for h, s in ((250, -20), (300, -5))]
    p = np.stack([c["pressure"] for c in cycles])  # [C=2, S]
    p = np.stack([p, p[::-1]], axis=1)[None]  # [1, C, n_cyl=2, S]: cylinder 2 swapped
    p[0, 1, 0, 100] = np.nan  # a cycle with a gap has no labels
    vol = np.stack([cycles[0]["volume"]] * 2)
    lab = _labels(p, th, vol)
    assert all(v.shape == (1, 2, 2) for v in lab.values())
    assert np.isnan(lab["pmax"][0, 1, 0]) and np.isnan(lab["mfb50"][0, 1, 0])
    np.testing.assert_allclose(lab["pmax"][0, 0], p[0, 0].max(axis=-1), rtol=2e-3)
    # the later combustion burns half its fuel later: cylinder 2's first cycle
    assert lab["mfb50"][0, 0, 1] > lab["mfb50"][0, 0, 0] + 5.0


def test_observe_imported_records_needs_the_crank_model_and_the_design(tmp_path):
    rec = save(tmp_path / "rec.h5", n_records=1)
    r = CliRunner().invoke(app, ["observe", "--data", str(rec), "--out", str(tmp_path / "o.h5")])
    assert r.exit_code == 1 and "imported records" in r.output and "--engine" in r.output
    args = [
        "observe",
        "--data",
        str(rec),
        "--engine",
        "genset-196",
        "--out",
        str(tmp_path / "o.h5"),
    ]
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 1 and "--design" in r.output and "calibrated pressure" in r.output
    assert not (tmp_path / "o.h5").exists()
