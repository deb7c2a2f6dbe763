"""Naming and manipulation trials, run from pipeline files and recorded into MCAP.

- pipeline.py: the pipeline file (`Pipeline`, `load_pipeline`).
- records.py: `TrialSpec`, `SceneTask` (the unit of parallel work), `TrialOutcome`, `TrialResult`.
- system.py: what the robot runs (RGB-D proposals, I-MDETR, the matcher, role choice): sees observations only.
- naming.py / manipulation.py: the two trials; judge.py: the only code that reads the simulator's truth.
- observe.py: the simulated camera rig and the recorded payloads; recorder.py, clock.py: recording a trial.
- run.py: planning, the worker, the resumable driver; index.py: the run folder and `trials.parquet`.
- commands.py: `nametk run`.
"""
