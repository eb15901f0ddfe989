"""The `jaxengine` console command: gives XLA one CPU device per core for `jaxengine simulate`,
then runs the command line (`jaxengine.cli.app`).

XLA runs the simulator's small kernels on one core per device, so the batches of a map are split
across devices (`je.maps.simulate_batch` shards over all of them); the device count has to be
set before jax starts, which importing `jaxengine` already does. `JAXENGINE_CPU_DEVICES=N` sets
another count (1: one device); an `XLA_FLAGS` that already sets it is left as it is.

!!! example
    ```bash
    jaxengine simulate --map design.toml --out run.h5       # every core
    JAXENGINE_CPU_DEVICES=1 jaxengine simulate --out demo.h5  # one
    ```
"""

import os
import sys


FLAG = "--xla_force_host_platform_device_count"


def _verb(argv: list[str]) -> str | None:
    """The verb: the first argument that is not an option (the global options take no value)."""
    return next((a for a in argv if not a.startswith("-")), None)


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))  # the cores this process may use, not the host's
    except AttributeError:
        return os.cpu_count() or 1


def cpu_device_flags(argv: list[str], environ: dict[str, str]) -> str | None:
    """The `XLA_FLAGS` to run `argv` with, None to leave them as they are.

    !!! example
        ```python
        from jaxengine_start import cpu_device_flags
        cpu_device_flags(["simulate", "--out", "a.h5"], {"JAXENGINE_CPU_DEVICES": "4"})
        # "--xla_force_host_platform_device_count=4"
        ```
    """
    flags = environ.get("XLA_FLAGS", "")
    if _verb(argv) != "simulate" or FLAG in flags:
        return None
    given = environ.get("JAXENGINE_CPU_DEVICES", "").strip()
    try:
        n = int(given) if given else _cores()
    except ValueError:
        raise SystemExit(
            f"JAXENGINE_CPU_DEVICES={given!r} is not a whole number; give a device count such as 2"
        ) from None
    return None if n <= 1 else f"{flags} {FLAG}={n}".strip()


def ray_local(argv: list[str]) -> bool:
    """Whether `argv` runs `simulate --ray local`: its Ray cluster starts before jaxengine
    imports (`jaxengine_ray.start_local`), so that the two overlap.

    !!! example
        ```python
        from jaxengine_start import ray_local
        ray_local(["simulate", "--out", "a.zarr", "--ray", "local"])   # True
        ```
    """
    if _verb(argv) != "simulate":
        return False
    pairs = zip(argv, [*argv[1:], ""])
    return any((a, b) == ("--ray", "local") or a == "--ray=local" for a, b in pairs)


def main() -> None:
    flags = cpu_device_flags(sys.argv[1:], dict(os.environ))
    if flags is not None:
        os.environ["XLA_FLAGS"] = flags
    if ray_local(sys.argv[1:]):
        import jaxengine_ray

        jaxengine_ray.start_local()
    from jaxengine.cli import app

    app()


if __name__ == "__main__":
    main()
