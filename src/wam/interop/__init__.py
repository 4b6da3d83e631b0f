"""Sample stores to and from portable files: HDF5 (h5py) and a Hugging Face ``datasets`` folder.

Both exports carry every array of the schema, the episode table with its context columns, the splits
and the store's attributes; both imports rebuild a store whose arrays are identical to the source's.
"""

from wam.interop.hdf5 import export_hdf5, import_hdf5
from wam.interop.hf import export_hf, hub_token, import_hf, push_hf

__all__ = ["export_hdf5", "export_hf", "hub_token", "import_hdf5", "import_hf", "push_hf"]
