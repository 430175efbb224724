"""CPU runtime of the nets: precision, BLAS threads, fused graphs, signals."""
