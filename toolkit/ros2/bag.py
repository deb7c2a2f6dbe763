"""Reading a ROS 2 bag without ROS: `open_bag` -> `Bag` (a context manager over `rosbags`).

A bag is a rosbag2 folder (`metadata.yaml` plus its storage files, MCAP or
SQLite 3) or a single `.mcap` / `.db3` file. Messages come back deserialised
from CDR by the typestore of the mapping's ROS distribution (standard message
types; the bag's own definitions are not needed for them). Times are
nanoseconds since the epoch: `log_time_ns` is when the recorder received a
message (the bag's timestamp); a message's own `header.stamp` is its capture.
"""

from __future__ import annotations

import hashlib
from collections.abc import Generator, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

from toolkit.errors import BagError

_READ_BLOCK = 4 * 1024 * 1024


@dataclass(frozen=True)
class BagTopic:
    """One topic of a bag: its message type (e.g. `sensor_msgs/msg/Image`) and message count."""

    topic: str
    msgtype: str
    count: int


@dataclass(frozen=True)
class BagMessage:
    """One deserialised message; `raw_bytes` is the size of its serialised form."""

    topic: str
    log_time_ns: int
    msg: Any
    raw_bytes: int


def bag_files(path: Path) -> list[Path]:
    """The files that make up a bag (a folder's files, sorted; or the one file)."""
    if path.is_dir():
        return sorted(p for p in path.iterdir() if p.is_file())
    return [path]


def bag_sha256(path: Path) -> str:
    """sha256 over the bag's files in name order (each file's name, then its bytes)."""
    digest = hashlib.sha256()
    for file in bag_files(path):
        digest.update(file.name.encode())
        with open(file, "rb") as f:
            while block := f.read(_READ_BLOCK):
                digest.update(block)
    return digest.hexdigest()


def bag_size_bytes(path: Path) -> int:
    return sum(f.stat().st_size for f in bag_files(path))


def typestore_for(ros_distro: str) -> Any:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores[f"ROS2_{ros_distro.upper()}"])


class Bag:
    """An open ROS 2 bag (see the module docstring); use `open_bag`. Closing twice is harmless."""

    def __init__(self, path: Path, *, ros_distro: str = "humble") -> None:
        from rosbags.rosbag2 import Reader

        self.path = path
        if not path.exists():
            raise BagError(f"{path}: no such bag (a rosbag2 folder, or a .mcap or .db3 file)")
        if path.is_dir() and not (path / "metadata.yaml").is_file():
            raise BagError(f"{path}: a folder without metadata.yaml is not a rosbag2 bag")
        if path.is_file() and path.suffix not in (".mcap", ".db3"):
            raise BagError(f"{path}: not a bag (expected a rosbag2 folder, a .mcap or a .db3 file)")
        self._typestore = typestore_for(ros_distro)
        try:
            self._reader = Reader(path)
            self._reader.open()
        except Exception as exc:  # rosbags raises its own errors, plus OSError and parser errors
            raise BagError(f"{path}: cannot open the bag: {type(exc).__name__}: {exc}") from exc
        self._closed = False
        self._connections = {c.topic: c for c in self._reader.connections}

    @property
    def storage(self) -> str:
        """`mcap` or `sqlite3`."""
        files = bag_files(self.path)
        return "mcap" if any(f.suffix == ".mcap" for f in files) else "sqlite3"

    @property
    def start_time_ns(self) -> int:
        return int(self._reader.start_time)

    @property
    def end_time_ns(self) -> int:
        return int(self._reader.end_time)

    def topics(self) -> dict[str, BagTopic]:
        """Every topic with its type and count, from the bag's index (no message is read)."""
        out: dict[str, BagTopic] = {}
        for conn in self._reader.connections:
            known = out.get(conn.topic)
            count = conn.msgcount + (known.count if known else 0)
            out[conn.topic] = BagTopic(conn.topic, conn.msgtype, count)
        return out

    def messages(self, topics: Iterable[str]) -> Generator[BagMessage, None, None]:
        """The messages of `topics` in the bag's time order, deserialised. BagError names the topic of a
        message that cannot be deserialised."""
        wanted = [c for c in self._reader.connections if c.topic in set(topics)]
        if not wanted:
            return
        try:
            for conn, time_ns, raw in self._reader.messages(connections=wanted):
                try:
                    msg = self._typestore.deserialize_cdr(raw, conn.msgtype)
                except Exception as exc:  # a corrupt or foreign message: name it
                    raise BagError(
                        f"{self.path}: cannot deserialise a {conn.msgtype} message on {conn.topic} at "
                        f"{time_ns} ns: {type(exc).__name__}: {exc}"
                    ) from exc
                yield BagMessage(conn.topic, int(time_ns), msg, len(raw))
        except BagError:
            raise
        except Exception as exc:
            raise BagError(f"{self.path}: cannot read messages: {type(exc).__name__}: {exc}") from exc

    def raw_messages(self, topics: Iterable[str] | None = None) -> Iterator[tuple[str, int, bytes]]:
        """(topic, log_time_ns, serialised bytes) of `topics` (all when None), the bare reader's loop."""
        wanted = [c for c in self._reader.connections if topics is None or c.topic in set(topics)]
        for conn, time_ns, raw in self._reader.messages(connections=wanted):
            yield conn.topic, int(time_ns), raw

    def deserialize(self, raw: bytes, msgtype: str) -> Any:
        return self._typestore.deserialize_cdr(raw, msgtype)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._reader.close()

    def __enter__(self) -> Bag:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


def open_bag(path: str | Path, *, ros_distro: str = "humble") -> Bag:
    """Open a ROS 2 bag (folder, .mcap or .db3); BagError names a path that is not one."""
    return Bag(Path(path), ros_distro=ros_distro)


def stamp_ns(header: Any) -> int:
    """A std_msgs/Header's stamp in nanoseconds since the epoch."""
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)
