"""The command line. Its matrices are 4x4 to 15x15: a threaded BLAS only adds
overhead there, and its spinning threads steal the cores the worker processes
need, so the command line asks for one BLAS thread (unless the user set one)."""
import os as _os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    _os.environ.setdefault(_var, "1")
