"""Cells as Ray tasks: reach a cluster (failing fast), then stream the records back.

Each task still runs its cell through :func:`experiments.cell_process.run_cell_isolated`
(own child process, hard kill); the driver writes the results file as for a
local run.
"""

from __future__ import annotations

import os
import socket
import sys
from collections.abc import Generator, Sequence
from pathlib import Path
from typing import Any

from experiments.cell_process import CellFunction, RunnerError, failure_record, run_cell_isolated
from experiments.results import Cell
from planning.agent.report import ExitReason

__all__ = [
    "RAY_CONNECT_TIMEOUT_S",
    "require_ray",
    "check_ray_reachable",
    "connect_ray",
    "run_on_ray",
]


def require_ray() -> None:
    """Raise :class:`RunnerError` with the install command when Ray is missing."""
    try:
        import ray  # noqa: F401
    except ImportError as exc:
        raise RunnerError(
            "--ray needs the 'ray' package: pip install 'boxel-tamp[cluster]' (or pip install ray)"
        ) from exc


#: Seconds to wait for a Ray cluster's port before giving up.
RAY_CONNECT_TIMEOUT_S = 5.0


def check_ray_reachable(address: str, timeout_s: float = RAY_CONNECT_TIMEOUT_S) -> None:
    """Fail fast when a Ray cluster address does not answer on its port.

    ``"local"`` and ``"auto"`` are not probed (Ray itself answers at once for
    those). ``ray://HOST[:PORT]`` is a Ray client address (port 10001 by
    default); ``HOST[:PORT]`` a cluster's GCS (port 6379 by default).

    Raises:
        RunnerError: malformed address, or nothing accepts a connection
            within ``timeout_s`` [s].
    """
    if address in ("local", "auto"):
        return
    rest, default_port = (address[6:], 10001) if address.startswith("ray://") else (address, 6379)
    host, _, port_text = rest.rpartition(":") if ":" in rest else (rest, "", "")
    try:
        port = int(port_text) if port_text else default_port
    except ValueError:
        port = -1
    if not host or not 0 < port < 65536:
        raise RunnerError(
            f"--ray: {address!r} is not allowed; use auto, local, HOST:PORT or ray://HOST:PORT",
            address,
        )
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            pass
    except OSError as exc:
        raise RunnerError(
            f"--ray: cannot reach {address!r} ({host}:{port}: {exc.strerror or exc}) within "
            f"{timeout_s:g} s; is the cluster up? (--ray local starts one here)",
            address,
        ) from exc


def connect_ray(address: str, workers: int | None = None) -> bool:
    """Connect to Ray unless already connected; returns whether this call connected.

    Args:
        address: ``"local"`` starts a Ray instance on this machine (``workers``
            CPUs, default all); ``"auto"`` joins the running cluster; anything
            else is a cluster address such as ``"ray://head:10001"``.
        workers: CPUs of a local instance.

    Raises:
        RunnerError: Ray is missing, the address does not answer, or Ray
            refuses to connect.
    """
    check_ray_reachable(address)
    require_ray()
    import ray

    if ray.is_initialized():
        return False
    kwargs: dict[str, Any] = {"ignore_reinit_error": True, "log_to_driver": False}
    if address == "local":
        kwargs["include_dashboard"] = False
        if workers:
            kwargs["num_cpus"] = workers
    else:
        kwargs["address"] = address
    # Workers import this package (and any cell module beside it) from the
    # driver's tree, as the driver does, even when it is not installed.
    root = str(Path(__file__).resolve().parent.parent)
    paths = [root] + [p for p in sys.path if p.startswith(root) and p != root]
    if os.environ.get("PYTHONPATH"):
        paths.append(os.environ["PYTHONPATH"])
    kwargs["runtime_env"] = {"env_vars": {"PYTHONPATH": os.pathsep.join(paths)}}
    try:
        ray.init(**kwargs)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        raise RunnerError(f"--ray {address}: cannot connect: {exc}", address) from exc
    return True


def run_on_ray(
    cells: Sequence[Cell], function: CellFunction, workers: int | None, grace_s: float
) -> Generator[dict[str, Any], None, None]:
    """Run ``cells`` as Ray tasks (``workers`` in flight, default the cluster's CPUs).

    Yields each record as its task finishes; a failed task gives an ``error``
    record. Unfinished tasks are cancelled when the caller stops iterating.
    The caller connects first (:func:`connect_ray`).
    """
    import ray

    remote = ray.remote(num_cpus=1, max_retries=0)(run_cell_isolated)
    in_flight = workers or max(1, int(ray.cluster_resources().get("CPU", 1)))
    queue = list(cells)
    refs: dict[Any, Cell] = {}
    try:
        while queue or refs:
            while queue and len(refs) < in_flight:
                cell = queue.pop(0)
                ref = remote.remote(
                    cell.to_dict(), function.spec, grace_s, "forkserver", None, function.preload
                )
                refs[ref] = cell
            ready, _ = ray.wait(list(refs), num_returns=1, timeout=1.0)
            for ref in ready:
                cell = refs.pop(ref)
                try:
                    yield ray.get(ref)
                except ray.exceptions.RayError as exc:
                    yield failure_record(cell, ExitReason.ERROR, f"ray task failed: {exc}", 0.0)
    finally:
        for ref in refs:
            ray.cancel(ref, force=True)
