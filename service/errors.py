"""The daemon's exceptions, split by the phase in which they happen.

Shaped like python-can's ``can/exceptions.py``: callers catch by phase, and a
start-up failure is never confused with a fault during operation::

    ServiceError                        base of everything the daemon raises on purpose
    +-- InitializationError             before the control loop runs (exit status 2 or 1)
        +-- ConfigError                 bad configuration: every problem, with its dotted key
        +-- TransportUnavailable        a backend cannot be imported (missing dependency)

There is no branch for the running phase on purpose: once the control loop runs,
a fault (a stale or implausible pose, the vehicle silent or out of GUIDED, a link
that closed) is an input to the safety state machine (``service/control/safety.py``),
which brings the rover to rest and reports why. An exception there could only end
the loop that streams the stop.

``neurotrack.service.transports.base.TransportError`` (raised by backends while
opening or sending) stays outside this tree on purpose: it belongs to the
transport interface, which must not import the daemon. The daemon reports it
like an :class:`InitializationError` when it happens during start-up, and counts
it (the tick goes on) when a send fails while running.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass


class ServiceError(Exception):
    """Base class of the daemon's own errors."""


class InitializationError(ServiceError):
    """The daemon could not start (configuration, dependencies, links)."""


@dataclass(frozen=True, slots=True)
class ConfigProblem:
    """One thing wrong with a configuration.

    Attributes:
        key: dotted key of the offending setting (``controller.k2``), or ``""``
            for the file as a whole.
        message: what is wrong, with the offending value (``must be > 0, got -1``).
    """

    key: str
    message: str

    def __str__(self) -> str:
        return f"{self.key}: {self.message}" if self.key else self.message


class ConfigError(InitializationError):
    """A configuration is invalid. Carries every problem found, not just the first.

    Attributes:
        problems: each problem with its dotted key, in the order found.
        source: the file the configuration came from, if any.
    """

    def __init__(self, problems: Iterable[ConfigProblem], source: str | None = None) -> None:
        self.problems: tuple[ConfigProblem, ...] = tuple(problems)
        self.source = source
        where = f" in {source}" if source else ""
        count = len(self.problems)
        head = f"{count} configuration problem{'s' if count != 1 else ''}{where}"
        super().__init__(head + ":\n" + "\n".join(f"  {p}" for p in self.problems))

    @classmethod
    def single(cls, key: str, message: str, source: str | None = None) -> ConfigError:
        """A ConfigError with one problem."""
        return cls([ConfigProblem(key, message)], source)

    @property
    def keys(self) -> tuple[str, ...]:
        """The dotted keys of all problems (for tests and tooling)."""
        return tuple(p.key for p in self.problems)


class TransportUnavailable(InitializationError):  # noqa: N818 (name pinned by the interface)
    """A transport backend could not be imported (raised from the ImportError)."""
