"""Rerun playback of recorded trials (`nametk view`).

- entities.py: the entity paths and timelines of a trial's recording (one definition).
- rerun_log.py: `read_header`, `log_trial`: one trial's MCAP (through `toolkit.recording.reader`)
  as Rerun archetypes on a recording stream.
- text.py: the Markdown and log lines of a trial's instruction, predictions, outcome, events.
- blueprint.py: `trial_blueprint`, `application_id`: the layout each recording opens with.
- playback.py: `trial_sources` (a file or a run's index), `play` (one recording per trial, one
  trial at a time), `save_rrd`, `spawn_viewer`, the
  sinks `GrpcSink` and `RrdPipe`.
- serve.py: Rerun's real binary as a child bound to 127.0.0.1 (web viewer, native viewer, the
  receiver that writes many recordings into one .rrd), stopped with its process group.
- commands.py: the `nametk view` command.

Importing this package is light: rerun, OpenCV and pandas load where they are used.
"""
