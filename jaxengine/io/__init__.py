"""Dataset files: HDF5 (default), Zarr v3 stores, ASAM MDF4 and MATLAB .mat, written durably and
read back whole.

Files name each class by a stable name (`register_class`), so they outlive moves in the code.

!!! example
    ```python
    import jaxengine as je
    ds = je.io.load("run.h5")        # a je.io.Dataset: ops, result, sensors, spec, meta
    je.io.save("run.mf4", ds)        # MDF4 (INCA, CANape); "run.mat" for MATLAB
    je.io.save("run.zarr", ds)       # Zarr v3 (pip install 'jaxengine[cluster]'), for xarray
    ```
"""

from ._api import (
    FORMATS as FORMATS,
    detect_format as detect_format,
    format_of as format_of,
    load as load,
    save as save,
)
from ._classes import (
    class_named as class_named,
    register_class as register_class,
    stable_name as stable_name,
)
from ._dataset import Dataset as Dataset
from ._errors import DatasetError as DatasetError
from ._hdf5 import (
    array_paths as array_paths,
    open_file as open_file,
    read_header as read_header,
)
from ._layout import (
    LAYOUT_FIELDS as LAYOUT_FIELDS,
    check_layout as check_layout,
    layout as layout,
    read_layout as read_layout,
)
from ._measured import (
    MeasuredResult as MeasuredResult,
    PressureCalibration as PressureCalibration,
)
from ._tree import Record as Record
from ._version import JAXENGINE_VERSION as JAXENGINE_VERSION
from ._writer import (
    DatasetWriter as DatasetWriter,
    flatten_outputs as flatten_outputs,
    remove_dataset as remove_dataset,
)
from ._zarr import is_zarr_dataset as is_zarr_dataset
