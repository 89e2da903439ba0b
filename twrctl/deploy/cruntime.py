"""The C runtime of the on-brick program: build it, check it, name it.

``twrctl/deploy/robot/c/`` holds the C89 source (package data; no binary is
ever shipped or committed). :func:`build` cross-compiles it for ev3dev's
Debian armel userland with ``arm-linux-gnueabi-gcc``: ARMv5TE (the EV3's
ARM926EJ-S), soft-float (it has no FPU: never ``gnueabihf``), statically
linked (the brick's glibc is older than the build machine's), into a cache
folder keyed by the sources and the flags, so a build is done once.
:func:`vfp_report` reads the binary's disassembly: a VFP instruction outside
the C library's own routines (which test the CPU's HWCAP_VFP before they use
one) would run under qemu and fault on the brick, and is refused.

Debian packages: gcc-arm-linux-gnueabi, binutils-arm-linux-gnueabi (the
cross compiler and objdump) and qemu-user (``qemu-arm -cpu arm926``, to run
the binary on the host: the tests do).
"""
from __future__ import annotations

import hashlib
import importlib.resources
import os
import re
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

from . import DeployError

BINARY = "twrbalance"  # the program's name on the brick (the Python one: twrbalance.py)
SOURCES = ("twrbalance.c", "json.c", "sha256.c")
HEADERS = ("json.h", "sha256.h")
CC = "arm-linux-gnueabi-gcc"
OBJDUMP = "arm-linux-gnueabi-objdump"
READELF = "arm-linux-gnueabi-readelf"
QEMU = "qemu-arm"
QEMU_CPU = "arm926"  # the EV3's core: qemu refuses an instruction it does not have
# C89, the EV3's core, no FPU (soft-float calls libgcc for every double operation, each
# correctly rounded: the same doubles as the host's Python), no fused multiply-add (the
# Python program's arithmetic is unfused), static
CFLAGS = ("-std=c89", "-pedantic", "-Wall", "-Wextra", "-O2", "-march=armv5te",
          "-mtune=arm926ej-s", "-marm", "-mfloat-abi=soft", "-ffp-contract=off", "-static")
LIBS = ("-lm", "-lpthread")
PACKAGES = "gcc-arm-linux-gnueabi binutils-arm-linux-gnueabi qemu-user"
#: routines of glibc and libgcc that hold VFP instructions behind a run-time check of the
#: CPU (HWCAP_VFP) or only run when a VFP frame is unwound: setjmp/longjmp save the VFP
#: registers if there are any, printf and strtod read the FPSCR's rounding mode if there
#: is one, the unwinder restores VFP registers a frame saved
LIBC_VFP = frozenset({
    "__sigsetjmp", "__longjmp", "__printf_fp_l", "__printf_fphex", "round_and_return",
    "__gnu_Unwind_Restore_VFP_D", "__gnu_Unwind_Save_VFP_D",
    "__gnu_Unwind_Restore_VFP_D_16_to_31", "__gnu_Unwind_Save_VFP_D_16_to_31",
    "__gnu_Unwind_Restore_VFP", "__gnu_Unwind_Save_VFP", "_setjmp", "setjmp", "longjmp",
    "_longjmp", "__libc_longjmp", "__libc_siglongjmp", "siglongjmp", "____longjmp_chk",
    "__longjmp_chk", "getcontext", "setcontext", "swapcontext", "__getcontext",
    "__setcontext", "__swapcontext", "__feraiseexcept_renamed", "fegetround",
    "__fegetround", "fesetround", "__fesetround", "fegetenv", "__fegetenv", "fesetenv",
    "__fesetenv", "feholdexcept", "__feholdexcept", "feupdateenv", "__feupdateenv",
    "fetestexcept", "feclearexcept", "__feclearexcept", "feraiseexcept", "__feraiseexcept",
    "fegetexceptflag", "fesetexceptflag", "feenableexcept", "fedisableexcept",
    "fegetexcept", "__fe_dfl_env"})
_VFP = re.compile(r"^\s*[0-9a-f]+:\s+(v[a-z0-9]+(\.[a-z0-9.]+)?|f(ld|st)m[a-z]*|fmrx|fmxr|"
                  r"fmstat|f(add|sub|mul|div|cpy|neg|abs|sqrt|cmp|to|si|ui)[a-z]*[sd]|"
                  r"(ldc|stc|mrc|mcr|cdp)2?l?\s+(p10|p11|cp10|cp11)\b)", re.I)
_FUNC = re.compile(r"^[0-9a-f]+ <([^>]+)>:$")


def source_dir():
    return importlib.resources.files(f"{__package__}.robot") / "c"


def sources() -> dict[str, bytes]:
    d = source_dir()
    return {n: (d / n).read_bytes() for n in SOURCES + HEADERS}


def source_sha256() -> str:
    """The hash of the sources and the flags: a build's key."""
    h = hashlib.sha256()
    for name, data in sorted(sources().items()):
        h.update(name.encode() + b"\0" + data + b"\0")
    h.update(" ".join(CFLAGS + LIBS).encode())
    return h.hexdigest()


def cache_dir() -> Path:
    base = os.environ.get("TWRCTL_C_CACHE") or os.environ.get("XDG_CACHE_HOME")
    return (Path(base) if base else Path.home() / ".cache") / "twrctl" / "c-runtime"


def which(tool: str) -> str | None:
    return shutil.which(tool)


def missing_tools(tools=(CC, OBJDUMP)) -> list[str]:
    return [t for t in tools if which(t) is None]


def _need(tools) -> None:
    miss = missing_tools(tools)
    if miss:
        raise DeployError(f"the C runtime needs {', '.join(miss)} (not found on PATH): on "
                          f"Debian or Ubuntu, apt-get install {PACKAGES}; or deploy with "
                          "--runtime python")


@dataclass(frozen=True)
class Build:
    path: Path  # the binary
    source_sha256: str

    @property
    def data(self) -> bytes:
        return self.path.read_bytes()

    @property
    def sha256(self) -> str:
        return hashlib.sha256(self.data).hexdigest()


def compile_to(out: Path, cflags=CFLAGS, src: Path | None = None) -> Path:
    """Cross-compile the sources (``src``: another folder of them, e.g. a broken copy)
    into ``out``; DeployError with the compiler's first lines if it fails."""
    _need((CC,))
    tmp = Path(tempfile.mkdtemp(prefix="twrc-"))
    try:
        if src is None:
            for name, data in sources().items():
                (tmp / name).write_bytes(data)
            src = tmp
        res = subprocess.run([CC, *cflags, "-o", str(tmp / BINARY),
                              *[str(Path(src) / n) for n in SOURCES], *LIBS],
                             capture_output=True, text=True, timeout=300)
        if res.returncode != 0:
            raise DeployError("the C runtime did not compile: "
                              + " | ".join(res.stderr.strip().splitlines()[:6]))
        out.parent.mkdir(parents=True, exist_ok=True)
        os.replace(tmp / BINARY, out)  # whole or not at all
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return out


def build(check: bool = True) -> Build:
    """The binary for the brick, built if this source has not been built yet; its VFP
    check is run once, when it is built."""
    key = source_sha256()
    path = cache_dir() / key[:16] / BINARY
    if not path.exists():
        tmp = path.with_name(f".{BINARY}.{os.getpid()}")
        compile_to(tmp)
        if check:
            bad = vfp_report(tmp)
            if bad:
                tmp.unlink()
                raise DeployError(refusal(bad))
        os.replace(tmp, path)
    return Build(path, key)


def vfp_report(binary: Path) -> dict[str, list[str]]:
    """Functions of the binary outside LIBC_VFP that hold VFP instructions, with them."""
    _need((OBJDUMP,))
    res = subprocess.run([OBJDUMP, "-d", "--no-show-raw-insn", str(binary)],
                         capture_output=True, text=True, timeout=300)
    if res.returncode != 0:
        raise DeployError(f"{OBJDUMP} could not read {binary}: {res.stderr.strip()[:200]}")
    bad: dict[str, list[str]] = {}
    func = "?"
    for line in res.stdout.splitlines():
        m = _FUNC.match(line)
        if m:
            func = m.group(1)
            continue
        if func not in LIBC_VFP and _VFP.match(line):
            bad.setdefault(func, []).append(line.split(":", 1)[1].strip())
    return bad


def refusal(bad: dict[str, list[str]]) -> str:
    first = ", ".join(f"{f} ({v[0]})" for f, v in list(bad.items())[:4])
    return (f"the C runtime holds VFP instructions in {len(bad)} function(s) outside the C "
            f"library's run-time-checked routines: {first}; the EV3's ARM926EJ-S has no FPU "
            "(build soft-float: -mfloat-abi=soft, arm-linux-gnueabi, never gnueabihf)")


def qemu_cmd(binary: Path, *args: str) -> list[str]:
    """Run the brick's binary on this machine (user-mode emulation of the EV3's core)."""
    return [QEMU, "-cpu", QEMU_CPU, str(binary), *args]
