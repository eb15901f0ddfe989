"""Fitting a TDNN: least squares, gradient training, self-supervised, simulated batches, twin
data and fine-tuning (sim-to-real)."""

from .fine_tune import fine_tune_tdnn as fine_tune_tdnn
from .least_squares import (
    TDNNFit as TDNNFit,
    evaluate_r2 as evaluate_r2,
    fit_tdnn as fit_tdnn,
    least_squares_tdnn as least_squares_tdnn,
    peak_weighted_loss as peak_weighted_loss,
    tdnn_loss as tdnn_loss,
)
from .self_supervised import self_supervised_tdnn as self_supervised_tdnn
from .simulated import (
    batch_records as batch_records,
    self_supervised_loss as self_supervised_loss,
    simulated_batches as simulated_batches,
)
from .twin_data import (
    TwinPoints as TwinPoints,
    simulate_points as simulate_points,
    twin_points as twin_points,
    twin_records as twin_records,
    wheel_of_record as wheel_of_record,
)
