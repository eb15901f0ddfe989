"""Fitting: crank-train and Wiebe identification, LOLIMOT construction, training loop."""
