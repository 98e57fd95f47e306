"""regrind-ingest: ARCTIC sequences, REGRIND-style HDF5 and raw capture folders -> demo artifacts."""
