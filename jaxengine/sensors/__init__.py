"""Sensor models: toothed wheel, encoder, pressure transducer, resampling."""
