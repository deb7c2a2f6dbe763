"""Trial recordings: one MCAP file per trial (schema v1, documented in schema.py).

- schema.py: topics, encodings, JSON schemas, depth quantisation, the metadata contract.
- writer.py: `TrialWriter`, a context manager that writes one trial in log-time order.
- reader.py: `open_trial` -> `TrialLog` (indexed); `stream_messages` / `salvage` (up to a break).
- verify.py: `verify_trial`, `verify_run`: is a file (a run) complete and consistent?
- recover.py: `recover`: a truncated file's readable part as a valid, indexed file.
- info.py: `trial_info`, `run_info`: summaries for `nametk logs info`.
"""

from toolkit.recording.reader import (
    Salvage,
    TopicInfo,
    Transform,
    TrialLog,
    TrialMessage,
    open_trial,
    salvage,
    stream_messages,
)
from toolkit.recording.schema import SCHEMA_VERSION, quantise_depth_m, stamp
from toolkit.recording.writer import TrialWriter

__all__ = [
    "SCHEMA_VERSION",
    "Salvage",
    "TopicInfo",
    "Transform",
    "TrialLog",
    "TrialMessage",
    "TrialWriter",
    "open_trial",
    "quantise_depth_m",
    "salvage",
    "stamp",
    "stream_messages",
]
