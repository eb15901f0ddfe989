"""Dataset files: HDF5, MDF4, MATLAB .mat."""
