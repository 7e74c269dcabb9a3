"""Compiled (Numba) closed loops, batches of runs, and the shared controller kernels."""
