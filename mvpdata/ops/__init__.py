"""Array maths, arrays in and arrays out, no I/O: mesh sampling and normalising (geometry),
RVT's virtual views (render, with its numba kernels), actions and their encodings (actions),
keyframes (keyframes)."""
