"""Saved state of a node: the `~/save`, `~/load` and `~/reset` services (std_srvs/Trigger), and
the parameters `state_dir`, `load_on_start` and `autosave_period_s`. The parameters are declared
when this is made (the node's __init__), the services and the timer by `start()` (its configure).

The node provides save(path) / load(path) / reset() callables that return a line for the Trigger
response and raise StateError (or InputError) on a missing or corrupt state: the service then
answers success=false with that message; the node never dies on it."""
from __future__ import annotations

from pathlib import Path
from typing import Callable

from std_srvs.srv import Trigger

from ..core.errors import PerimeterError
from .base import GraphNode


class StateServices:
    """State file `<state_dir>/<file_name>`; autosave when `revision()` moved since the last save."""

    def __init__(self, node: GraphNode, file_name: str, *, save: Callable[[Path], str],
                 load: Callable[[Path], str], reset: Callable[[], str], revision: Callable[[], int]):
        self.node = node
        self._save, self._load, self._reset, self._revision = save, load, reset, revision
        state_dir = node.param('state_dir', '~/.perimeter/state', 'folder of the saved state (~/save, ~/load, '
                                                                  'autosave, load_on_start)')
        self.path = Path(state_dir).expanduser() / file_name
        self.load_on_start = bool(node.param('load_on_start', False, 'load the saved state when the node starts '
                                                                     '(continue where it stopped)'))
        self.autosave_period_s = float(node.param('autosave_period_s', 0.0, 'save the state this often when it '
                                                  'changed (s; 0: off)', (0.0, 3600.0)))
        self.saved_revision = None

    def save(self) -> str:
        revision = self._revision()
        message = self._save(self.path)
        self.saved_revision = revision
        return message

    def load(self) -> str:
        message = self._load(self.path)
        self.saved_revision = self._revision()
        return message

    def reset(self) -> str:
        return self._reset()

    def start(self) -> None:
        """Called by the node's configure: make the services and the autosave timer, then load the
        saved state if load_on_start is set (a missing file: start empty; a corrupt one: start empty
        and warn)."""
        node = self.node
        node.create_service(Trigger, '~/save', lambda req, res: self._serve(res, 'save', self.save))
        node.create_service(Trigger, '~/load', lambda req, res: self._serve(res, 'load', self.load))
        node.create_service(Trigger, '~/reset', lambda req, res: self._serve(res, 'reset', self.reset))
        if self.autosave_period_s > 0:
            node.create_timer(self.autosave_period_s, self._autosave)
        self.saved_revision = self._revision()  # the state at start counts as saved: no autosave of an empty start
        if not self.load_on_start:
            return
        if not self.path.is_file():
            self.node.get_logger().info(f'load_on_start: no saved state at {self.path} yet, starting empty')
            return
        try:
            self.node.get_logger().info(f'load_on_start: {self.load()}')
        except PerimeterError as err:
            self.node.warn('state_load_failed', f'load_on_start: {err}; starting empty')

    def _serve(self, response, action: str, call: Callable[[], str]):
        try:
            response.message = call()
            response.success = True
        except PerimeterError as err:
            response.success, response.message = False, str(err)
        except Exception as err:  # noqa: BLE001 -- a failed service call must not take the node down
            response.success, response.message = False, f'{action} failed unexpectedly: {err!r}'
            self.node.warn(f'{action}_error', response.message)
        return response

    def _autosave(self) -> None:
        if self._revision() == self.saved_revision:
            return
        try:
            with self.node.timed('autosave'):
                self.save()
            self.node.counters['autosaves'] += 1
            self.node.faults.pop('autosave', None)
        except Exception as err:  # noqa: BLE001 -- keep fusing; the next period tries again
            self.node.faults['autosave'] = f'autosave to {self.path} failed: {err}'
            self.node.warn('autosave_failed', self.node.faults['autosave'])
