"""Salvaging a truncated trial recording (a killed trial): `recover`.

The source is read sequentially up to where it breaks off (`reader.salvage`);
everything readable before the break (schemas, channels, messages, the
`trial` metadata, attachments) is written to a new, finished, indexed MCAP
with the same layout as `TrialWriter`'s (small topics in chunks of their
own), messages in log-time order, and the metadata key `recovered` = "true"
(plus `recovered_from` and, when the break cut it off, `recovered_note`).
The output opens with `open_trial`; `verify` will still say what the trial
lacks (usually its outcome). The output is written beside its final name
and renamed when complete, so a failed recovery leaves no half file.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

from toolkit.errors import RecordingError
from toolkit.recording import schema
from toolkit.recording.reader import Salvage, salvage
from toolkit.recording.writer import DEFAULT_CHUNK_SIZE, ChunkedMcap

_BULK_SCHEMAS = (schema.RAW_IMAGE, schema.COMPRESSED_IMAGE)
_CHUNK_SPAN_NS = 1_000_000_000


@dataclass(frozen=True)
class RecoverResult:
    """What a recovery kept: messages and per-topic counts, whether the `trial` metadata survived,
    the attachments' names, and whether the source was complete after all."""

    src: Path
    dst: Path
    messages: int
    topics: dict[str, int] = field(default_factory=dict)
    metadata_survived: bool = False
    attachments: list[str] = field(default_factory=list)
    source_complete: bool = False
    stopped: str = ""


def recover(
    src: str | Path, dst: str | Path, *, overwrite: bool = False, chunk_size: int = DEFAULT_CHUNK_SIZE
) -> RecoverResult:
    """Write the readable part of `src` to `dst` as a finished, indexed recording (module docstring).

    Raises RecordingError when `dst` is `src`, when `dst` exists and not
    `overwrite`, when `src` is missing or not MCAP, and when not one message
    can be salvaged.
    """
    source, target = Path(src), Path(dst)
    if source.resolve() == target.resolve() or (
        target.exists() and source.exists() and target.samefile(source)
    ):
        raise RecordingError(f"{target}: recover writes a new file; it will not overwrite its source")
    if target.exists() and not overwrite:
        raise RecordingError(f"{target} already exists (pass overwrite / --force to replace it)")
    found = salvage(source)
    if not found.messages:
        why = found.stopped or "the file holds no messages"
        raise RecordingError(f"{source}: nothing to salvage: {why}")
    trial = found.trial_metadata()
    metadata = dict(trial) if trial is not None else {"schema_version": str(schema.SCHEMA_VERSION)}
    metadata["recovered"] = "true"
    metadata["recovered_from"] = source.name
    if trial is None:
        metadata["recovered_note"] = "the trial metadata record was lost"
    messages = sorted(found.messages, key=lambda m: m.log_time)  # stable: file order within a time
    topics: dict[str, int] = {}
    target.parent.mkdir(parents=True, exist_ok=True)
    partial = target.with_name(target.name + ".partial")
    try:
        with open(partial, "wb") as f:
            out = ChunkedMcap(f, chunk_size=chunk_size)
            out.add_metadata(schema.METADATA_NAME, metadata)
            for record in found.metadata:
                if record.name != schema.METADATA_NAME:
                    out.add_metadata(record.name, dict(record.metadata))
            for attachment in found.attachments:
                out.add_attachment(
                    attachment.name,
                    attachment.media_type,
                    bytes(attachment.data),
                    time_ns=attachment.log_time,
                )
            channels: dict[int, tuple[int, bool]] = {}
            span_start = messages[0].log_time
            for message in messages:
                if message.channel_id not in channels:
                    channels[message.channel_id] = _copy_channel(out, found, message.channel_id)
                channel_id, bulk = channels[message.channel_id]
                if message.log_time - span_start >= _CHUNK_SPAN_NS:
                    out.flush()
                    span_start = message.log_time
                out.add(
                    channel_id,
                    message.log_time,
                    bytes(message.data),
                    publish_time_ns=message.publish_time,
                    bulk=bulk,
                    sequence=message.sequence,
                )
                topic = found.channels[message.channel_id].topic
                topics[topic] = topics.get(topic, 0) + 1
            out.finish()
        os.replace(partial, target)
    finally:
        partial.unlink(missing_ok=True)
    return RecoverResult(
        src=source,
        dst=target,
        messages=len(messages),
        topics=topics,
        metadata_survived=trial is not None,
        attachments=[a.name for a in found.attachments],
        source_complete=found.complete,
        stopped=found.stopped,
    )


def _copy_channel(out: ChunkedMcap, found: Salvage, channel_id: int) -> tuple[int, bool]:
    """The new channel's id, and whether its messages go to the image chunks."""
    channel = found.channels[channel_id]
    sch = found.schemas.get(channel.schema_id)
    schema_id = out.schema_id(sch.name, sch.encoding, bytes(sch.data)) if sch is not None else 0
    new_id = out.register_channel(channel.topic, channel.message_encoding, schema_id)
    return new_id, sch is not None and sch.name in _BULK_SCHEMAS
