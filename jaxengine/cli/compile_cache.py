"""JAX's persistent compilation cache for the command line: a second run of a verb on the same
shapes loads its compiled programs from disk instead of compiling them again (tens of seconds
for the simulator).

The cache lives in `$JAXENGINE_CACHE_DIR`, else `$XDG_CACHE_HOME/jaxengine/xla`, else
`~/.cache/jaxengine/xla`. JAX writes each entry to a temporary file and renames it into place,
so concurrent runs share one folder safely (at worst both compile the same program). A cache
already configured (`JAX_COMPILATION_CACHE_DIR`, or `jax.config`) is left as it is.
`jaxengine --no-cache VERB ...` or `JAXENGINE_NO_CACHE=1` turns it off.
"""

import os
from pathlib import Path


# Programs that compile faster than this are not written: the eager operations of the analysis
# compile in tens of milliseconds, and loading one costs about as much.
MIN_COMPILE_TIME_S = 0.1


def cache_dir() -> Path:
    """The folder the command line caches compiled programs in.

    !!! example
        ```python
        from jaxengine.cli.compile_cache import cache_dir
        cache_dir().name           # 'xla'
        ```
    """
    if os.environ.get("JAXENGINE_CACHE_DIR"):
        return Path(os.environ["JAXENGINE_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(Path.home(), ".cache")
    return Path(base) / "jaxengine" / "xla"


def enable_compile_cache() -> Path | None:
    """Point JAX's persistent compilation cache at `cache_dir()` unless one is configured or
    `JAXENGINE_NO_CACHE` is set; returns the folder in use (None: no cache).

    !!! example
        ```python
        from jaxengine.cli.compile_cache import enable_compile_cache
        enable_compile_cache()     # the folder in use: a cache JAX already had is kept
        ```
    """
    import jax

    if os.environ.get("JAXENGINE_NO_CACHE", "").strip() not in ("", "0"):
        return None
    configured = jax.config.jax_compilation_cache_dir or os.environ.get("JAX_COMPILATION_CACHE_DIR")
    if configured:
        return Path(configured)
    folder = cache_dir()
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None  # a read-only home: run without a cache rather than fail
    jax.config.update("jax_compilation_cache_dir", str(folder))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_TIME_S)
    return folder


def program_dir() -> Path | None:
    """The folder `jaxengine simulate` keeps its traced batch programs in (`je.maps.StoredProgram`):
    `programs/` in the compilation cache's folder; None with the cache off, or with
    `JAXENGINE_NO_PROGRAM_CACHE` set (compiled programs are still cached: the benchmark's
    comparison).

    !!! example
        ```python
        from jaxengine.cli.compile_cache import program_dir
        program_dir()              # <cache folder>/programs, or None under JAXENGINE_NO_CACHE
        ```
    """
    folder = enable_compile_cache()
    if folder is None or os.environ.get("JAXENGINE_NO_PROGRAM_CACHE", "").strip() not in ("", "0"):
        return None
    return folder / "programs"
