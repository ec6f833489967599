"""The results store: SQLite, the only place results are written and read from.

:mod:`~prefevo.store.writer` opens a store and writes it (:class:`Store`);
:mod:`~prefevo.store.reader` holds its queries; :mod:`~prefevo.store.schema` its tables
and their migration; :mod:`~prefevo.store.records` the generation record, its rows;
:mod:`~prefevo.store.files` what a file on disk is before it is opened.
"""

from prefevo.store.reader import StoreError, StoreReader, TrialRow
from prefevo.store.records import GENERATION_FIELDS
from prefevo.store.writer import SCHEMA_VERSION, EngineMismatch, Store

__all__ = [
    "GENERATION_FIELDS",
    "SCHEMA_VERSION",
    "EngineMismatch",
    "Store",
    "StoreError",
    "StoreReader",
    "TrialRow",
]
