"""The compiled kernels (numba, with a NumPy fallback) for the per-frame path: leg and connector IK in
blocks of frames, and the body's recursions."""
