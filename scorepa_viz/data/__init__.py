"""Data: synthetic furniture, the DGL conventions, the HDF5 format, the DGL reader, Dataset + collate."""
