"""The command line. Its matrices are 4x4 to 15x15: a threaded BLAS only adds
overhead there, and its spinning threads steal the cores the worker processes
need, so the command line asks for one BLAS thread (unless the user set one).

Its pydantic models validate twrctl's own files (scenarios, studies, timing
profiles, the JSON contract), so it runs without pydantic plugins unless the user
says otherwise (``PYDANTIC_DISABLE_PLUGINS`` set, even empty, is kept): looking
for them reads the metadata of every installed package on the first model, about
4 ms of each command's start-up. The Python API (``import twrctl``) is not
affected."""
import os as _os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    _os.environ.setdefault(_var, "1")
_os.environ.setdefault("PYDANTIC_DISABLE_PLUGINS", "__all__")

# A console script made from an older entry point (``twrctl.cli.main:main``) imports the
# whole command line before calling it; catch Ctrl-C / SIGTERM from here on, as
# twrctl.cli.entry does (a signal before any work exits 130 / 143, no traceback).
import sys as _sys

if _os.path.basename(_sys.argv[0] if _sys.argv else "") == "twrctl":
    from ..io.guard import interrupts as _interrupts

    _interrupts.install("exit")
