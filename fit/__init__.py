"""Fitting: crank-train and Wiebe identification, engine twins, LOLIMOT construction, training
loop."""

from . import control as control
from .crank import CrankReport, identify_crank
from .neurofuzzy import LolimotReport, cycle_averaged, fine_tune_lolimot, lolimot
from .tdnn import (
    TDNNFit,
    batch_records,
    fit_tdnn,
    least_squares_tdnn,
    peak_weighted_loss,
    self_supervised_loss,
    self_supervised_tdnn,
    simulated_batches,
    tdnn_loss,
)
from .training import TrainReport, identify, minibatch, train
from .twin import TwinBounds, TwinFit, identify_engine
from .wiebe import WiebeFit, WiebeMap, identify_wiebe, wiebe_map


__all__ = [
    "CrankReport",
    "LolimotReport",
    "TDNNFit",
    "TrainReport",
    "TwinBounds",
    "TwinFit",
    "WiebeFit",
    "WiebeMap",
    "batch_records",
    "cycle_averaged",
    "fine_tune_lolimot",
    "fit_tdnn",
    "identify",
    "identify_crank",
    "identify_engine",
    "identify_wiebe",
    "least_squares_tdnn",
    "lolimot",
    "minibatch",
    "peak_weighted_loss",
    "self_supervised_loss",
    "self_supervised_tdnn",
    "simulated_batches",
    "tdnn_loss",
    "train",
    "wiebe_map",
]
