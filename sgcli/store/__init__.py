"""HDF5 stores: the one writer every cache goes through."""
