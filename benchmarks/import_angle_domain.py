"""`jaxengine import` on angle-domain traces (pressure per crank-angle step), with only the engine
geometry given, beside the hand analysis of the same records (benchmarks/analysis_real_data.py):
the depcik Yanmar L100V motored + fired files (one cycle per column, 0.2 deg) imported together,
and the LibICE-post heavy-duty IVC..EVO windows (1 deg, one cycle each).

The importer finds each file's TDC itself (the motored file's thermodynamic TDC given to the
fired one), tells motored from fired, checks the pressure levels and its pegging; the features
are then those of `je.analysis.analyze_record` on the imported cycles, as the hand analysis
computed them on the file's own angle (smoothing 1 deg for depcik, as there).

Writes benchmarks/results/import_angle_domain.json. The data is read in place, never copied.
"""

import json
import os
import pathlib
import sys
import time

import jax
import numpy as np

from jaxengine.analysis import analyze_record
from jaxengine.recording import AngleOptions, engine_for_recording, import_angle_recordings


jax.config.update("jax_enable_x64", True)
ROOT = pathlib.Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "real-data"
HAND = ROOT / "benchmarks" / "results" / "analysis_real_data.json"
OUT = ROOT / "benchmarks" / "results" / "import_angle_domain.json"
KEYS = ("imep_bar", "cov_imep_pct", "pmax_bar", "pmax_deg", "mfb50_deg")
R_AIR = 287.0


def f(x):
    return None if x is None or not np.isfinite(x) else float(x)


def features(rec, smooth_deg):
    r = rec.result
    ok = np.asarray(r.cycle_valid)
    p = np.asarray(r.pressure)[ok]
    rep = analyze_record(
        p[None],
        np.asarray(r.volume)[None],
        np.asarray(r.crank_angle_deg),
        full_cycle=not rec.info["partial"],
        smooth_deg=smooth_deg,
        diagnose=False,
    )
    s = rep["summary"][0]
    return {k: f(s[k]) for k in KEYS}


def beside(mine, hand):
    return {
        k: {"import": mine[k], "hand": f(hand.get(k)), "difference": _diff(mine[k], hand.get(k))}
        for k in KEYS
    }


def _diff(a, b):
    return None if a is None or b is None or not np.isfinite(b) else float(a - b)


def calibration_of(rec):
    c, i = rec.calibration, rec.info
    return dict(
        motored=i["motored"],
        tdc_method=i["tdc_method"],
        tdc_from=i["tdc_from"],
        # the file's zero lies this far after TDC (the hand analysis's tdc_offset_deg sign)
        tdc_offset_deg=-float(c.tdc_angle_deg),
        tdc_offset_std_deg=f(float(c.tdc_angle_std_deg)),
        loss_angle_deg=f(float(c.loss_angle_deg)),
        own_tdc_offset_deg=None if "tdc_own_deg" not in i else -float(i["tdc_own_deg"]),
        own_tdc_method=i.get("tdc_own_method"),
        pegged=i["pegged"],
        polytropic_check_offset_bar=i["polytropic_offset_pa"] / 1e5,
        cycles=int(rec.result.n_cycles),
        valid_cycles=int(np.sum(rec.result.cycle_valid)),
        window_deg=i["window_deg"],
        notes=list(rec.notes),
    )


def depcik(hand):
    d = DATA / "depcik__heat-release"
    spec = engine_for_recording(
        cylinders=1, bore_mm=86, stroke_mm=75, conrod_mm=118, compression_ratio=21.2
    )
    t = time.perf_counter()
    (mot, fired), errors = import_angle_recordings(
        [d / "YanmarL100vMotoringv2014.txt", d / "18.0NM_DME_ULSD_18ESRRaw.txt"], spec
    )
    wall = time.perf_counter() - t
    assert not errors, errors
    hm = hand["motored"]
    cm = calibration_of(mot)
    return dict(
        import_wall_s=wall,
        motored=dict(
            calibration=cm,
            tdc_offset_deg={
                "import": cm["tdc_offset_deg"],
                "hand_nominal_cr": hm["tdc_offset_deg_nominal_cr"],
                "hand_cr_fitted": hm["tdc_offset_deg_with_cr_fit"],
                "hand_cr_estimate": hm["cr_estimate"],
                "difference_nominal_cr": cm["tdc_offset_deg"] - hm["tdc_offset_deg_nominal_cr"],
                "difference_cr_fitted": cm["tdc_offset_deg"] - hm["tdc_offset_deg_with_cr_fit"],
            },
            # the hand figures are on the file's zero (not moved to TDC): pmax angle and IMEP
            # differ by the TDC offset
            features=beside(features(mot, 1.0), hm["summary"]),
        ),
        fired=dict(
            calibration=calibration_of(fired),
            # the hand analysis moved the fired file by the motored offset (1.78 deg, nominal CR)
            features_vs_hand_corrected=beside(
                features(fired, 1.0), hand["fired_corrected_by_motored_tdc_nominal_cr"]["summary"]
            ),
            features_vs_hand_file_zero=beside(features(fired, 1.0), hand["fired_18Nm"]["summary"]),
            bmep_from_brake_torque_bar=hand["fired_18Nm"]["bmep_from_brake_torque_bar"],
        ),
    )


def libice(hand):
    d = DATA / "RamogninoF__LibICE-post"
    spec = engine_for_recording(
        cylinders=1, bore_mm=128, stroke_mm=144, conrod_mm=241.5, compression_ratio=20.3
    )
    keys = ("A25", "A50", "A75", "A100")
    t = time.perf_counter()
    done, errors = import_angle_recordings([d / f"pExp{k}" for k in keys], spec, AngleOptions())
    wall = time.perf_counter() - t
    assert not errors, errors
    out = dict(import_wall_s=wall)
    for k, rec in zip(keys, done, strict=True):
        h = hand[k]
        cal = calibration_of(rec)
        r = rec.result
        th = np.asarray(r.crank_angle_deg)
        v = np.asarray(r.volume)[0]
        p = np.asarray(r.pressure)[0, 0]
        t_ivc = float(p[0] * v[0] / (h["trapped_mass_kg"] * R_AIR))
        out[k] = dict(
            calibration=cal,
            tdc_offset_deg={
                "import": cal["tdc_offset_deg"],
                "hand_nominal_cr": h["tdc_offset_deg_nominal_cr"],
                "difference": _diff(cal["tdc_offset_deg"], h["tdc_offset_deg_nominal_cr"]),
            },
            pegging_offset_bar_n132={
                "import": cal["polytropic_check_offset_bar"],
                "hand": h["polytropic_offset_bar_n132"],
                "difference": cal["polytropic_check_offset_bar"] - h["polytropic_offset_bar_n132"],
            },
            t_ivc_k={
                "import": t_ivc,
                "hand": h["t_ivc_k_from_pV_mRT"],
                "difference": t_ivc - h["t_ivc_k_from_pV_mRT"],
                "at_deg": float(th[0]),
            },
            features=beside(features(rec, 0.0), h["summary"]),
        )
    return out


def main():
    if not DATA.is_dir() or not HAND.is_file():
        print(f"real data not found at {DATA} (or {HAND} missing): nothing to do")
        sys.exit(0)
    hand = json.loads(HAND.read_text())
    res = dict(
        benchmark="import_angle_domain",
        data=str(DATA),
        jax=jax.__version__,
        load_average=os.getloadavg()[0],
        given="engine geometry only (bore, stroke, conrod, CR); speed, TDC, motored/fired, "
        "units and the file layout found by the importer",
        depcik=depcik(hand["depcik"]),
        libice=libice(hand["ramognino"]),
    )
    OUT.parent.mkdir(exist_ok=True)
    OUT.write_text(json.dumps(res, indent=2, default=float))
    print(json.dumps(res, indent=1, default=float))
    print(f"-> {OUT}")


if __name__ == "__main__":
    main()
