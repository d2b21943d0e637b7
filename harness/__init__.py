"""Tools the tests and the benchmarks share (not part of the installed package): network
namespaces, a Foxglove client, Dask and node processes, TLS certificates, the sweep's
result files, and an independent model of the paper (the oracle)."""
