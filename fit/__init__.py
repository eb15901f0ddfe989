"""Fitting: crank-train and Wiebe identification, LOLIMOT construction, training loop."""

from ._identify import identify
from ._identify_crank import CrankReport, identify_crank
from ._identify_wiebe import WiebeFit, identify_wiebe
from ._lolimot import LolimotReport, cycle_averaged, fine_tune_lolimot, lolimot
from ._tdnn import TDNNFit, fit_tdnn, least_squares_tdnn, peak_weighted_loss, tdnn_loss
from ._tdnn_self import self_supervised_tdnn
from ._tdnn_sim import batch_records, self_supervised_loss, simulated_batches
from ._train import TrainReport, minibatch, train


__all__ = [
    "CrankReport",
    "LolimotReport",
    "TDNNFit",
    "TrainReport",
    "WiebeFit",
    "batch_records",
    "cycle_averaged",
    "fine_tune_lolimot",
    "fit_tdnn",
    "identify",
    "identify_crank",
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
]
