"""The split of the genset recordings by whole records, and the scoring of held-out records.

Shared by the benchmarks that score a virtual sensor on real cycles (`tdnn_real.py`,
`tdnn_sim_to_real.py`, `observer_real.py`, `misfire_real.py`): per fuel and load, the last
repeat is the test record, the one before it validates (where asked) and the others train.
No test cycle or record statistic enters training, calibration or model choice.
"""

from __future__ import annotations

import re
from collections import defaultdict
from collections.abc import Callable, Mapping
from pathlib import Path

import numpy as np
from import_real import DATA, state_of

from estimators.cycle_scores import score_cycles


def repeat_number(path: str) -> int:
    """The repeat number at the end of a file name (E5_Half_load_3.txt.gz -> 3)."""
    m = re.search(r"(\d+)\D*$", Path(path).name.split(".")[0])
    return int(m.group(1)) if m else 0


def split_records(done, validation: bool) -> dict[str, tuple]:
    """{state: (train, val, test)} (`validation`) or {state: (train, test)} of the fired
    records, for states with at least three repeats; each part a list of records."""
    by_state = defaultdict(list)
    for r in done:
        if r.info["motored"] or not np.any(np.asarray(r.result.cycle_valid)):
            continue
        by_state[state_of(Path(r.info["file"]))].append(r)
    out = {}
    for state, rs in sorted(by_state.items()):
        if len(rs) < 3 or state.endswith("motored"):  # fuel cut: no firing to learn
            continue
        rs = sorted(rs, key=lambda r: repeat_number(r.info["file"]))
        out[state] = (rs[:-2], [rs[-2]], [rs[-1]]) if validation else (rs[:-1], [rs[-1]])
    return out


def measured_cycles(r) -> np.ndarray:
    """The valid, finite measured cycles [n, n_angles] (Pa) of record `r`'s cylinder 1."""
    p = np.asarray(r.result.pressure)[:, 0]
    return p[np.asarray(r.result.cycle_valid) & np.all(np.isfinite(p), axis=1)]


def score_held_out(
    tests: Mapping,
    predictions: Mapping[str, Mapping[str, np.ndarray]],
    grid,
    volume,
    b0: np.ndarray,
    b1: Mapping[str, np.ndarray],
    derive: Callable | None = None,
    row_info: Callable | None = None,
) -> tuple[dict, dict]:
    """Per-state rows and pooled scores of `predictions` beside B0 and B1 on held-out records.

    **Arguments:** `tests` {state: record}; `predictions` {name: {state: pressure
    [n_cycles, n_angles] (Pa)}}; the grid (deg) and volume (m³); B0's mean cycle and B1's per
    state. A cycle is scored where the record marks it valid and the measured pressure and
    every prediction are finite. `derive(state, keep, kept, b1)` may add predictions made
    from the kept ones ({name: [n_kept, n_angles]}); `row_info(state)` extra row fields.
    """
    rows, pooled = {}, defaultdict(list)
    for state, r in tests.items():
        p_true = np.asarray(r.result.pressure)[:, 0]
        keep = np.asarray(r.result.cycle_valid) & np.all(np.isfinite(p_true), axis=1)
        for p in predictions.values():
            keep = keep & np.all(np.isfinite(p[state]), axis=1)
        if not keep.any():
            continue
        t = p_true[keep]
        kept = {n: np.asarray(p[state])[keep] for n, p in predictions.items()}
        if derive is not None:
            kept.update(derive(state, keep, kept, b1[state]))
        kept["B0"] = np.broadcast_to(b0, t.shape)
        kept["B1"] = np.broadcast_to(b1[state], t.shape)
        rows[state] = {
            "test_file": str(Path(r.info["file"]).relative_to(DATA)),
            **(row_info(state) if row_info is not None else {}),
            "cycles": int(keep.sum()),
            **{n: score_cycles(t, p, grid, volume).to_dict() for n, p in kept.items()},
        }
        pooled["true"].append(t)
        for n, p in kept.items():
            pooled[n].append(p)
        pooled["record"] += [state] * len(t)
    true = np.concatenate(pooled["true"])
    rec = np.array(pooled["record"])
    overall = {
        n: score_cycles(true, np.concatenate(pooled[n]), grid, volume, rec).to_dict()
        for n in pooled
        if n not in ("true", "record")
    }
    return rows, overall
