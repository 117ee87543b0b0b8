"""Connecting to Ray: the one place that checks an address and starts or joins an instance.

Generation's actors (`bila_sim.data.ray_backend`, ``bila-sim generate --ray``) and the table's jobs
(``bila-model table --ray``) both connect here, so that ``--ray ADDRESS`` means the same to both: a
process already connected keeps its connection, ``local`` (or no address) starts a local instance that
is shut down afterwards, and an address nobody listens on is refused at once. ray is imported only
when a connection is asked for (``import bila_sim`` never imports it).
"""

from __future__ import annotations

import socket
from collections.abc import Iterator
from contextlib import contextmanager

from bila_sim.errors import ConfigError, MissingDependencyError


def import_ray():
    """The ray module; a one-line error naming the extra to install when it is missing."""
    try:
        import ray
    except ImportError:
        raise MissingDependencyError("--ray needs Ray: pip install -e '.[ray]'") from None
    return ray


def check_ray_address(address: str) -> None:
    """Refuse a ``host:port`` (or ``ray://host:port``) nobody listens on at once: Ray itself would wait for
    minutes before it gives up."""
    host, _, port = address.removeprefix("ray://").rpartition(":")
    if not host or not port.isdigit():
        return  # "auto", or a form Ray resolves itself
    try:
        socket.create_connection((host, int(port)), timeout=10).close()
    except OSError as error:
        raise ConfigError(f"--ray {address}: no Ray cluster answers there ({error}); start one with "
                          "`ray start --head`, or give --ray no address for a local instance") from None


@contextmanager
def connect_ray(address: str | None, num_cpus: int | None) -> Iterator[object]:
    """The ray module, connected: to the instance this process already joined, else to ``address``
    (``host:port``, ``auto``, ``ray://host:10001``), else (``None`` or ``"local"``) to a new local
    instance of ``num_cpus`` CPUs, which is shut down on leaving."""
    ray = import_ray()
    if ray.is_initialized():
        yield ray
        return
    local = address in (None, "", "local")
    kwargs = {"num_cpus": num_cpus} if local else {}
    if not local:
        check_ray_address(address)
    try:
        ray.init(address="local" if local else address, include_dashboard=False if local else None,
                 logging_level="WARNING", log_to_driver=True, **kwargs)
    except (ConnectionError, ValueError, RuntimeError) as error:
        raise ConfigError(f"--ray {address}: cannot connect to a Ray cluster there ({error})") from None
    try:
        yield ray
    finally:
        ray.shutdown()
