"""The nMPC's NLP functions generated to C once per machine and shared by every process.

CasADi's ``jit`` option compiles the NLP functions (cost, constraints, their derivatives and the
Lagrangian Hessian) again in every process: seconds per build, repeated by every sweep worker.
Here the solver's functions are generated to one C file (CasADi ``CodeGenerator``, the content of
``generate_dependencies``), compiled with the system C compiler into a shared library and the
solver is created from that library (``nlpsol(name, solver, "lib.so")``, which loads ``nlp`` and
its derivative functions from it by name).  The evaluated expressions are the same, so a solve
equals the in-memory one up to the last bits of C's floating point.

The library is cached in ``$QOLO_CASADI_CACHE`` (default ``$XDG_CACHE_HOME/qolo/casadi``, else
``~/.cache/qolo/casadi``) under a key hashing the generated C source (the problem's structure),
the CasADi version and the compile command.  It is compiled into a temporary file in the cache
directory and renamed into place, so a process never loads a half-written library; a per-key lock
file makes concurrent sweep workers wait for the first build instead of compiling the same source
side by side.  Without a compiler, when a build fails or a cached file does not load,
:func:`compiled_solver` returns the in-memory solver (logged once per reason).
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import logging
import os
import shlex
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Any, Dict, Iterator, Optional, Tuple

import casadi as ca

__all__ = ["cache_dir", "compiled_library", "compiled_solver", "generated_source", "COMPILE_FLAGS"]

_LOG = logging.getLogger(__name__)

#: -O1: half the compile time of -O2 (2.4 s against 4.3 s at N = 20) for the same solve time.
COMPILE_FLAGS = ("-O1", "-fPIC", "-shared")
#: A compile that takes longer is abandoned (the in-memory functions are used instead).
_COMPILE_TIMEOUT_S = 600.0


def cache_dir() -> Path:
    """The machine's cache of compiled NLP libraries (``QOLO_CASADI_CACHE`` overrides it)."""
    env = os.environ.get("QOLO_CASADI_CACHE")
    if env:
        return Path(env).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "qolo" / "casadi"


def generated_source(solver: ca.Function) -> str:
    """The C source of an NLP solver's functions: its oracle ``nlp`` and the derivative functions
    (``nlp_f``, ``nlp_g``, ``nlp_grad_f``, ``nlp_jac_g``, ``nlp_hess_l``, …) it evaluates."""
    gen = ca.CodeGenerator("nlp", {})
    gen.add(solver.oracle())
    for name in solver.get_function():
        gen.add(solver.get_function(name))
    return str(gen.dump())


def _compiler() -> Optional[Tuple[str, ...]]:
    """The C compiler command (``$CC``, else gcc, else cc), or None when there is none."""
    cc = os.environ.get("CC")
    words = shlex.split(cc) if cc else []
    candidates = [words] if words else [["gcc"], ["cc"]]
    for cand in candidates:
        exe = shutil.which(cand[0])
        if exe:
            return (exe, *cand[1:])
    return None


@functools.cache
def _warn_once(message: str) -> None:
    # one line per reason and process: a sweep worker builds many controllers
    _LOG.warning("%s; using the in-memory NLP functions", message)


@contextlib.contextmanager
def _key_lock(path: Path) -> Iterator[None]:
    """An exclusive lock on ``path`` (POSIX ``flock``); a no-op where ``fcntl`` is missing."""
    try:
        import fcntl
    except ImportError:  # not POSIX: concurrent builds then only duplicate work
        yield
        return
    with open(path, "a+b") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def _build(source: str, target: Path, compiler: Tuple[str, ...]) -> None:
    """Compile ``source`` into ``target`` through a temporary file renamed into place."""
    directory = target.parent
    fd, c_tmp = tempfile.mkstemp(prefix=target.stem + ".", suffix=".c", dir=directory)
    so_fd, so_tmp = tempfile.mkstemp(prefix=target.stem + ".", suffix=".so.tmp", dir=directory)
    os.close(so_fd)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(source)
        cmd = [*compiler, *COMPILE_FLAGS, c_tmp, "-o", so_tmp, "-lm"]
        subprocess.run(cmd, check=True, capture_output=True, timeout=_COMPILE_TIMEOUT_S)
        os.replace(so_tmp, target)
    finally:
        for leftover in (c_tmp, so_tmp):
            with contextlib.suppress(FileNotFoundError):
                os.unlink(leftover)


@functools.cache
def _library(source: str, directory: str) -> Optional[str]:
    """The cached library of ``source`` in ``directory``, compiled on a miss; None on failure.

    Memoised per process: a second controller of the same structure neither hashes nor stats."""
    compiler = _compiler()
    if compiler is None:
        _warn_once("nMPC code generation: no C compiler (gcc, cc or $CC) found")
        return None
    key = hashlib.sha256(
        "\0".join(
            (str(ca.CasadiMeta.version()), " ".join(compiler + COMPILE_FLAGS), source)
        ).encode()
    ).hexdigest()[:32]
    root = Path(directory)
    target = root / f"nlp_{key}.so"
    if target.is_file():
        return str(target)
    try:
        root.mkdir(parents=True, exist_ok=True)
        with _key_lock(root / f"nlp_{key}.lock"):
            if not target.is_file():  # another process may have built it while we waited
                _LOG.info("nMPC code generation: compiling %s", target.name)
                _build(source, target, compiler)
    except subprocess.CalledProcessError as exc:
        # the reason without the temporary file names, so that it is logged once per process
        _LOG.debug("C build of %s failed: %s", target.name, exc.stderr.decode(errors="replace"))
        _warn_once(
            f"nMPC code generation: the C build with {compiler[0]} failed (exit {exc.returncode})"
        )
        return None
    except subprocess.TimeoutExpired:
        _warn_once(f"nMPC code generation: the C build took over {_COMPILE_TIMEOUT_S:.0f} s")
        return None
    except OSError as exc:
        _LOG.debug("C build of %s failed: %s", target.name, exc)
        _warn_once(
            f"nMPC code generation: cannot build in {root} ({exc.strerror or type(exc).__name__})"
        )
        return None
    return str(target)


def compiled_solver(
    solver: ca.Function, plugin: str, opts: Dict[str, Any], directory: Optional[Path] = None
) -> Tuple[ca.Function, Optional[Path]]:
    """``solver`` (an in-memory ``nlpsol`` of ``plugin``) evaluated from its compiled library.

    Returns the solver created from the library with ``opts`` and the library's path, or
    ``solver`` itself and None when the library cannot be built or loaded (logged once)."""
    lib = compiled_library(solver, directory)
    if lib is None:
        return solver, None
    try:
        return ca.nlpsol(solver.name(), plugin, str(lib), opts), lib
    except RuntimeError as exc:  # a foreign or damaged file under the library's name
        _LOG.debug("loading %s failed: %s", lib, exc)
        _warn_once(f"nMPC code generation: cannot load {lib}")
        return solver, None


def compiled_library(solver: ca.Function, directory: Optional[Path] = None) -> Optional[Path]:
    """The shared library of ``solver``'s NLP functions, built once per machine and cached.

    ``directory`` defaults to :func:`cache_dir`.  Returns None (logged once) when no compiler
    is present or the build fails; the caller then keeps the in-memory functions."""
    found = _library(generated_source(solver), str(directory or cache_dir()))
    return Path(found) if found else None
