"""`--engine ray`: the runs of a sweep as Ray tasks, one per run (docs/twin.md, "Engines").

Ray is optional (the `cluster` extra). Without an address a local Ray runtime is started with
`jobs` CPUs and shut down afterwards; with one (`auto`, `ray://head:10001`) the tasks go to that
cluster, whose workers need this package installed and the output folder on shared storage.
"""
import logging
import os
from typing import Any, Callable, Iterator, Optional, Sequence, Tuple

from smartbsp.errors import InputError

log = logging.getLogger(__name__)


def run_on_ray(fn: Callable[[Any], Any], tasks: Sequence[Any], keys: Sequence[Any], jobs: int,
               address: Optional[str] = None) -> Iterator[Tuple[Any, Any]]:
    """Yield (key, fn(task)) for every task as its Ray task finishes (in finishing order)."""
    try:
        import ray
    except ImportError as exc:
        raise InputError("--engine ray needs Ray: pip install 'smartbsp[cluster]'") from exc
    if not tasks:
        return
    started = not ray.is_initialized()
    if started:
        # a local runtime's workers import this package from where the driver does
        env = {"env_vars": {"PYTHONPATH": os.environ["PYTHONPATH"]}} if os.environ.get("PYTHONPATH") else None
        if address is None:
            ray.init(num_cpus=jobs, include_dashboard=False, log_to_driver=False, runtime_env=env)
        else:
            ray.init(address=address, log_to_driver=False, runtime_env=env)
        log.info("ray: %s, %g CPUs", address or "local runtime", ray.cluster_resources().get("CPU", 0))
    try:
        remote = ray.remote(num_cpus=1)(fn)
        pending = {remote.remote(t): k for t, k in zip(tasks, keys)}
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                key = pending.pop(ref)
                try:
                    yield key, ray.get(ref)
                except ray.exceptions.RayTaskError as exc:
                    cause = getattr(exc, "cause", None)
                    if isinstance(cause, InputError):
                        raise cause from None
                    raise
    finally:
        if started:
            ray.shutdown()
