"""Parameters changed while the daemon runs: checked, kept, and applied at a safe moment.

:class:`LiveParameters` holds the configuration in force (the file's, with the saved
parameter values laid over it at start-up) and takes each PARAM_SET from the
parameter protocol (:mod:`.mavlink.params`):

1. the value is checked exactly as the configuration file is
   (:meth:`~.parameters.ParamTable.apply`); a refused one changes nothing;
2. the configuration in force becomes the new one at once (so the PARAM_VALUE echo
   and every later read show it) and the file is written in a worker thread,
   coalesced (a burst of sets costs one write, and none of it the event loop);
3. it is applied to the control loop between ticks, never inside one: limits and
   path settings as they arrive (the event loop runs no tick while it handles a
   message), controller gains at the first tick boundary at which the daemon is
   not tracking (until then they are "pending", and the STATUSTEXT says so).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import threading
from collections.abc import Callable

from .config import Config
from .control.compose import path_limits_of, rover_limits_of, safety_params_of, tracker_of
from .control.tick import ControlSurface
from .parameters import (
    APPLY_NOT_TRACKING,
    APPLY_PATH,
    Param,
    ParamTable,
    load_saved,
    params_path,
    save_changes,
)

__all__ = ["LiveParameters"]

_log = logging.getLogger(__name__)
SAVE_DELAY_S = 0.5  # real seconds a burst of sets is coalesced over before one write


class LiveParameters:
    """The configuration in force and its tunable part (see the module docstring).

    Args:
        config: the configuration file's values (saved parameters are laid over it:
            build the control loop from :attr:`config`, then :meth:`attach` it).
        notify: sends a STATUSTEXT (text, MAV_SEVERITY) to the ground stations.

    Raises:
        ConfigError: the saved parameter file is unusable (see :func:`load_saved`).
    """

    def __init__(self, config: Config,
                 notify: Callable[[str, int], None] | None = None) -> None:
        self.config, self.saved = load_saved(config)
        self.table = ParamTable(self.config)
        self.control: ControlSurface | None = None
        self.notify = notify or (lambda text, severity: None)
        self._tracker_pending = False
        self._save_task: asyncio.Task[None] | None = None
        self._write_lock = threading.Lock()
        self.saves = 0
        self.save_errors = 0

    def attach(self, control: ControlSurface) -> None:
        """The control loop changes are applied to (built from :attr:`config`)."""
        self.control = control

    def value(self, param: Param) -> float:
        """The value in force."""
        return self.table.value(self.config, param)

    def set(self, param: Param, value: float) -> str:
        """Take a PARAM_SET; returns when it takes effect, in words.

        Raises:
            ParamRefusedError: the value is refused (the configuration is unchanged).
        """
        config = self.table.apply(self.config, param, value)
        assert self.control is not None, "attach() the control loop first"
        self.config = config
        self.saved.update(self.table.changes(param, value))
        self._schedule_save()
        _log.info("event=param_set name=%s value=%g", param.name, self.value(param))
        if param.applies == APPLY_NOT_TRACKING:
            self._tracker_pending = True
            return self.apply_pending() or "when the daemon is not tracking"
        restarted = self.control.retune(rover_limits_of(config), safety_params_of(config),
                                        path_limits_of(config), config.path.max_lead_m,
                                        config.limits.speed_lag_s)
        if param.applies == APPLY_PATH:
            return "now: the path is built again from the rover" if restarted else "now"
        return "now"

    def apply_pending(self) -> str | None:
        """Between ticks: a held-back controller change, if the daemon is not tracking.

        Returns "now" if it was applied, None if nothing was (or still is) pending.
        """
        if not self._tracker_pending or self.control is None:
            return None
        if not self.control.replace_tracker(tracker_of(self.config)):
            return None
        self._tracker_pending = False
        _log.info("event=tracker_retuned type=%s gains=%s", self.config.controller.type,
                  dict(self.config.controller.gains))
        return "now"

    @property
    def tracker_pending(self) -> bool:
        """A controller change waits for the daemon to stop tracking."""
        return self._tracker_pending

    # ----------------------------------------------------------------- persistence

    def _schedule_save(self) -> None:
        try:
            loop = asyncio.get_running_loop()
        except RuntimeError:  # no event loop (unit tests, tools): write now
            self._write(dict(self.saved))
            return
        if self._save_task is None or self._save_task.done():
            self._save_task = loop.create_task(self._save_later())

    async def _save_later(self) -> None:
        await asyncio.sleep(SAVE_DELAY_S)
        await asyncio.to_thread(self._write, dict(self.saved))  # (the copy: on the loop)

    def _write(self, values: dict[str, object]) -> None:
        path = params_path(self.config)
        with self._write_lock:  # a flush and a delayed save never write the file at once
            try:
                save_changes(path, values)
                self.saves += 1
            except OSError as exc:  # the value is in force; it would be lost at a restart
                self.save_errors += 1
                _log.error("event=params_save_failed path=%s error=%r", path, str(exc))
                self.notify(f"neurotrack: cannot save parameters: {exc}"[:150], 3)

    async def flush(self) -> None:
        """Write a save still waiting for its delay now (on the way out)."""
        task = self._save_task
        if task is None or task.done():
            return
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task
        await asyncio.to_thread(self._write, dict(self.saved))
