"""What a later run reuses: XLA's compiled programs (JAX's persistent compilation cache) and
lie_opt's traced programs (:func:`stored_jit`: exported StableHLO, so that a later process
with the same problem structure skips tracing and lowering as well as compilation)."""

from __future__ import annotations

import functools
import hashlib
import os
import tempfile
from pathlib import Path
from typing import Any, Callable

import jax
import jax.extend
from jax.experimental.compilation_cache import compilation_cache as _jax_cache
import numpy as np

from .platforms import default_platform

__all__ = ["enable_compilation_cache", "disable_compilation_cache", "default_cache_dir", "compiler_options",
           "stored_jit"]

_state: dict[str, Any] = {"programs": None, "jax_settings": None}


def default_cache_dir() -> Path:
    """``$LIE_OPT_CACHE_DIR``, else ``$XDG_CACHE_HOME/lie_opt/jax``, else ``~/.cache/lie_opt/jax``."""
    if os.environ.get("LIE_OPT_CACHE_DIR"):
        return Path(os.environ["LIE_OPT_CACHE_DIR"]).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "lie_opt" / "jax"


def enable_compilation_cache(path: str | os.PathLike | None = None, programs: bool = True) -> Path | None:
    """Keep compiled programs on disk in ``path`` (default :func:`default_cache_dir`) for later
    processes; returns the folder, or None when ``LIE_OPT_NO_CACHE=1`` turns it off (as
    :func:`disable_compilation_cache`).

    It turns on JAX's persistent compilation cache for every program (this affects every later
    compilation in the process, yours included) and, with ``programs``, lie_opt's store of
    traced solves in ``path/programs`` (:func:`stored_jit`). A later call with another folder
    moves both there. Entries are written atomically, so several processes may share the
    folder."""
    if os.environ.get("LIE_OPT_NO_CACHE") == "1":
        disable_compilation_cache()
        return None
    folder = Path(path).expanduser() if path is not None else default_cache_dir()
    folder.mkdir(parents=True, exist_ok=True)
    if _state["jax_settings"] is None:  # the caller's own, restored by disable_compilation_cache
        _state["jax_settings"] = {k: getattr(jax.config, k) for k in _JAX_CACHE_SETTINGS}
    _set_jax_cache(jax_compilation_cache_dir=str(folder), jax_persistent_cache_min_compile_time_secs=0.0,
                   jax_persistent_cache_min_entry_size_bytes=0)
    _state["programs"] = None
    if programs:
        try:
            (folder / "programs").mkdir(exist_ok=True)
            _state["programs"] = folder / "programs"
        except OSError:  # a read-only cache: compiled programs are still read, none stored
            pass
    return folder


def disable_compilation_cache() -> None:
    """Undo :func:`enable_compilation_cache`: lie_opt's store of traced solves off, and JAX's
    cache settings as they were before the first enable (so its cache is off unless you had
    set a folder yourself)."""
    _state["programs"] = None
    if _state["jax_settings"] is not None:
        _set_jax_cache(**_state["jax_settings"])
        _state["jax_settings"] = None


_JAX_CACHE_SETTINGS = ("jax_compilation_cache_dir", "jax_persistent_cache_min_compile_time_secs",
                       "jax_persistent_cache_min_entry_size_bytes")


def _set_jax_cache(**settings: Any) -> None:
    """Set JAX's cache options, then restart its cache: JAX opens the cache once, at the first
    compilation, and would keep writing to the folder it opened first."""
    for k, v in settings.items():
        jax.config.update(k, v)
    _jax_cache.reset_cache()


# ----------------------------------------------------------------------------- the program store
@functools.lru_cache(maxsize=1)
def _source_digest() -> str:
    """A digest of lie_opt's own source: a stored program is reused only by the same code."""
    root = Path(__file__).resolve().parent.parent
    h = hashlib.sha256()
    for f in sorted(root.rglob("*.py")):
        h.update(str(f.relative_to(root)).encode())
        h.update(f.read_bytes())
    return h.hexdigest()


@functools.lru_cache(maxsize=1)
def _optax_version() -> str:
    """optax's version: its line search is traced into BFGS programs (read without importing it)."""
    from importlib import metadata

    try:
        return metadata.version("optax")
    except metadata.PackageNotFoundError:
        return "none"


class _Unstorable(Exception):
    """The arguments hold something whose content cannot be fingerprinted (a callable, a user
    class): the program is traced as usual."""


def _plain(value: Any) -> str:
    """A canonical text of static pytree data (tuples of numbers and names, model sources)."""
    from .model import MujocoSource

    if value is None or isinstance(value, (bool, int, str)):
        return repr(value)
    if isinstance(value, float):
        return float.hex(value)
    if isinstance(value, (tuple, list)):
        return "(" + ",".join(_plain(v) for v in value) + ")"
    if isinstance(value, MujocoSource):
        return "mjb:" + value._digest.hex()
    if isinstance(value, np.ndarray) and value.dtype != object:
        return f"nd{value.dtype.str}{value.shape}:" + hashlib.sha256(value.tobytes()).hexdigest()
    raise _Unstorable(type(value).__name__)


def _structure(treedef) -> str:
    """The tree's node types and static data; only builtin containers and lie_opt's classes,
    whose code is covered by :func:`_source_digest`."""
    node = treedef.node_data()
    if node is None:
        return "*"
    kind, aux = node
    if kind in (tuple, list, dict, type(None)):
        name = kind.__name__
    elif kind.__module__.startswith("lie_opt."):
        name = f"{kind.__module__}.{kind.__qualname__}"
    else:
        raise _Unstorable(kind.__qualname__)
    kids = ",".join(_structure(c) for c in treedef.children())
    return f"{name}[{_plain(aux)}]({kids})"


def _fingerprint(name: str, treedef, leaves: list, static: dict) -> str:
    avals = [jax.typeof(x) for x in leaves]
    config = jax.config
    parts = [
        name, _source_digest(), jax.__version__, jax.lib.__version__, _optax_version(),
        jax.default_backend(),
        str(jax.devices()[0].device_kind), _structure(treedef),
        ";".join(f"{a.dtype}{a.shape}{'w' if a.weak_type else ''}" for a in avals),
        repr(sorted(static.items())), repr(config.jax_enable_x64),
        repr(config.jax_default_matmul_precision), repr(config.jax_numpy_dtype_promotion),
        repr(config.jax_debug_nans), repr(config.jax_debug_infs),
    ]
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()


# XLA's CPU compiler options for lie_opt's own programs (they do not touch the user's): the
# classic elemental emitters for fused loops compile the two-link and Panda solves and the bare
# derivative passes in 30-50 % less time than the newer MLIR fusion emitters (the closed chains'
# in about the same), and run as fast, within the spread of +-8 %
# (benchmarks/results/cold_start_cpu/).
CPU_COMPILER_OPTIONS = {"xla_cpu_use_fusion_emitters": False}


# ``LIE_OPT_FAST_COMPILE=1`` (the command line's ``--fast-compile``) adds XLA's backend (LLVM)
# optimization level 0 and drops XLA's while-loop simplifier and loop-invariant code motion: on a
# CPU the case studies' solve programs compile in a quarter to a third of the time and run 2.5-4x
# slower (benchmarks/results/cold_start_cpu/, "Fast compilation" and "While-loop passes at level
# 0").
FAST_COMPILE_OPTIONS = {
    "xla_backend_optimization_level": 0,
    "xla_disable_hlo_passes": "while-loop-invariant-code-motion,simplify-while-loops",
}


def compiler_options() -> dict | None:
    """The XLA compiler options lie_opt compiles its own programs with on the platform of JAX's
    default device (that of ``jax.default_device`` where one is set, else the default backend);
    None where it uses XLA's defaults (off the CPU, or with ``LIE_OPT_XLA_DEFAULTS=1``; arrays
    committed to another platform than the default device's compile with the default device's
    options). With ``LIE_OPT_FAST_COMPILE=1`` also LLVM's
    optimization level 0 without XLA's while-loop simplifier and loop-invariant code motion, for
    programs that run once. For a solve under your own ``jax.jit``, pass them to it,
    ``jax.jit(f, compiler_options=lie_opt.compiler_options())``, to compile as fast."""
    if default_platform() != "cpu" or os.environ.get("LIE_OPT_XLA_DEFAULTS") == "1":
        return None
    options = dict(CPU_COMPILER_OPTIONS)
    if os.environ.get("LIE_OPT_FAST_COMPILE") == "1":
        options.update(FAST_COMPILE_OPTIONS)
    return options


def _at_top_level() -> bool:
    """True outside any transformation (where a jit may take compiler options): the current
    trace is JAX's evaluation trace, not a jit's, vmap's or grad's."""
    return type(jax.extend.core.find_top_trace(())).__name__ == "EvalTrace"


def _on_default_platform(leaves: list) -> bool:
    """True where the arguments live on the default backend and no other default device is set
    (the stored programs are exported for the default backend)."""
    if jax.config.jax_default_device is not None:
        return False
    backend = jax.default_backend()
    return all(d.platform == backend for x in leaves if isinstance(x, jax.Array) for d in x.devices())


class StoredJit:
    """``jax.jit(fn, static_argnames=...)`` whose eager calls, once :func:`enable_compilation_cache`
    has turned the store on, run a program exported to disk (``jax.export``), keyed by everything
    the trace depends on: lie_opt's source, the JAX version and backend, the arguments' pytree
    structure, static data, shapes and dtypes, the static arguments and the tracing config. A
    later process calling with the same key loads the program instead of tracing it (XLA's
    compilation then comes from the persistent cache). Traced calls (under jit, vmap, grad),
    arguments whose structure holds callables or user classes, and programs JAX cannot export
    take the plain jit path. ``fn`` must return builtin containers of arrays. Every program is
    compiled with :func:`compiler_options`."""

    def __init__(self, fn: Callable, static_argnames: tuple[str, ...] = (), store: bool = True):
        self._fn = fn
        self._name = f"{fn.__module__}.{fn.__qualname__}"
        self._static = tuple(static_argnames)
        self._store = store
        self._jits: dict[tuple[str, str], Callable] = {}
        self._nested = jax.jit(fn, static_argnames=static_argnames)  # inside another trace
        self._calls: dict[tuple[Path, str], Callable | None] = {}
        functools.update_wrapper(self, fn)

    @property
    def jit(self) -> Callable:
        """The plain ``jax.jit`` of the function, with lie_opt's compiler options."""
        options = compiler_options()
        key = (default_platform(), repr(options))
        if key not in self._jits:
            self._jits[key] = jax.jit(self._fn, static_argnames=self._static,
                                      compiler_options=options)
        return self._jits[key]

    def __call__(self, *args, **static):
        self._check_static(static)
        leaves, treedef = jax.tree_util.tree_flatten(args)
        if not _at_top_level() or any(isinstance(x, jax.core.Tracer) for x in leaves):
            return self._nested(*args, **static)  # inside a user's jit, vmap or grad
        path = self._stored_path(treedef, leaves, static)
        if path is None:
            return self.jit(*args, **static)
        call = self._stored_call(path, treedef, leaves, static)
        return self.jit(*args, **static) if call is None else call(*leaves)

    def compile(self, *args, **static) -> Callable:
        """The program for these arguments, compiled now (from the stored program where there
        is one, XLA's executable from the persistent cache where it has it), as a function of
        positional arguments of the same structure, shapes and dtypes. Call at the top level
        (outside any trace)."""
        self._check_static(static)
        if not _at_top_level():
            raise TypeError(f"{self._name}.compile: call outside jit, vmap and grad")
        leaves, treedef = jax.tree_util.tree_flatten(args)
        path = self._stored_path(treedef, leaves, static)
        call = None if path is None else self._stored_call(path, treedef, leaves, static)
        exe = (self.jit.lower(*args, **static) if call is None else call.lower(*leaves)).compile()

        def run(*a):
            flat, tree = jax.tree_util.tree_flatten(a)
            if tree != treedef:
                raise TypeError(f"{self._name}: compiled for arguments of structure {treedef}, got {tree}")
            return exe(*a) if call is None else exe(*flat)

        return run

    def _check_static(self, static: dict) -> None:
        if not set(static) <= set(self._static):
            raise TypeError(f"{self._name}: keyword arguments must be static ({self._static}), "
                            f"got {sorted(static)}")

    def _stored_path(self, treedef, leaves, static) -> Path | None:
        """The program's file in the store; None where the call takes the plain jit path."""
        folder = _state["programs"]
        if (not self._store or folder is None or jax.config.jax_disable_jit
                or not _on_default_platform(leaves)):
            return None
        try:
            return folder / f"{_fingerprint(self._name, treedef, leaves, static)}.jaxexport"
        except _Unstorable:
            return None

    def _stored_call(self, path: Path, treedef, leaves, static) -> Callable | None:
        key = (path, repr(compiler_options()))  # the options may change (LIE_OPT_FAST_COMPILE)
        if key not in self._calls:
            self._calls[key] = self._load(path, treedef, leaves, static)
        return self._calls[key]

    def _load(self, path: Path, treedef, leaves, static) -> Callable | None:
        """The stored program's jitted call: read from ``path``, else exported and written there;
        None where JAX cannot export it."""
        exported = None
        if path.exists():
            try:
                exported = jax.export.deserialize(bytearray(path.read_bytes()))
            except Exception:  # a truncated or foreign file: export it anew
                exported = None
        if exported is None:
            def flat(*xs):
                return self._fn(*jax.tree_util.tree_unflatten(treedef, xs), **static)

            flat.__name__ = flat.__qualname__ = self._fn.__name__  # as traces and logs name it
            specs = [jax.ShapeDtypeStruct(np.shape(x), jax.typeof(x).dtype,
                                          weak_type=jax.typeof(x).weak_type) for x in leaves]
            try:
                exported = jax.export.export(jax.jit(flat))(*specs)
                data = exported.serialize()
            except Exception:
                return None
            _write_atomically(path, data)
        return jax.jit(exported.call, compiler_options=compiler_options())


def _write_atomically(path: Path, data: bytes) -> None:
    """Write ``path`` via a temporary file and a rename, so that a concurrent reader sees the
    old file or the new one; a folder that cannot be written leaves the program unstored."""
    tmp = None
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.chmod(tmp, 0o644)  # readable by every process sharing the folder, as JAX's entries
        os.replace(tmp, path)
    except OSError:
        if tmp is not None and os.path.exists(tmp):
            os.remove(tmp)


def stored_jit(static_argnames: tuple[str, ...] = (), store: bool = True) -> Callable[[Callable], StoredJit]:
    """Decorator: :class:`StoredJit` of the function; ``store=False`` for programs whose
    results are not builtin containers (they get lie_opt's compiler options only)."""
    return lambda fn: StoredJit(fn, static_argnames, store)
