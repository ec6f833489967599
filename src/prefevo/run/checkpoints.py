"""Checkpoints and pickled user models written by any version of prefevo, read by this one.

A pickle names each object's class by its module path. When modules move (prefevo's
packages by role: ``prefevo.trial`` became :mod:`prefevo.run.trial`, ``prefevo.records``
:mod:`prefevo.store.records`, ...), a checkpoint or a user model pickled before still
names the old paths. :func:`loads` reads it as :func:`pickle.loads` would, with the old
paths mapped to the new ones here, in one place: add a line to :data:`MOVED_MODULES`
when a pickled class's module moves.
"""

from __future__ import annotations

import io
import pickle
from typing import Any

#: Former module path -> where its pickled classes live now.
MOVED_MODULES = {
    "prefevo.trial": "prefevo.run.trial",
    "prefevo.trial_state": "prefevo.run.trial_state",
    "prefevo.trial_result": "prefevo.run.trial_result",
    "prefevo.lockstep": "prefevo.run.lockstep",
    "prefevo.experiment": "prefevo.run.experiment",
    "prefevo.workers": "prefevo.run.workers",
    "prefevo.driver": "prefevo.run.driver",
    "prefevo.calibrate": "prefevo.run.calibrate",
    "prefevo.robustness": "prefevo.run.robustness",
    "prefevo.records": "prefevo.store.records",
    "prefevo.store_reader": "prefevo.store.reader",
    "prefevo.store_schema": "prefevo.store.schema",
    "prefevo.files": "prefevo.store.files",
}


class _Unpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str) -> Any:
        return super().find_class(MOVED_MODULES.get(module, module), name)


def loads(blob: bytes) -> Any:
    """:func:`pickle.loads` of a blob prefevo pickled, whatever module paths it names."""
    return _Unpickler(io.BytesIO(blob)).load()
