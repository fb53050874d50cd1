"""Bounds of the options every command shares (points, threads, workers, seeds, ports,
devices, hosts), checked before any work starts, each refused in one line.

The limits keep a typo from reaching the system: ``--threads 100000`` crashes torch's thread
pool, ``--n-points 100000000`` asks for tens of gigabytes, a negative or 23-digit seed fails
deep inside numpy or scikit-learn, ``--port 70000`` inside the web server's thread. The
command line applies :func:`check_options` to every command's arguments (:func:`checked`);
config dataclasses call the single checks from their ``__post_init__``.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import socket
import threading
from collections.abc import Callable, Mapping
from typing import Any, TypeVar

from grasp_studio.errors import GraspStudioError

# The label files' limit (2 million points, 48 MB); a cloud of that size voxelises in seconds.
MAX_POINTS = 2_000_000
# numpy, torch and scikit-learn all take seeds in [0, 2**32).
MAX_SEED = 2**32 - 1
HOST_LOOKUP_SECONDS = 5.0


class OptionError(GraspStudioError):
    """An option out of its range."""


def _flag(name: str) -> str:
    return name if name.startswith("-") else "--" + name.replace("_", "-")


def _integer(name: str, value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise OptionError(f"{_flag(name)} must be a whole number, got {value!r}")
    return value


def check_range(name: str, value: object, low: int, high: int) -> int:
    """``value`` as an int in ``[low, high]``.

    Raises:
        OptionError: naming the option and its range.
    """
    number = _integer(name, value)
    if not low <= number <= high:
        raise OptionError(f"{_flag(name)} must be between {low} and {high}, got {number}")
    return number


def max_threads() -> int:
    """The most threads or worker processes an option may ask for: four per CPU core."""
    return 4 * (os.cpu_count() or 1)


def check_threads(name: str, value: object) -> int:
    """Threads or workers: 0 (the default) up to :func:`max_threads`."""
    return check_range(name, value, 0, max_threads())


def check_seed(name: str, value: object) -> int:
    """A random seed in ``[0, 2**32)``."""
    return check_range(name, value, 0, MAX_SEED)


def check_points(name: str, value: object) -> int:
    """A number of points: 1 up to :data:`MAX_POINTS`."""
    return check_range(name, value, 1, MAX_POINTS)


def check_port(name: str, value: object) -> int:
    """A TCP port: 0 (any free one) up to 65535."""
    return check_range(name, value, 0, 65535)


def check_device(name: str, value: object) -> str:
    """``auto``, ``cpu``, or ``cuda``/``cuda:N`` if this torch build and machine have it.

    Raises:
        OptionError: an unknown device, or CUDA where there is none.
    """
    device = str(value)
    if device in ("auto", "cpu"):
        return device
    kind, _, index = device.partition(":")
    if kind != "cuda" or (index and not index.isdigit()):
        raise OptionError(f"{_flag(name)} {device}: use auto, cpu or cuda")
    import torch

    if not torch.cuda.is_available():
        reason = (
            "this torch build has no CUDA"
            if torch.version.cuda is None
            else "no CUDA device is visible"
        )
        raise OptionError(f"{_flag(name)} {device}: {reason} (torch {torch.__version__}); use cpu")
    if index and int(index) >= torch.cuda.device_count():
        raise OptionError(
            f"{_flag(name)} {device}: only {torch.cuda.device_count()} CUDA device(s) here"
        )
    return device


def resolve_host(name: str, value: object, *, seconds: float = HOST_LOOKUP_SECONDS) -> str:
    """Check that a host name or address resolves (within ``seconds``) before serving on it.

    Raises:
        OptionError: it does not resolve, or the lookup takes too long.
    """
    host = str(value)
    answer: list[BaseException | None] = []

    def look_up() -> None:
        try:
            socket.getaddrinfo(host, None)
            answer.append(None)
        except (OSError, UnicodeError) as error:
            answer.append(error)

    # A daemon thread: a lookup that never answers must not keep the process alive.
    thread = threading.Thread(target=look_up, daemon=True, name="host-lookup")
    thread.start()
    thread.join(seconds)
    if not answer:
        raise OptionError(f"{_flag(name)} {host}: no answer from the name lookup")
    if answer[0] is not None:
        error = answer[0]
        reason = getattr(error, "strerror", None) or str(error)
        raise OptionError(f"{_flag(name)} {host}: not a known host ({reason})")
    return host


# Option name → its check; the names are the commands' parameter (and config field) names.
OPTION_CHECKS: dict[str, Callable[[str, object], object]] = {
    "seed": check_seed,
    "threads": check_threads,
    "workers": check_threads,
    "n_points": check_points,
    "points": check_points,
    "port": check_port,
    "device": check_device,
    "host": resolve_host,
}


def check_options(values: Mapping[str, Any]) -> None:
    """Apply :data:`OPTION_CHECKS` to the options in ``values`` (and to the fields of the
    dataclasses among them, one level down).

    Raises:
        OptionError: the first option out of range.
    """
    for name, value in values.items():
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            check_options({f.name: getattr(value, f.name) for f in dataclasses.fields(value)})
        elif name in OPTION_CHECKS and value is not None:
            OPTION_CHECKS[name](name, value)


Command = TypeVar("Command", bound=Callable[..., Any])


def checked(command: Command) -> Command:
    """``command`` with :func:`check_options` applied to its keyword arguments first (the
    signature and docstring are kept, so the command line is generated as before)."""

    @functools.wraps(command)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        check_options(kwargs)
        for value in args:
            check_options({"": value})
        return command(*args, **kwargs)

    return wrapper  # type: ignore[return-value]
