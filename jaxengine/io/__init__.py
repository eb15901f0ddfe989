"""Dataset files: HDF5 (default), ASAM MDF4 and MATLAB .mat, written durably and read back whole.

!!! example
    ```python
    import jaxengine as je
    ds = je.io.load("run.h5")        # a je.io.Dataset: ops, result, sensors, spec, meta
    je.io.save("run.mf4", ds)        # MDF4 (INCA, CANape); "run.mat" for MATLAB
    ```
"""

from ._api import FORMATS as FORMATS, format_of as format_of, load as load, save as save
from ._dataset import Dataset as Dataset
from ._errors import DatasetError as DatasetError
from ._tree import Record as Record
from ._writer import DatasetWriter as DatasetWriter
