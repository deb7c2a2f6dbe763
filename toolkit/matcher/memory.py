"""The robot's memory of named objects, persisted in one SQLite file.

Why SQLite and not a folder with a manifest: a naming instruction must
either be remembered whole or not at all, and SQLite gives atomic
transactions (a crash or a kill mid-write leaves the previous memory
intact), a single file to copy or delete, safe concurrent readers, and no
dependency beyond the standard library. Crops are small (tens of KB), so
they live in the database as `.npy` blobs (written and read with
`allow_pickle=False`).

Schema (version 1):
  objects(key TEXT PRIMARY KEY, display TEXT, created_ns INTEGER)
  views(id INTEGER PRIMARY KEY, key TEXT -> objects.key, rgb BLOB, depth BLOB,
        mask BLOB, box_xyxy TEXT (JSON), size_m TEXT (JSON), embedding BLOB NULL,
        model_id TEXT, captured_ns INTEGER, metadata TEXT (JSON))

Names are compared by `normalise_name` (Unicode NFC, case-folded, surrounding
whitespace stripped, inner whitespace runs collapsed to one space), so
"  Maru Chan " and "maru chan" are one object; the display form is the one
first given. Each object keeps at most `max_views` views (the paper keeps
4); adding one more drops the oldest. Embeddings are stored with the id of
the model that made them, so a new checkpoint re-embeds from the crops.
"""

from __future__ import annotations

import io
import json
import logging
import re
import sqlite3
import time
import unicodedata
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np

from toolkit.errors import MatcherError
from toolkit.perception.crops import ObjectCrop

log = logging.getLogger(__name__)

SCHEMA_VERSION = 1
MAX_VIEWS = 4
_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS objects (
    key TEXT PRIMARY KEY, display TEXT NOT NULL, created_ns INTEGER NOT NULL);
CREATE TABLE IF NOT EXISTS views (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    key TEXT NOT NULL REFERENCES objects(key) ON DELETE CASCADE ON UPDATE CASCADE,
    rgb BLOB NOT NULL, depth BLOB NOT NULL, mask BLOB NOT NULL,
    box_xyxy TEXT NOT NULL, size_m TEXT NOT NULL,
    embedding BLOB, model_id TEXT NOT NULL DEFAULT '',
    captured_ns INTEGER NOT NULL, metadata TEXT NOT NULL DEFAULT '{}');
CREATE INDEX IF NOT EXISTS views_by_key ON views(key);
"""


def normalise_name(name: str) -> str:
    """The comparison key of an object name; raises MatcherError for an empty name."""
    if not isinstance(name, str):
        raise MatcherError(f"an object name must be a string, got {type(name).__name__}")
    text = unicodedata.normalize("NFC", name)
    text = unicodedata.normalize("NFC", text.casefold())
    text = re.sub(r"\s+", " ", text).strip()
    if not text:
        raise MatcherError(f"empty object name {name!r}")
    return text


@dataclass(frozen=True)
class MemorisedView:
    """One stored view of a named object: its crop and (maybe) its embedding."""

    view_id: int
    name: str
    crop: ObjectCrop
    embedding: np.ndarray | None
    model_id: str
    captured_ns: int
    metadata: dict[str, Any] = field(default_factory=dict)


class ObjectMemory:
    """Named objects and their views in a SQLite file (or ":memory:" for a throwaway store).

    A context manager; `close()` twice is harmless.
    """

    def __init__(self, path: Path | str, *, max_views: int = MAX_VIEWS) -> None:
        if not 1 <= max_views <= 16:
            raise MatcherError(f"max_views must be in 1..16, got {max_views}")
        self.path, self.max_views = str(path), max_views
        if self.path != ":memory:":
            Path(self.path).parent.mkdir(parents=True, exist_ok=True)
        try:
            self._db: sqlite3.Connection | None = sqlite3.connect(self.path)
            self._db.execute("PRAGMA foreign_keys = ON")
            self._db.executescript(_SCHEMA)
            self._check_version()
        except sqlite3.DatabaseError as exc:
            raise MatcherError(f"{self.path} is not a usable object memory: {exc}") from exc

    def __enter__(self) -> ObjectMemory:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def close(self) -> None:
        if self._db is not None:
            self._db.close()
            self._db = None

    @property
    def db(self) -> sqlite3.Connection:
        if self._db is None:
            raise MatcherError(f"object memory {self.path} is closed")
        return self._db

    def names(self) -> list[str]:
        """Display names of every remembered object, in the order they were named."""
        return [row[0] for row in self.db.execute("SELECT display FROM objects ORDER BY created_ns, key")]

    def __contains__(self, name: object) -> bool:
        return isinstance(name, str) and self._row(normalise_name(name)) is not None

    def __len__(self) -> int:
        return int(self.db.execute("SELECT COUNT(*) FROM objects").fetchone()[0])

    def add_view(
        self,
        name: str,
        crop: ObjectCrop,
        *,
        embedding: np.ndarray | None = None,
        model_id: str = "",
        captured_ns: int | None = None,
        metadata: dict[str, Any] | None = None,
    ) -> MemorisedView:
        """Remember one more view of `name` (creating the object), dropping the oldest past max_views."""
        key = normalise_name(name)
        now = time.time_ns() if captured_ns is None else int(captured_ns)
        meta = dict(metadata or {})
        try:
            meta_json = json.dumps(meta)
        except TypeError as exc:
            raise MatcherError(f"view metadata must be JSON-serialisable: {exc}") from exc
        with self.db:
            self.db.execute("INSERT OR IGNORE INTO objects (key, display, created_ns) VALUES (?, ?, ?)",
                            (key, name.strip(), time.time_ns()))
            cur = self.db.execute(
                "INSERT INTO views (key, rgb, depth, mask, box_xyxy, size_m, embedding, model_id,"
                " captured_ns, metadata) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (key, _blob(crop.rgb), _blob(crop.depth_m), _blob(crop.mask), json.dumps(list(crop.box_xyxy)),
                 json.dumps(list(crop.size_m)),
                 None if embedding is None else _blob(embedding.astype(np.float32)),
                 model_id, now, meta_json),
            )
            view_id = int(cur.lastrowid or 0)
            self.db.execute(
                "DELETE FROM views WHERE key = ? AND id NOT IN "
                "(SELECT id FROM views WHERE key = ? ORDER BY id DESC LIMIT ?)", (key, key, self.max_views))
        return MemorisedView(view_id=view_id, name=self._display(key), crop=crop, embedding=embedding,
                             model_id=model_id, captured_ns=now, metadata=meta)

    def views(self, name: str) -> list[MemorisedView]:
        """The stored views of `name`, oldest first; MatcherError if the name is unknown."""
        key = self._require(name)
        display = self._display(key)
        rows = self.db.execute(
            "SELECT id, rgb, depth, mask, box_xyxy, size_m, embedding, model_id, captured_ns, metadata "
            "FROM views WHERE key = ? ORDER BY id", (key,)).fetchall()
        return [_view_of(display, row) for row in rows]

    def set_embeddings(self, view_ids: Sequence[int], embeddings: np.ndarray, *, model_id: str) -> None:
        """Store fresh embeddings (N, D) for views, tagged with the model that made them."""
        if len(view_ids) != len(embeddings):
            raise MatcherError(f"{len(view_ids)} view ids but {len(embeddings)} embeddings")
        with self.db:
            self.db.executemany("UPDATE views SET embedding = ?, model_id = ? WHERE id = ?",
                                [(_blob(e.astype(np.float32)), model_id, int(i))
                                 for i, e in zip(view_ids, embeddings, strict=True)])

    def rename(self, old: str, new: str) -> None:
        """Give a remembered object a new name; MatcherError if `old` is unknown or `new` is taken."""
        old_key, new_key = self._require(old), normalise_name(new)
        if new_key != old_key and self._row(new_key) is not None:
            raise MatcherError(f"cannot rename {old!r} to {new!r}: that name is already in the memory")
        with self.db:
            self.db.execute("UPDATE objects SET key = ?, display = ? WHERE key = ?",
                            (new_key, new.strip(), old_key))

    def forget(self, name: str) -> None:
        """Drop an object and all its views; MatcherError if the name is unknown."""
        key = self._require(name)
        with self.db:
            self.db.execute("DELETE FROM objects WHERE key = ?", (key,))

    def _check_version(self) -> None:
        row = self.db.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()
        if row is None:
            with self.db:
                self.db.execute("INSERT INTO meta VALUES ('schema_version', ?)", (str(SCHEMA_VERSION),))
        elif int(row[0]) != SCHEMA_VERSION:
            raise MatcherError(f"object memory {self.path} has schema version {row[0]}, "
                               f"this toolkit reads {SCHEMA_VERSION}")

    def _row(self, key: str) -> tuple[str] | None:
        row = self.db.execute("SELECT display FROM objects WHERE key = ?", (key,)).fetchone()
        return None if row is None else (str(row[0]),)

    def _display(self, key: str) -> str:
        row = self._row(key)
        return key if row is None else row[0]

    def _require(self, name: str) -> str:
        key = normalise_name(name)
        if self._row(key) is None:
            known = ", ".join(repr(n) for n in self.names()[:8]) or "none"
            raise MatcherError(f"no object named {name!r} in the memory (known: {known})")
        return key


def _blob(array: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.ascontiguousarray(array), allow_pickle=False)
    return buf.getvalue()


def _array(blob: bytes) -> np.ndarray:
    return np.asarray(np.load(io.BytesIO(blob), allow_pickle=False))


def _view_of(display: str, row: tuple[Any, ...]) -> MemorisedView:
    view_id, rgb, depth, mask, box, size, emb, model_id, captured_ns, meta = row
    b = [float(v) for v in json.loads(box)]
    s = [float(v) for v in json.loads(size)]
    crop = ObjectCrop(rgb=_array(rgb), depth_m=_array(depth), mask=_array(mask),
                      box_xyxy=(b[0], b[1], b[2], b[3]), size_m=(s[0], s[1]))
    return MemorisedView(view_id=int(view_id), name=display, crop=crop,
                         embedding=None if emb is None else _array(emb), model_id=str(model_id),
                         captured_ns=int(captured_ns), metadata=json.loads(meta))
