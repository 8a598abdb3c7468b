"""rosbag2 bags (mcap by default, sqlite3 readable) through the pure-Python rosbags library.

rosbag2 itself is not installable from pip, so recording and playback of the pneu topics go
through rosbags: messages stay serialized CDR end to end (rclpy hands raw bytes in and takes
raw bytes out), and the pneu_msgs types are registered from msg_defs' .msg files so that the
bag carries their definitions and any rosbag2 reader can decode them.

This module has no rclpy import; the recorder and player nodes are in
:mod:`pneu_ros.nodes.bag_nodes`.
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import sys
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.interfaces import Connection, ConnectionExtRosbag2, Qos
from rosbags.rosbag2 import StoragePlugin, Writer, WriterError
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from .errors import InputError

INTERFACE_PACKAGE = "pneu_msgs"
_SOURCE_MSG_DIR = Path(__file__).resolve().parents[1] / "msg_defs" / "msg"


def interface_msg_dir() -> Path:
    """Where pneu_msgs' .msg files are: an installed prefix's share/, else the source checkout."""
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p] + [sys.prefix]
    for prefix in prefixes:
        candidate = Path(prefix) / "share" / INTERFACE_PACKAGE / "msg"
        if candidate.is_dir():
            return candidate
    if _SOURCE_MSG_DIR.is_dir():
        return _SOURCE_MSG_DIR
    raise InputError(f"{INTERFACE_PACKAGE}: no msg directory under {', '.join(prefixes)}; run `make`")


def project_typestore() -> Typestore:
    """A ROS 2 typestore with the pneu_msgs message types registered."""
    typestore = get_typestore(Stores.ROS2_KILTED)
    types = {}
    for path in sorted(interface_msg_dir().glob("*.msg")):
        types.update(get_types_from_msg(path.read_text(), f"{INTERFACE_PACKAGE}/msg/{path.stem}"))
    typestore.register(types)
    return typestore


@dataclasses.dataclass(frozen=True)
class BagMessage:
    """One serialized message: topic, ROS type name (``pkg/msg/Name``), time (ns), CDR bytes, and
    the QoS profiles its topic's publishers offered when it was recorded (empty if the bag has none)."""

    topic: str
    msgtype: str
    timestamp: int
    data: bytes
    qos: tuple[Qos, ...] = ()


STORAGE = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}


class BagWriter:
    """Writes serialized messages to a new rosbag2 directory; the bag appears only when closed."""

    def __init__(self, path: str | os.PathLike[str], storage: str = "mcap") -> None:
        if storage not in STORAGE:
            raise InputError(f"--storage: {storage!r} is not one of {', '.join(STORAGE)}")
        self.path = Path(path)
        if self.path.exists():
            raise InputError(f"{self.path}: already exists; choose a new bag name")
        # The bag is staged under its own name inside a hidden directory, because rosbag2 names
        # its storage file after the bag directory: the final bag holds <name>.mcap, not a temp name.
        self._staging_root = self.path.with_name(f".{self.path.name}.partial")
        if self._staging_root.exists():
            shutil.rmtree(self._staging_root)
        self._staging = self._staging_root / self.path.name
        self._typestore = project_typestore()
        try:
            self._staging_root.mkdir(parents=True)
            self._writer = Writer(self._staging, version=9, storage_plugin=STORAGE[storage])
            self._writer.open()
        except (WriterError, OSError) as exc:
            shutil.rmtree(self._staging_root, ignore_errors=True)
            raise InputError(f"{self.path}: cannot write a bag there ({exc})") from None
        self._connections: dict[str, Connection] = {}
        self.count = 0

    def check_type(self, msgtype: str) -> None:
        """Raise :class:`InputError` unless messages of ``msgtype`` can be stored."""
        if msgtype not in self._typestore.types:
            raise InputError(f"type {msgtype} is unknown to the bag typestore")

    def write(self, topic: str, msgtype: str, timestamp: int, data: bytes, qos: Sequence[Qos] = ()) -> None:
        """Store one message. ``qos``: the profiles the topic's publishers offer, written into the
        bag's metadata with the topic's first message (as rosbag2 does), so that a replay can offer
        the same (a transient-local topic stays transient-local)."""
        connection = self._connections.get(topic)
        if connection is None:
            self.check_type(msgtype)
            connection = self._writer.add_connection(topic, msgtype, typestore=self._typestore,
                                                     offered_qos_profiles=list(qos))
            self._connections[topic] = connection
        self._writer.write(connection, timestamp, bytes(data))
        self.count += 1

    def close(self) -> None:
        self._writer.close()
        os.replace(self._staging, self.path)
        shutil.rmtree(self._staging_root, ignore_errors=True)


def read_bag(path: str | os.PathLike[str], topics: Sequence[str] | None = None) -> Iterator[BagMessage]:
    """Every message of a bag (mcap or sqlite3) in time order, still serialized; only those of
    ``topics`` when given (a relative name is taken in the root namespace, where ``pneu bag
    record`` resolves it: ``pneu/valve_commands`` is the bag's ``/pneu/valve_commands``)."""
    from .config import parse_bounded, read_text_bounded

    bag = Path(path)
    metadata = bag / "metadata.yaml"
    if not metadata.is_file():
        raise InputError(f"{bag}: not a rosbag2 directory (no metadata.yaml)")
    # Checked here (UTF-8, bounded YAML, the rosbag2 mapping): rosbags reads it unguarded.
    info = parse_bounded(read_text_bounded(metadata), str(metadata))
    if not isinstance(info, dict) or not isinstance(info.get("rosbag2_bagfile_information"), dict):
        raise InputError(f"{metadata}: not rosbag2 metadata (no rosbag2_bagfile_information mapping)")
    try:
        with AnyReader([bag], default_typestore=project_typestore()) as reader:
            wanted = None if topics is None else {topic if topic.startswith("/") else f"/{topic}" for topic in topics}
            connections = [c for c in reader.connections if wanted is None or c.topic in wanted]
            if not connections:
                return  # rosbags reads every connection when given none
            offered = {c.id: tuple(c.ext.offered_qos_profiles) if isinstance(c.ext, ConnectionExtRosbag2) else ()
                       for c in connections}
            for connection, timestamp, data in reader.messages(connections=connections):
                yield BagMessage(connection.topic, connection.msgtype, timestamp, bytes(data), offered[connection.id])
    except AnyReaderError as exc:
        raise InputError(f"{bag}: cannot read the bag ({exc})") from None


def deserialize(message: BagMessage, typestore: Typestore | None = None) -> Any:
    """Decode a message into rosbags' dataclass form (for tests and inspection).

    Any: the class is the typestore's, made at run time for ``message.msgtype``."""
    store = typestore or project_typestore()
    return store.deserialize_cdr(message.data, message.msgtype)
